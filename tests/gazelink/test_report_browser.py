"""The demo's report page in a real headless browser: the videos load and play, the images
show, the tables are there, nothing comes from the network. The screenshot is taken beside the
page (tests/artifacts/report_page.png is one, kept for the README; a test run never rewrites the
checkout).

Needs Chromium (`./run.sh test` installs Debian's `chromium` where it can); skipped, with the
reason, where there is none."""

import json
import subprocess
import sys

import pytest

from tests.support.browser import Chromium, find_chromium

#: runs in the page: waits for it to load, then for each video to have data, plays it until
#: a few frames were presented, draws the current frame into a canvas and measures it
PROBE = r"""
(async () => {
  if (document.readyState !== "complete") {
    await new Promise(ok => window.addEventListener("load", ok, {once: true}));
  }
  const videos = [];
  for (const v of document.querySelectorAll("video")) {
    if (v.readyState < 2) {
      await new Promise((ok, bad) => {
        v.addEventListener("loadeddata", ok, {once: true});
        v.addEventListener("error", () => bad(new Error("cannot load " + v.currentSrc + ": " +
                                                        (v.error && v.error.message))), {once: true});
      });
    }
    await v.play();
    await new Promise(ok => {
      const next = () => v.currentTime > 0.5 ? ok() : v.requestVideoFrameCallback(next);
      v.requestVideoFrameCallback(next);
    });
    v.pause();
    const c = document.createElement("canvas");
    c.width = v.videoWidth; c.height = v.videoHeight;
    const g = c.getContext("2d");
    g.drawImage(v, 0, 0);
    const px = g.getImageData(0, 0, c.width, c.height).data;
    let lit = 0, sum = 0;
    for (let i = 0; i < px.length; i += 4) {
      const y = px[i] + px[i + 1] + px[i + 2];
      sum += y; lit += y > 60;
    }
    videos.push({src: v.getAttribute("src"), readyState: v.readyState, duration: v.duration,
                 currentTime: v.currentTime, width: v.videoWidth, height: v.videoHeight,
                 litFraction: lit / (px.length / 4), meanLevel: sum / (px.length / 4) / 3});
    v.currentTime = 1.0;  // the screenshot shows a frame from the session, not the first one
    await new Promise(ok => v.addEventListener("seeked", ok, {once: true}));
  }
  const images = [...document.images].map(i => ({src: i.getAttribute("src"), complete: i.complete,
                                                   width: i.naturalWidth, height: i.naturalHeight}));
  const tables = [...document.querySelectorAll("table")].map(t => ({
    caption: t.previousElementSibling ? t.previousElementSibling.textContent : "",
    header: [...t.querySelectorAll("th")].map(th => th.textContent),
    rows: [...t.querySelectorAll("tbody tr")].map(tr => [...tr.children].map(td => td.textContent))}));
  const resources = [...document.querySelectorAll("[src], [href]")].map(e => e.src || e.href);
  return {videos, images, tables, resources, url: location.href};
})()
"""


@pytest.fixture(scope="module")
def demo_page(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    run = subprocess.run([sys.executable, "-m", "gazelink", "demo", "--out", str(out), "--duration", "4"],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stdout + run.stderr
    last = run.stdout.strip().splitlines()[-1]
    assert last.endswith(str(out / "index.html")), last  # the demo's last line is the page
    return out / "index.html"


def test_page_links_only_to_files_beside_it(demo_page):
    text = demo_page.read_text()
    assert "http://" not in text and "https://" not in text
    for name in ("site-a.webm", "site-b.webm", "contact_sheet.png", "latency_histogram.png", "summary.json"):
        assert f'"{name}"' in text
        assert (demo_page.parent / name).is_file()


def test_videos_play_in_a_real_browser_and_the_page_shows_everything(demo_page):
    executable = find_chromium()
    if executable is None:
        pytest.skip("no Chromium here (Debian: apt-get install chromium; ./run.sh test installs it as root)")
    with Chromium(executable, demo_page.as_uri()) as browser:
        result = browser.evaluate(PROBE)
        shot = demo_page.parent / "report_page.png"
        browser.screenshot(shot)
    summary = json.loads((demo_page.parent / "summary.json").read_text())

    assert [v["src"] for v in result["videos"]] == ["site-a.webm", "site-b.webm"]
    for v in result["videos"]:
        assert v["readyState"] >= 2, v  # HAVE_CURRENT_DATA: a frame decoded
        assert abs(v["duration"] - summary["duration_s"]) < 0.5, v
        assert v["currentTime"] > 0.5, v  # it played
        assert (v["width"], v["height"]) == (640, 360)
        assert v["litFraction"] > 0.5 and v["meanLevel"] > 30, v  # the room, not a black frame

    images = {i["src"]: i for i in result["images"]}
    assert set(images) == {"latency_histogram.png", "contact_sheet.png"}
    assert all(i["complete"] and i["width"] > 300 for i in images.values()), images

    looks, messages = result["tables"]
    assert looks["header"][:3] == ["at viewer", "avatar of", "looks at"]
    assert {"A (the viewer)", "B (the viewer)"} <= {row[2] for row in looks["rows"]}
    assert messages["header"][0] == "site" and len(messages["rows"]) == 2
    for row in messages["rows"]:
        info = summary["sites"][row[0].lower()]
        cells = dict(zip(messages["header"], row, strict=True))
        assert int(cells["blinks received from the others"]) == info["blink_events_received"] >= 1
        assert float(cells["latency p99 ms"]) == pytest.approx(info["one_way_latency_ms"]["p99"], abs=0.006)

    assert result["url"].startswith("file://")
    assert result["resources"] and all(r.startswith("file://") for r in result["resources"]), result["resources"]
    assert shot.stat().st_size > 50_000
