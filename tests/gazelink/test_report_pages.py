"""The bench's and the study analysis's report pages, built from what those commands wrote."""

import html
import json
import re
import subprocess
import sys

from gazelink.commands.study import main as study
from gazelink.study.observer import rating_for
from gazelink.study.ratings import Rating, write_ratings


def cells(text: str) -> list[list[str]]:
    rows = re.findall(r"<tr>(.*?)</tr>", text, flags=re.S)
    return [[html.unescape(c) for c in re.findall(r"<t[dh][^>]*>(.*?)</t[dh]>", r)] for r in rows]


def test_study_analysis_writes_its_page_beside_its_plots(tmp_path, capsys):
    offsets = [float(x) for x in range(-20, 21, 2)]
    rows = [Rating("P1", "70cm", o, rep, rating_for(abs(o - 1.0)), 0.8) for o in offsets for rep in (1, 2)]
    csv = write_ratings(tmp_path / "P1.csv", rows)
    out = tmp_path / "out"
    assert study(["analyse", str(csv), "--out", str(out)]) == 0
    assert capsys.readouterr().out.strip().splitlines()[-1] == f"report: {out / 'index.html'}"
    text = (out / "index.html").read_text()
    for png in ("rating_vs_offset_cm.png", "rating_vs_angle_deg.png", "width_summary.png"):
        assert f'<img src="{png}"' in text
    summary = json.loads((out / "summary.json").read_text())["conditions"][0]
    table = cells(text)
    assert table[0][:2] == ["condition", "distance m"]
    row = dict(zip(table[0], table[1], strict=True))
    assert row["condition"] == "70cm" and row["participants"] == "1"
    assert row["width cm"] == f"{summary['width_cm']:.2f}" and row["bias cm"] == f"{summary['bias_cm']:.2f}"


def test_bench_latency_writes_its_page(tmp_path):
    run = subprocess.run([sys.executable, "-m", "gazelink", "bench", "latency", "--duration", "3", "--width", "320",
                          "--height", "180", "--out", str(tmp_path)], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    assert run.stdout.strip().splitlines()[-1] == f"  report: {tmp_path / 'index.html'}"
    text = (tmp_path / "index.html").read_text()
    assert '<img src="latency.png"' in text and 'href="latency.json"' in text
    result = json.loads((tmp_path / "latency.json").read_text())
    rows = {r[0]: r for r in cells(text)}
    e2e = result["stages"]["end_to_end"]
    assert rows["end_to_end"][1:4] == [f"{e2e['p50']:.2f}", f"{e2e['p95']:.2f}", f"{e2e['p99']:.2f}"]
    assert rows["samples rendered / sent"][1] == f"{result['samples_rendered']} / {result['samples_sent']}"


def test_the_model_observer_writes_the_same_page_with_its_own_files(tmp_path, capsys):
    out = tmp_path / "obs"
    assert study(["observe", "--estimator", "truth", "--participants", "1", "--out", str(out)]) == 0
    assert capsys.readouterr().out.strip().splitlines()[-1] == f"report: {out / 'index.html'}"
    text = (out / "index.html").read_text()
    assert '<img src="width_summary.png"' in text
    for name in ("model.csv", "observer_trials.csv", "observer.json", "means.csv"):
        assert f'href="{name}"' in text and (out / name).is_file()
    assert [row[0] for row in cells(text)[1:]] == ["70cm", "150cm", "70cm-35deg"]
