"""What `receive` and `join` do about a window: with a display but no glfw they say so in one
line (and write the view to a file, as they say), `--window on` then stops with one line; the
status overlay is off in headless files unless `--overlay` asks for it.

glfw is hidden the way a plain `pip install .` leaves it out: a `glfw` module that cannot be
imported, first on the subprocess's path (the display library is the machine's edge)."""

import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from tests.support.live import clean_env
from tests.support.ports import ANY, Vacancies

NO_GLFW = "glfw is not installed (pip install 'gazelink[window]')"
SMALL = ["--width", "160", "--height", "90", "--samples", "0"]


def without_glfw(tmp_path: Path) -> dict[str, str]:
    hide = tmp_path / "no-glfw"
    hide.mkdir(exist_ok=True)
    (hide / "glfw.py").write_text("raise ImportError(\"No module named 'glfw'\")\n")
    # a display is there (nothing opens it: glfw is missing)
    return clean_env(DISPLAY=":97", PYTHONPATH=str(hide))


def run(tmp_path: Path, *args: str, env: dict[str, str]) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "gazelink", *args], env=env, cwd=tmp_path, capture_output=True,
                          text=True, timeout=300)


def peer(vacant: Vacancies) -> str:
    return f"b={vacant.endpoint()}"  # a site that is not there


def test_receive_without_glfw_says_so_in_one_warning_and_writes_the_view_where_it_says(tmp_path, vacant):
    got = run(tmp_path, "receive", "--site", "a", "--peer", peer(vacant), "--duration", "0.5", *SMALL,
              env=without_glfw(tmp_path))
    assert got.returncode == 0, got.stderr
    said = [line for line in got.stderr.splitlines() if NO_GLFW in line]
    assert len(said) == 1 and " WARNING " in said[0], got.stderr
    assert said[0].endswith("writing what this viewer sees to gazelink-out/receive-a.webm")
    assert (tmp_path / "gazelink-out" / "receive-a.webm").stat().st_size > 0


def test_join_without_glfw_says_so_in_one_warning_and_writes_the_view_where_it_says(tmp_path, vacant):
    got = run(tmp_path, "join", "--site", "a", "--listen", ANY, "--peer", peer(vacant),
              "--synthetic", "--duration", "0.5", *SMALL, env=without_glfw(tmp_path))
    assert got.returncode == 0, got.stderr
    said = [line for line in got.stderr.splitlines() if NO_GLFW in line]
    assert len(said) == 1 and " WARNING " in said[0], got.stderr
    assert said[0].endswith("writing the view to gazelink-out/join-a.mp4 instead")
    assert (tmp_path / "gazelink-out" / "join-a.mp4").stat().st_size > 0


@pytest.mark.parametrize("command", ["receive", "join"])
def test_window_on_without_glfw_is_one_line_and_exit_2(tmp_path, command, vacant):
    extra = ["--listen", ANY, "--synthetic"] if command == "join" else []
    got = run(tmp_path, command, "--site", "a", "--peer", peer(vacant), "--window", "on", "--duration", "0.5", *extra,
              *SMALL, env=without_glfw(tmp_path))
    assert got.returncode == 2 and "Traceback" not in got.stderr, got.stderr
    errors = [line for line in got.stderr.splitlines() if "error" in line]
    assert len(errors) == 1 and "pip install 'gazelink[window]'" in errors[0], got.stderr
    assert not (tmp_path / "gazelink-out").exists()


def test_headless_frames_have_the_overlay_only_with_the_overlay_option(tmp_path, vacant):
    """Two runs of the empty room (the peer is not there): with --overlay the first frame has the
    panel in its top-left corner; the rest of the frame is the same, pixel for pixel."""
    from gazelink.receiver.keys import hint
    from gazelink.receiver.loop import LOOP_KEYS
    from gazelink.receiver.overlay import overlay_lines, rasterise
    from gazelink.receiver.status import PeerStatus, SiteStatus

    frames = {}
    for name, option in (("plain", []), ("overlay", ["--overlay"])):
        got = run(tmp_path, "receive", "--site", "a", "--peer", peer(vacant), "--duration", "0.2", "--frames",
                  str(tmp_path / name), *option, *SMALL, env=clean_env())
        assert got.returncode == 0, got.stderr
        frames[name] = cv2.imread(str(tmp_path / name / "frame-000000.png")).astype(int)
    plain, shown = frames["plain"], frames["overlay"]
    waiting = SiteStatus("a", "Site A", (PeerStatus("b", "Site B", "waiting"),))
    panel = rasterise(overlay_lines(waiting, hint(LOOP_KEYS)), 160, 90)
    box = np.zeros(plain.shape[:2], bool)
    box[panel.y:panel.y + panel.rgba.shape[0], panel.x:panel.x + panel.rgba.shape[1]] = True
    assert np.array_equal(plain[~box], shown[~box])
    assert (plain[box] != shown[box]).any(axis=1).mean() > 0.5 and shown[box].mean() < plain[box].mean() - 20
