"""A meeting between machines: sites in network namespaces on a private Ethernet, CURVE on
(their addresses are not loopback), keys exchanged by invitation; and strangers from a
namespace of their own who can neither read, nor inject, nor answer clocks, nor take a site's id.

Every wait is on an event (a log line, a process's end); a stranger's zero is read only after
the event that shows it tried (the refusal logged by the side it tried)."""

import json
import signal
import sys
from pathlib import Path

import pytest

from gazelink.keys import KeyStore, TrustedPeer
from gazelink.protocol.recording import RecordingReader
from tests.support.live import stream_floor

ROOT = Path(__file__).resolve().parents[2]
THREE_SITES = str(ROOT / "protocol" / "three_sites.toml")
RENDER = ["--width", "320", "--height", "180", "--fps", "20", "--samples", "0"]


def introduce(tmp_path: Path, sites: dict[str, str], trusts: dict[str, list[str]]) -> dict[str, str]:
    """Each site's config dir, made like users make them: its own key, and the invitations of
    the sites it trusts (`trusts`: site -> whom it trusts)."""
    stores = {site: KeyStore(tmp_path / f"config-{site}") for site in sites}
    invitations = {site: stores[site].invitation(site, address) for site, address in sites.items()}
    for site, others in trusts.items():
        for other in others:
            inv = invitations[other]
            stores[site].trust(TrustedPeer(inv.site_id, inv.public, inv.address))
    return {site: str(store.directory) for site, store in stores.items()}


def stop(output) -> str:
    output.proc.send_signal(signal.SIGTERM)
    text = output.finish()
    assert output.proc.wait() == 0, text
    return text


def last_json(text: str) -> dict:
    return json.loads([line for line in text.splitlines() if line.startswith("{")][-1])


def looks(timeline: Path, site: str) -> set[str]:
    seen = set()
    for line in timeline.read_text().splitlines():
        av = json.loads(line)["avatars"].get(site)
        if av is not None:
            seen.add(av["looking_at"])
    return seen


def test_two_machines_meet_encrypted_each_sees_the_other_blink_and_look(lan, tmp_path):
    a, b = lan.machine("a"), lan.machine("b")
    cfg = introduce(tmp_path, {"a": a.endpoint(5551), "b": b.endpoint(5551)}, {"a": ["b"], "b": ["a"]})
    machines = {"a": a, "b": b}
    senders = {}
    for site, m in machines.items():
        senders[site] = m.gazelink("send", "--site", site, "--bind", m.endpoint(5551), "--config-dir", cfg[site],
                                   "--stats", str(tmp_path / f"send-{site}.json"))
        senders[site].wait_for(r"CURVE on: this site \w, trusting")
    receivers = {}
    for site, other in (("a", "b"), ("b", "a")):
        receivers[site] = machines[site].gazelink(
            "receive", "--site", site, "--peer", f"{other}={machines[other].endpoint(5551)}",
            "--track-head", machines[site].endpoint(5551),  # its own sender, over CURVE too
            "--config-dir", cfg[site], *RENDER, "--duration", "9", "--video", str(tmp_path / f"{site}.mp4"),
            "--timeline", str(tmp_path / f"timeline-{site}.jsonl"), "--stats", str(tmp_path / f"receive-{site}.json"))
    for out in receivers.values():
        text = out.finish()
        assert out.proc.wait() == 0, text
    for out in senders.values():
        assert "refused" not in stop(out)  # the peer and our own receiver (--track-head) were let in
    for site, other in (("a", "b"), ("b", "a")):
        stats = json.loads((tmp_path / f"receive-{site}.json").read_text())
        assert stats["received"]["gaze"] >= stream_floor(stats, 60) and stats["dropped_total"] == 0, stats
        assert stats["blink_events"] >= 2 and stats["missed_blinks"] == 0, stats  # every blink counted
        assert other in stats["clock_offset_ns"]  # the clock channel works, encrypted too
        assert {"you", ""} <= looks(tmp_path / f"timeline-{site}.jsonl", other)  # at the viewer and away
        assert (tmp_path / f"{site}.mp4").stat().st_size > 10_000
        assert stats["received"]["head"] > 30


def test_strangers_read_nothing_and_cannot_answer_clocks(lan, tmp_path):
    a, b, s = lan.machine("a"), lan.machine("b"), lan.machine("s")
    cfg = introduce(tmp_path, {"a": a.endpoint(5551), "b": b.endpoint(5551)}, {"a": ["b"], "b": ["a"]})
    a_public = KeyStore(cfg["a"]).keys().public.decode()
    sender = a.gazelink("send", "--site", "a", "--bind", a.endpoint(5551), "--config-dir", cfg["a"], "-v")
    sender.wait_for("CURVE on")
    # The stranger knows a's address and public key (both are public) but has no trusted key.
    spy = s.python("-m", "tests.support.stranger", "listen", "--connect", a.endpoint(5551), f"--server-key={a_public}")
    spy.wait_for("ready")
    # A forged clock at the stranger's address; b is misdirected to it (as by a poisoned name).
    forger = s.python("-m", "tests.support.stranger", "clock", "--bind", s.endpoint(5552),
                      "--admit", f"b={KeyStore(cfg['b']).keys().public.decode()}")
    forger.wait_for("ready")
    receiver = b.gazelink("receive", "--site", "b", "--peer", f"a={a.endpoint(5551)}", "--config-dir", cfg["b"],
                          "--clock", f"a={s.endpoint(5552)}", *RENDER, "--duration", "4",
                          "--video", str(tmp_path / "b.mp4"), "--stats", str(tmp_path / "receive-b.json"))
    sender.wait_for(rf"refused a connection from {s.address}: its key SHA256:\S+ is not trusted")
    text = receiver.finish()
    assert receiver.proc.wait() == 0, text
    assert f"{s.endpoint(5552)} did not prove the key trusted for it" in text  # b is told, once
    assert text.count("did not prove") == 1
    assert last_json(stop(spy)) == {"frames": 0, "marked": 0}
    assert last_json(stop(forger)) == {"answered": 0}
    stop(sender)
    stats = json.loads((tmp_path / "receive-b.json").read_text())
    assert stats["received"]["gaze"] > 30  # the trusted receiver got a's frames meanwhile
    assert "a" not in stats["clock_offset_ns"]  # and believed no forged clock


def test_three_sites_through_a_hub_no_injection_no_takeover(lan, tmp_path):
    hub, s = lan.machine("hub"), lan.machine("s")
    sites = {name: lan.machine(name) for name in ("a", "b", "c")}
    xsub, xpub = hub.endpoint(5550), hub.endpoint(5560)
    addresses = {"hub": xsub} | {name: m.endpoint(5551) for name, m in sites.items()}
    cfg = introduce(tmp_path, addresses, {"hub": ["a", "b", "c"]} | {name: ["hub"] for name in sites})
    hub_public = KeyStore(cfg["hub"]).keys().public.decode()
    hub_out = hub.gazelink("hub", "--xsub", xsub, "--xpub", xpub, "--clock-bind", hub.endpoint(5570),
                           "--config-dir", cfg["hub"],
                           "--stats", str(tmp_path / "hub.json"))
    hub_out.wait_for("CURVE on")
    senders = {name: m.gazelink("send", "--site", name, "--layout", THREE_SITES, "--connect", xsub,
                                "--bind", m.endpoint(5551), "--config-dir", cfg[name])
               for name, m in sites.items()}
    # A stranger injects as a; site c (trusted) tries to take over a's id.
    intruder = s.python("-m", "tests.support.stranger", "publish", "--connect", xsub, f"--server-key={hub_public}")
    usurper = sites["c"].python("-m", "tests.support.stranger", "publish", "--connect", xsub,
                                f"--server-key={hub_public}", "--config-dir", cfg["c"])
    # b's own listener counts frames with the forged sequence number among all it reads.
    witness = sites["b"].python("-m", "tests.support.stranger", "listen", "--connect", xpub,
                                f"--server-key={hub_public}", "--config-dir", cfg["b"])
    witness.wait_for("ready")
    receivers = {name: m.gazelink("receive", "--site", name, "--layout", THREE_SITES, "--connect", xpub,
                                  "--clock", f"hub={hub.endpoint(5570)}",
                                  "--config-dir", cfg[name], *RENDER, "--duration", "6",
                                  "--video", str(tmp_path / f"{name}.mp4"),
                                  "--timeline", str(tmp_path / f"timeline-{name}.jsonl"),
                                  "--stats", str(tmp_path / f"receive-{name}.json"))
                 for name, m in sites.items()}
    recorder = sites["b"].gazelink("record", str(tmp_path / "b.gzr"), "--connect", xpub, "--config-dir", cfg["b"])
    hub_out.wait_for(rf"refused a connection from {s.address}")
    hub_out.wait_for(r"site c tried to publish as site 'a'; dropped")
    for out in receivers.values():
        text = out.finish()
        assert out.proc.wait() == 0, text
    witnessed = last_json(stop(witness))
    stop(recorder)
    for out in (intruder, usurper, *senders.values()):
        stop(out)
    stop(hub_out)
    hub_stats = json.loads((tmp_path / "hub.json").read_text())
    assert hub_stats["dropped"]["wrong_site"] > 0 and hub_stats["forwarded"] > 300
    assert witnessed["frames"] > 100 and witnessed["marked"] == 0  # nothing injected reached a viewer
    recorded = list(RecordingReader(tmp_path / "b.gzr"))
    assert len(recorded) > 100  # `gazelink record` through the hub, over CURVE
    for name in sites:
        stats = json.loads((tmp_path / f"receive-{name}.json").read_text())
        assert stats["received"]["gaze"] >= stream_floor(stats, 60) and stats["dropped_total"] == 0, stats
        assert "hub" in stats["clock_offset_ns"]  # the hub's clock service, over CURVE
        others = set(sites) - {name}
        seen = {site for line in (tmp_path / f"timeline-{name}.jsonl").read_text().splitlines()
                for site in json.loads(line)["avatars"]}
        assert seen == others


if sys.platform != "linux":  # pragma: no cover
    pytestmark = pytest.mark.skip("network namespaces are Linux's")


def test_through_a_bad_network_latency_is_the_networks_and_bounded(lan, tmp_path):
    """100 ms one way, ±10 ms jitter, 5 % of chunks stalled for a retransmission (gazelink.relay)."""
    a, b = lan.machine("a"), lan.machine("b")
    cfg = introduce(tmp_path, {"a": a.endpoint(5551), "b": b.endpoint(5551)}, {"b": ["a"], "a": ["b"]})
    sender = a.gazelink("send", "--site", "a", "--bind", a.endpoint(5551), "--config-dir", cfg["a"])
    sender.wait_for("CURVE on")
    relays = [b.python("-m", "gazelink.relay", "--listen", f"{b.address}:{6550 + port - 5550}",
                       "--to", f"{a.address}:{port}", "--delay-ms", "100", "--jitter-ms", "10", "--loss", "0.05")
              for port in (5551, 5552)]
    for relay in relays:
        relay.wait_for("relay .* -> ")
    receiver = b.gazelink("receive", "--site", "b", "--peer", f"a={b.endpoint(6551)}", "--config-dir", cfg["b"],
                          "--clock", f"a={b.endpoint(6552)}", *RENDER, "--duration", "9",
                          "--video", str(tmp_path / "b.mp4"), "--stats", str(tmp_path / "receive-b.json"))
    text = receiver.finish()
    assert receiver.proc.wait() == 0, text
    relay_logs = [stop(relay) for relay in relays]
    stop(sender)
    assert any(int(line.rsplit(", ", 1)[1].split()[0]) > 0 for log in relay_logs for line in log.splitlines()
               if "stalls" in line)  # losses did happen
    stats = json.loads((tmp_path / "receive-b.json").read_text())
    latency = stats["one_way_latency_ms"]
    assert stats["received"]["gaze"] >= stream_floor(stats, 60) and stats["dropped_total"] == 0, stats
    # Blink events arrive (TCP loses nothing). Not asserted: `missed_blinks`, which counts a blink
    # as missed when a gaze sample's blink counter overtakes its event; here the event's own
    # connection may be the one stalled, so the event is late, not lost (a receiver-side finding).
    assert stats["received"]["blink"] >= 2, stats
    assert latency["p50"] >= 90, latency  # the network's delay is what shows ...
    assert latency["p99"] < 100 + 200 + 10 + 500, latency  # ... bounded by one stall (plus a margin)


def test_record_and_replay_across_machines_over_curve(lan, tmp_path):
    a, b = lan.machine("a"), lan.machine("b")
    cfg = introduce(tmp_path, {"a": a.endpoint(5551), "b": b.endpoint(5551)}, {"a": ["b"], "b": ["a"]})
    sender = a.gazelink("send", "--site", "a", "--bind", a.endpoint(5551), "--config-dir", cfg["a"])
    sender.wait_for("CURVE on")
    recorder = b.gazelink("record", str(tmp_path / "a.gzr"), "--connect", a.endpoint(5551), "--config-dir", cfg["b"],
                          "--duration", "3")
    text = recorder.finish()
    assert recorder.proc.wait() == 0, text
    stop(sender)
    recorded = list(RecordingReader(tmp_path / "a.gzr"))
    assert len(recorded) > 60
    # a replays its own recording; b receives it as a's, over CURVE
    replay = a.gazelink("replay", str(tmp_path / "a.gzr"), "--site", "a", "--bind", a.endpoint(5551),
                        "--config-dir", cfg["a"], "--loop", "--wait", "1")
    replay.wait_for("CURVE on")
    receiver = b.gazelink("receive", "--site", "b", "--peer", f"a={a.endpoint(5551)}", "--config-dir", cfg["b"],
                          *RENDER, "--duration", "3", "--video", str(tmp_path / "b.mp4"),
                          "--stats", str(tmp_path / "receive-b.json"))
    text = receiver.finish()
    assert receiver.proc.wait() == 0, text
    stop(replay)
    stats = json.loads((tmp_path / "receive-b.json").read_text())
    assert stats["received"]["gaze"] >= stream_floor(stats, 30) and stats["dropped_total"] == 0, stats


def test_a_site_killed_is_named_after_3_s_of_silence_and_is_back_when_restarted(lan, tmp_path):
    a, b = lan.machine("a"), lan.machine("b")
    cfg = introduce(tmp_path, {"a": a.endpoint(5551), "b": b.endpoint(5551)}, {"a": ["b"], "b": ["a"]})
    send = ["send", "--site", "a", "--bind", a.endpoint(5551), "--config-dir", cfg["a"]]
    sender = a.gazelink(*send)
    receiver = b.gazelink("receive", "--site", "b", "--peer", f"a={a.endpoint(5551)}", "--config-dir", cfg["b"],
                          *RENDER, "--video", str(tmp_path / "b.mp4"), "--stats", str(tmp_path / "receive-b.json"))
    receiver.wait_for("site a joined")
    sender.proc.kill()  # no goodbye: as a crash or a pulled cable looks
    sender.proc.wait()
    receiver.wait_for(rf"nothing from site a at {a.endpoint(5551)} for 3 s")
    restarted = a.gazelink(*send)
    receiver.wait_for(rf"site a at {a.endpoint(5551)} is back")
    stop(receiver)
    stop(restarted)
    stats = json.loads((tmp_path / "receive-b.json").read_text())
    assert stats["received"]["gaze"] > 0 and stats["dropped_total"] == 0
