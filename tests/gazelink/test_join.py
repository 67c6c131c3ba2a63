"""`gazelink join`: one process per site. On loopback (no root needed), and between "machines"
(network namespaces on a private Ethernet, CURVE on, keys exchanged by invitation): each site
renders the others looking at its viewer and away and blinking, every blink counted; a site
killed and restarted comes back with its blinks counted; three sites through a hub.

Every wait is on an event: a process's end, or a line it logs (a site joined, went quiet, is
back, another site's blink with `-v`); never on a wall-clock limit, and a meeting runs until
what it must show has arrived, not for a fixed duration."""

import json
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

import pytest

from gazelink.keys import KeyStore
from tests.gazelink.test_meeting import introduce, looks, stop
from tests.support.live import listening, stream_floor
from tests.support.ports import ANY, dialled_before_it_exists
from tests.support.netns import Output
from tests.sender.closed_loop import layout, layout_file, sim  # noqa: F401  (fixtures)

ROOT = Path(__file__).resolve().parents[2]
THREE_SITES = str(ROOT / "protocol" / "three_sites.toml")
T = TypeVar("T")
RENDER = ["--width", "160", "--height", "90", "--fps", "20", "--samples", "0", "--synthetic"]


def dial_each_other(tmp_path: Path, first: str, second: str, argv: Callable[[str], list[str]],
                    wrap: Callable[[subprocess.Popen], T] = lambda proc: proc) -> dict[str, T]:
    """Two sites that dial each other, each `gazelink join --site S ... *argv(S)`, both listening.
    `first` listens on a port the OS chooses and dials `second` before that exists, at a port
    held vacant until then (`ports.dialled_before_it_exists`); `second` starts once `first` is
    listening (so it misses nothing `first` sends), and dials it where it said. If another
    process took `second`'s port in that moment (it stops: "in use"), both start again.
    `wrap`: what to make of each process (its output is merged into stdout, as text)."""
    pipes = {"cwd": tmp_path, "text": True, "stdout": subprocess.PIPE, "stderr": subprocess.STDOUT}
    for attempt in range(3):
        again = ["--force"] if attempt else []  # over what the killed try began to write
        with dialled_before_it_exists() as later:
            one, bound = listening("join", "--site", first, "--listen", ANY, "--peer", f"{second}={later}",
                                   *argv(first), *again, ready_file=tmp_path / f"ready-{first}-{attempt}.json",
                                   **pipes)
        try:
            two, _ = listening("join", "--site", second, "--listen", later, "--peer", f"{first}={bound['publish']}",
                               *argv(second), *again, ready_file=tmp_path / f"ready-{second}-{attempt}.json",
                               **pipes)
        except AssertionError as exc:
            one.kill()
            one.wait()
            if "Address already in use" in str(exc):
                continue  # someone took the port we let go: the race this cannot rule out, retried
            raise
        return {first: wrap(one), second: wrap(two)}
    raise AssertionError(f"{second}'s port was taken three times over before it bound it")


def outputs(tmp_path: Path, site: str) -> list[str]:
    return ["--out-video", str(tmp_path / f"{site}.mp4"), "--timeline", str(tmp_path / f"timeline-{site}.jsonl"),
            "--stats", str(tmp_path / f"join-{site}.json")]


def check_saw(tmp_path: Path, site: str, others: set[str], *, looks_at_you: bool = True) -> dict:
    """`site` rendered each of `others` (looking at its viewer and away), every blink counted."""
    stats = json.loads((tmp_path / f"join-{site}.json").read_text())
    got = stats["receiver"]
    assert got["received"]["gaze"] >= stream_floor(got, 60) and got["dropped_total"] == 0, got
    assert got["blink_events"] >= len(others) and got["missed_blinks"] == 0, got
    for other in others if looks_at_you else ():
        assert {"you", ""} <= looks(tmp_path / f"timeline-{site}.jsonl", other), other
    seen = {s for line in (tmp_path / f"timeline-{site}.jsonl").read_text().splitlines()
            for s in json.loads(line)["avatars"]}
    assert seen == others
    assert (tmp_path / f"{site}.mp4").stat().st_size > 5_000
    assert stats["sender"]["sent"]["gaze"] > 60 and stats["sender"]["blink_events"] >= 1
    return stats


def join_cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "gazelink", "join", *args]


#: What `join -v` logs for each blink event it gets (receiver/session.py).
BLINK_FROM = r"blink (\d+) from site {}$"


def run_until_seen(runs: dict[str, Output], blinks: int = 3) -> dict[str, str]:
    """Each site (started without --duration and with -v) runs until it has logged `blinks`
    blink events of every other site, however long its start and the others' take; then all
    are stopped as a user stops them (SIGTERM, outputs written), each's output returned.
    Three of a scripted participant's blinks span at least 4.4 s of its script, longer than any
    of its looks (2-3.5 s at someone, 1-2 s away), so its receiver also saw it look at its
    viewer and away."""
    for site, out in runs.items():
        for other in set(runs) - {site}:
            out.wait_for_lines(BLINK_FROM.format(other), blinks)
    for out in runs.values():  # all at once: no site waits long for one that is already gone
        out.proc.send_signal(signal.SIGTERM)
    texts = {}
    for site, out in runs.items():
        texts[site] = out.finish()
        assert out.proc.wait() == 0, texts[site]
        assert "Traceback" not in texts[site], texts[site]
    return texts


def test_two_sites_on_loopback_each_sees_the_other(tmp_path):
    # both run (-v) until each has logged three blinks of the other, then are stopped as a user stops them
    run_until_seen(dial_each_other(tmp_path, "a", "b", lambda site: [*RENDER, *outputs(tmp_path, site), "-v"], Output))
    for site, other in (("a", "b"), ("b", "a")):
        stats = check_saw(tmp_path, site, {other})
        assert stats["curve"] is False  # loopback: plaintext, no one else can reach it
        assert other in stats["receiver"]["clock_offset_ns"]  # the clock alongside the publisher
        # each heard to the end (a site that started or stalled over 3 s on a loaded machine was
        # warned of, and said to be back: the warning is right, not a failure)
        assert stats["receiver"]["quiet_at_end"] == []


def test_a_camera_site_estimates_snaps_to_the_live_remote_head_and_is_seen_blinking(tmp_path, sim, layout_file):
    """Site a's source is a rendered webcam clip (our avatar blinking, as a's camera sees it):
    the real estimator runs inside join, its HeadPose draws a's view, b's live head reaches its
    snapping, and b sees a's blinks."""
    import numpy as np

    from tests.sender.closed_loop import REST
    from tests.support import clips

    shots, blinks = clips.blink_clip(sim.layout.site("a"), REST, 150, 30.0, np.random.default_rng(4),
                                     interval_s=(0.8, 1.2))
    clip = clips.write_clip(tmp_path / "camera.mkv", sim, shots, 30.0)
    source = {"a": ["--video", str(clip)], "b": ["--synthetic"]}
    # no duration: a runs until its clip has ended (every frame estimated however long that
    # takes), b until a is done; then both are stopped as a user stops them. b is up first, so
    # it sees every blink of a's clip
    procs = dial_each_other(tmp_path, "b", "a", lambda site: ["--layout", str(layout_file), *RENDER[:-1],
                                                              *source[site], *outputs(tmp_path, site)], Output)
    procs["a"].wait_for("the source ended")
    for site in ("a", "b"):
        text = stop(procs[site])
        assert "Traceback" not in text, text
    a = json.loads((tmp_path / "join-a.json").read_text())
    b = json.loads((tmp_path / "join-b.json").read_text())
    assert a["sender"]["frames"] == 150 and a["sender"]["sent"]["head"] > 60  # every frame estimated
    assert a["remote_heads_applied"] > 10  # b's live head, handed to a's snapping, frame after frame
    assert len(blinks) >= 2 and a["sender"]["blink_events"] >= 2
    assert b["receiver"]["blink_events"] >= a["sender"]["blink_events"] - 1  # a's blinks reach b
    assert b["receiver"]["received"]["gaze"] >= stream_floor(b["receiver"], 60)


def test_stats_stamp_every_stage_in_order_from_one_site_s_capture_to_the_other_s_render(tmp_path):
    """--stats with --on-arrival: a's sent samples (capture, estimated, encoded, published) join b's
    drawn frames (arrived, animated, rendered, done) by sequence number, the stages in causal order
    on the one CLOCK_MONOTONIC, the first after a was listening."""
    # b runs 5 s of its own; a, up before b starts, until b is done
    procs = dial_each_other(tmp_path, "a", "b", lambda site: ["--on-arrival", *RENDER, *outputs(tmp_path, site)]
                            + (["--duration", "5"] if site == "b" else []), Output)
    for site in ("b", "a"):
        text = procs[site].finish() if site == "b" else stop(procs[site])
        assert procs[site].proc.wait() == 0, text
    a, b = (json.loads((tmp_path / f"join-{s}.json").read_text()) for s in "ab")
    assert a["stamps"]["sent"]["columns"] == ["seq", "capture_ns", "estimated_ns", "encoded_ns", "published_ns"]
    assert b["stamps"]["drawn"]["columns"] == ["site", "seq", "arrived_ns", "animated_ns", "rendered_ns", "done_ns"]
    sent = {row[0]: row[1:] for row in a["stamps"]["sent"]["rows"]}
    assert len(sent) == a["sender"]["sent"]["gaze"]  # every gaze sample a sent
    joined = [sent[seq] + stages for site, seq, *stages in b["stamps"]["drawn"]["rows"] if site == "a"]
    assert len(joined) > 30 and len(joined) == len(b["stamps"]["drawn"]["rows"])
    for capture, estimated, encoded, published, arrived, animated, rendered, done in joined:
        assert capture <= estimated <= encoded <= published  # a's send thread, in turn
        # b's stamps follow a's encoding; not a's `published`, stamped once the send calls have
        # returned, which may be after b already has the sample
        assert encoded <= arrived <= animated <= rendered <= done
    assert a["listening_ns"] < min(row[3] for row in joined)  # published only once listening


@pytest.mark.parametrize(("argv", "says"), [
    (["--site", "a"], "no one to meet"),
    (["--site", "a", "--peer", "a=tcp://127.0.0.1:5999"], "that is this site"),
    (["--site", "a", "--peer", "zz=tcp://127.0.0.1:5999"], "no site 'zz'"),
    (["--site", "a", "--peer", "b=tcp://127.0.0.1:5999", "--hub", "tcp://127.0.0.1"], "do not mix"),
    (["--site", "a", "--hub", "udp://x"], "--hub: expected tcp://HOST"),
    (["--site", "a", "--invite", "gazelink1:a,b"], "invitation"),
    (["--site", "a", "--peer", "b=tcp://127.0.0.1:5999", "--on-arrival", "--stereo", "frame-sequential"],
     "--on-arrival and --stereo frame-sequential do not mix"),
])
def test_bad_arguments_say_one_line_and_exit_2(tmp_path, argv, says):
    run = subprocess.run(join_cmd(*argv, "--config-dir", str(tmp_path / "cfg")), cwd=tmp_path,
                         capture_output=True, text=True, check=False)
    assert run.returncode == 2, run.stderr
    assert says in run.stderr and "Traceback" not in run.stderr
    assert len([line for line in run.stderr.splitlines() if "error" in line]) == 1


def test_beyond_loopback_without_trusted_peers_refuses_and_makes_no_key(tmp_path):
    cfg = tmp_path / "cfg"
    run = subprocess.run(join_cmd("--site", "a", "--listen", "tcp://*:5999", "--peer", "b=tcp://10.231.9.9:5551",
                                  "--config-dir", str(cfg), "--out-video", str(tmp_path / "a.mp4")),
                         cwd=tmp_path, capture_output=True, text=True, check=False)
    assert run.returncode == 2 and "trusts no one yet" in run.stderr and "--insecure" in run.stderr
    assert not cfg.exists() and not (tmp_path / "a.mp4").exists()


def test_an_untrusted_peer_is_named_before_anything_is_written(tmp_path):
    """a trusts c only, and is asked to dial b: one line naming b, no view file made."""
    cfg = introduce(tmp_path, {"a": "tcp://10.231.9.1:5551", "c": "tcp://10.231.9.3:5551"}, {"a": ["c"]})
    run = subprocess.run(join_cmd("--site", "a", "--listen", "tcp://*:5999", "--peer", "b=tcp://10.231.9.2:5551",
                                  "--config-dir", cfg["a"], "--out-video", str(tmp_path / "a.mp4")),
                         cwd=tmp_path, capture_output=True, text=True, check=False)
    assert run.returncode == 2 and "site 'b' at tcp://10.231.9.2:5551 is not trusted" in run.stderr, run.stderr
    assert not (tmp_path / "a.mp4").exists()


# --- between machines (network namespaces; root) --------------------------------------------


def test_two_machines_join_encrypted_each_sees_the_other(lan, tmp_path):
    a, b = lan.machine("a"), lan.machine("b")
    machines = {"a": a, "b": b}
    cfg = introduce(tmp_path, {"a": a.endpoint(5551), "b": b.endpoint(5551)}, {"a": ["b"], "b": ["a"]})
    runs = {site: machines[site].gazelink("join", "--site", site, "--listen", machines[site].endpoint(5551),
                                          "--peer", f"{other}={machines[other].endpoint(5551)}",
                                          "--config-dir", cfg[site], *RENDER, *outputs(tmp_path, site), "-v")
            for site, other in (("a", "b"), ("b", "a"))}
    for text in run_until_seen(runs).values():
        assert "refused" not in text and "did not prove" not in text
    for site, other in (("a", "b"), ("b", "a")):
        stats = check_saw(tmp_path, site, {other})
        assert stats["curve"] is True
        assert other in stats["receiver"]["clock_offset_ns"]  # the clock, encrypted too


def test_an_invitation_is_all_a_site_pastes(lan, tmp_path):
    """b trusts and dials a from a's invitation alone (`--invite`); a has b's."""
    a, b = lan.machine("a"), lan.machine("b")
    cfg = introduce(tmp_path, {"a": a.endpoint(5551), "b": b.endpoint(5551)}, {"a": ["b"], "b": []})
    invitation = str(KeyStore(cfg["a"]).invitation("a", a.endpoint(5551)))
    run_a = a.gazelink("join", "--site", "a", "--listen", a.endpoint(5551), "--peer", f"b={b.endpoint(5551)}",
                       "--config-dir", cfg["a"], *RENDER, *outputs(tmp_path, "a"), "-v")
    run_b = b.gazelink("join", "--site", "b", "--listen", b.endpoint(5551), "--invite", invitation,
                       "--config-dir", cfg["b"], *RENDER, *outputs(tmp_path, "b"), "-v")
    run_until_seen({"a": run_a, "b": run_b})
    assert "a" in KeyStore(cfg["b"]).peers()  # trusted from then on
    check_saw(tmp_path, "a", {"b"})
    check_saw(tmp_path, "b", {"a"})


def test_a_site_killed_and_restarted_comes_back_with_its_blinks_counted(lan, tmp_path):
    """b is killed (no goodbye) and restarted: a names it quiet, then back; a's link to b came up
    again through its retries, and a counted each blink of the restarted b once, from the first
    that reached it to b's last (none lost in between, none twice, none made up). How soon it
    is back is the bench's figure (bench/bench_join.py --restarts), not a limit here.

    Load-proof: the restarted b runs until a has counted two of its blinks (however long its
    start and a's re-dial take), and is stopped only then; a's silence after that says all b
    sent has arrived. b's blinks sent before a's sockets were up again are the ones a may lack
    (ZeroMQ's PUB sends to the subscribers it has), so they are the only ones a may count missed."""
    a, b = lan.machine("a"), lan.machine("b")
    cfg = introduce(tmp_path, {"a": a.endpoint(5551), "b": b.endpoint(5551)}, {"a": ["b"], "b": ["a"]})
    b_argv = ["join", "--site", "b", "--listen", b.endpoint(5551), "--peer", f"a={a.endpoint(5551)}",
              "--config-dir", cfg["b"], *RENDER]
    # -v: a logs each blink event it gets, with its count (what the test waits on)
    run_a = a.gazelink("join", "--site", "a", "--listen", a.endpoint(5551), "--peer", f"b={b.endpoint(5551)}",
                       "--config-dir", cfg["a"], *RENDER, *outputs(tmp_path, "a"), "-v")
    first = b.gazelink(*b_argv, "--out-video", str(tmp_path / "b1.mp4"))
    run_a.wait_for("site b joined")
    first.proc.send_signal(signal.SIGKILL)
    first.finish()
    quiet = r"nothing from site b at tcp://\S+ for 3 s"
    (silent,) = run_a.wait_for_lines(quiet, 1)  # a says so, naming b's address
    restarted_ns = time.monotonic_ns()  # one CLOCK_MONOTONIC across the namespaces
    second = b.gazelink(*b_argv, "--out-video", str(tmp_path / "b2.mp4"), "--stats", str(tmp_path / "join-b2.json"))
    run_a.wait_for(r"site b at tcp://\S+ is back", after=silent)
    blink_from_b = BLINK_FROM.format("b")
    run_a.wait_for_lines(blink_from_b, 2, after=silent)  # every blink line after the silence is the new b's
    assert "Traceback" not in stop(second)
    run_a.wait_for_lines(quiet, 1, after=silent + 1)  # b's last frames have reached a
    stop(run_a)
    stats_a = json.loads((tmp_path / "join-a.json").read_text())
    got = stats_a["receiver"]
    sent_again = json.loads((tmp_path / "join-b2.json").read_text())["sender"]
    counted = [int(m.group(1)) for m in run_a.matching(blink_from_b, after=silent)]
    # the restarted b counts from 1: a has each from its first to b's last, once and in order
    assert counted == list(range(counted[0], sent_again["blink_events"] + 1)), (counted, sent_again)
    # the return: the first frame from b after the restart (a later stall of a loaded b may add more)
    back = min((r for r in got["resumed"] if r["site"] == "b" and r["back_ns"] > restarted_ns),
               key=lambda r: r["back_ns"])
    assert got["blink_events_by_site"]["b"] - back["blink_events_before"] == len(counted), got
    # only a blink sent before a's blink socket was up again, but announced by a gaze sample that
    # came first, can be missed
    assert got["missed_blinks"] <= counted[0] - 1 and got["dropped_total"] == 0, got
    assert got["quiet_warnings"] >= 2 and got["quiet_at_end"] == ["b"]  # b gone again at a's end
    link = stats_a["links"][b.endpoint(5551)]
    assert link["connects"] == 2  # the first b, then the restarted one (gone again by a's end)


def test_three_sites_join_through_a_hub(lan, tmp_path):
    hub = lan.machine("hub")
    sites = {name: lan.machine(name) for name in ("a", "b", "c")}
    addresses = {"hub": hub.endpoint(5550)} | {name: m.endpoint(5551) for name, m in sites.items()}
    cfg = introduce(tmp_path, addresses, {"hub": ["a", "b", "c"]} | {name: ["hub"] for name in sites})
    hub_out = hub.gazelink("hub", "--xsub", hub.endpoint(5550), "--xpub", hub.endpoint(5560),
                           "--clock-bind", hub.endpoint(5570), "--config-dir", cfg["hub"])
    hub_out.wait_for("CURVE on")
    runs = {name: m.gazelink("join", "--site", name, "--layout", THREE_SITES, "--hub", f"tcp://{hub.address}",
                             "--config-dir", cfg[name], *RENDER, *outputs(tmp_path, name), "-v")
            for name, m in sites.items()}
    run_until_seen(runs)
    assert "refused" not in stop(hub_out)
    for name in sites:
        stats = check_saw(tmp_path, name, set(sites) - {name}, looks_at_you=False)
        assert "hub" in stats["receiver"]["clock_offset_ns"]  # the hub's clock service, over CURVE


if sys.platform != "linux":  # pragma: no cover
    pytestmark = pytest.mark.skip("network namespaces are Linux's")


WARM_UP_DEFAULT = """
import os, sys
os.sched_setaffinity(0, set(sorted(os.sched_getaffinity(0))[:int(sys.argv[1])]))
from gazelink.commands.join import build_parser
print(build_parser().parse_args(["--site", "a", "--peer", "b=tcp://10.0.0.2:5551", *sys.argv[2:]]).warm_up_ms)
"""


@pytest.mark.parametrize(("cpus", "extra", "env", "want"), [
    (1, [], {}, "0"),  # one CPU: no warm-up unless asked for
    (1, ["--warm-up-ms", "3"], {}, "3"),
    (1, [], {"GAZELINK_WARM_UP_MS": "2"}, "2"),
    (2, [], {}, "4.0"),  # send's default where two CPUs are free
])
def test_join_on_one_cpu_runs_no_pre_frame_warm_up_unless_asked(cpus, extra, env, want):
    import os

    if len(os.sched_getaffinity(0)) < cpus:
        pytest.skip(f"needs {cpus} CPUs to choose from")
    child_env = {k: v for k, v in os.environ.items() if not k.startswith("GAZELINK_")} | env
    done = subprocess.run([sys.executable, "-c", WARM_UP_DEFAULT, str(cpus), *extra], capture_output=True,
                          text=True, env=child_env, check=True)
    assert done.stdout.strip() == want
