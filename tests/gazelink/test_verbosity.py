"""Every command says what it writes before it starts; -q keeps only warnings and errors."""

import subprocess
import sys

from gazelink.protocol import codec
from gazelink.protocol.messages import GazeState, TrackingState
from gazelink.protocol.recording import RecordingWriter


def recording(path):
    w = RecordingWriter(path, {})
    for i in range(5):
        t = 1_000_000_000 + i * 10_000_000
        w.write(codec.encode_frame("a", GazeState((0.0, 1.2, -0.35), 1.0, 1.0, 1.0, TrackingState.FIXATION, "b", 0),
                                   i, t), t)
    w.close()
    return path


def gazelink(*args):
    return subprocess.run([sys.executable, "-m", "gazelink", *args], capture_output=True, text=True, timeout=60)


def test_export_names_its_output_first_and_q_silences_it(tmp_path):
    rec = recording(tmp_path / "r.gzr")
    run = gazelink("export", str(rec), str(tmp_path / "a.csv"))
    assert run.returncode == 0, run.stderr
    lines = run.stderr.splitlines()
    assert f"export: {rec} -> {tmp_path / 'a.csv'}" in lines[0] and "wrote" in lines[-1]
    quiet = gazelink("export", "-q", str(rec), str(tmp_path / "b.csv"))
    assert quiet.returncode == 0 and quiet.stderr == ""
    assert (tmp_path / "b.csv").read_text() == (tmp_path / "a.csv").read_text()


def test_q_and_v_together_are_one_clear_error(tmp_path):
    run = gazelink("export", "-q", "-v", str(tmp_path / "r.gzr"), str(tmp_path / "x.csv"))
    assert run.returncode == 2 and "not allowed with" in run.stderr and "Traceback" not in run.stderr
    assert not (tmp_path / "x.csv").exists()
