"""`gazelink bridge`: re-emit one site's gazelink stream as LSL, Pupil Network API, VMC and/or
VRChat OSC (docs/interop.md)."""

from __future__ import annotations

import argparse
import json
import logging
import time
from collections.abc import Sequence
from pathlib import Path

from gazelink.commands.common import Fatal, StopFlag, configure_logging, env_default, log_effective, run_command
from gazelink.commands.ready import ReadyFile, add_ready_option
from gazelink.interop.output import Output
from gazelink.protocol.layout import LayoutError, SessionLayout, load_layout
from gazelink.protocol.transport import ClockClient, Subscriber, TransportError, clock_endpoint_for

log = logging.getLogger("gazelink.bridge")
OUTPUTS = ("lsl", "pupil", "vmc", "vrchat")


def parse_outputs(text: str) -> list[str]:
    names = [n.strip() for n in text.split(",") if n.strip()]
    bad = [n for n in names if n not in OUTPUTS]
    if bad or not names:
        raise Fatal(f"--out: expected a comma-separated list of {', '.join(OUTPUTS)}, got {text!r}")
    return list(dict.fromkeys(names))


def parse_host_port(text: str, what: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 1 <= int(port) <= 65535:
        raise Fatal(f"{what}: expected HOST:PORT, e.g. 127.0.0.1:9000, got {text!r}")
    return host, int(port)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="gazelink bridge", description=__doc__)
    p.add_argument("--site", default=env_default("BRIDGE_SITE", "a"), help="the site whose stream to re-emit")
    p.add_argument("--layout", default=env_default("LAYOUT", None), help="session layout TOML (default: bundled)")
    p.add_argument("--peer", default=env_default("BRIDGE_PEER", None),
                   help="that site's publish endpoint (e.g. tcp://127.0.0.1:5551)")
    p.add_argument("--connect", default=None, help="or a proxy's XPUB endpoint carrying it")
    p.add_argument("--clock", default=None, help="its clock server (default: --peer's port + 1)")
    p.add_argument("--out", default=env_default("BRIDGE_OUT", "lsl"), help="any of lsl,pupil,vmc,vrchat")
    p.add_argument("--lsl-name", default=None, help="LSL stream name (default gazelink-SITE)")
    p.add_argument("--pupil-remote", default="tcp://127.0.0.1:50020",
                   help="Pupil Remote endpoint to bind (port 0: one the OS chooses; --ready-file says which)")
    p.add_argument("--vmc", default="127.0.0.1:39539", metavar="HOST:PORT", help="VMC Marionette to send to")
    p.add_argument("--vmc-rate", type=float, default=60.0, help="VMC sends per second")
    p.add_argument("--vrchat", default="127.0.0.1:9000", metavar="HOST:PORT", help="VRChat's OSC port")
    p.add_argument("--vrchat-rate", type=float, default=30.0, help="VRChat sends per second")
    p.add_argument("--duration", type=float, default=0.0, help="seconds to run (0: until interrupted)")
    p.add_argument("--stats", default=None, help="write a JSON summary here at exit")
    add_ready_option(p)
    p.add_argument("-v", "--verbose", action="store_true")
    return p


def build_outputs(names: Sequence[str], args: argparse.Namespace, layout: SessionLayout) -> list[Output]:
    """The outputs asked for (each imports its own library here: pylsl, msgpack, python-osc)."""
    site = layout.site(args.site)
    outs: list[Output] = []
    try:
        for name in names:
            if name == "lsl":
                from gazelink.interop.lsl import LslOutput

                targets = [s.id for s in layout.sites if s.id != site.id]
                outs.append(LslOutput(args.lsl_name or f"gazelink-{site.id}", site.id, targets))
            elif name == "pupil":
                from gazelink.interop.mapping import DisplayPlane
                from gazelink.interop.pupil import PupilOutput

                centre, rot = site.display_pose()
                outs.append(PupilOutput(DisplayPlane(centre, rot, site.display.width, site.display.height),
                                        args.pupil_remote))
            elif name == "vmc":
                from gazelink.interop.vmc import VmcOutput

                outs.append(VmcOutput(*parse_host_port(args.vmc, "--vmc"), rate_hz=args.vmc_rate))
            elif name == "vrchat":
                from gazelink.interop.vrchat import VrchatOutput

                outs.append(VrchatOutput(*parse_host_port(args.vrchat, "--vrchat"), rate_hz=args.vrchat_rate))
    except ImportError as exc:
        for out in outs:
            out.close()
        raise Fatal(f"--out {name}: {exc.name} is not installed (pip install 'gazelink[interop]')") from None
    except BaseException:
        for out in outs:
            out.close()
        raise
    return outs


def listening(outputs: Sequence[Output]) -> dict[str, str]:
    """The one socket a bridge listens on: Pupil Remote's (Pupil's clients ask it for the rest)."""
    if not any(out.name == "pupil" for out in outputs):
        return {}
    from gazelink.interop.pupil import PupilOutput  # msgpack: only when the Pupil output is there

    pupil = next(out for out in outputs if isinstance(out, PupilOutput))
    return {"pupil_remote": pupil.remote.endpoint}


def _run(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    configure_logging(args.verbose)
    names = parse_outputs(args.out)
    layout = load_layout(args.layout)
    site = layout.site(args.site)
    endpoint = args.connect or args.peer
    if not endpoint:
        raise Fatal("nothing to bridge from: give --peer ENDPOINT (the sender's) or --connect ENDPOINT (a proxy's)")
    clock_ep = args.clock or (clock_endpoint_for(args.peer) if args.peer and not args.connect else None)
    if clock_ep is None:
        log.warning("bridge: no clock server (--clock): capture times are taken as this machine's clock")
    log_effective("bridge", {"site": site.id, "from": endpoint, "clock": clock_ep or "none", "out": ",".join(names),
                             "duration": args.duration or "until stopped"})
    from gazelink.interop.bridge import Bridge
    from gazelink.interop.mapping import seated_head

    ready = ReadyFile(args.ready_file, "bridge")
    outputs = build_outputs(names, args, layout)
    clock = time.monotonic_ns
    sub = Subscriber([endpoint], clock=clock)
    sub.follow(site.id)
    client = ClockClient(clock_ep, "bridge", clock=clock) if clock_ep else None
    bridge = Bridge(sub, site.id, outputs, seated_head(site.seat.eyes, site.seat.yaw_deg),
                    clock_client=client, clock=clock)
    stop = StopFlag().install()
    end = clock() + int(args.duration * 1e9) if args.duration > 0 else None
    try:
        ready.announce(listening(outputs))
        while not stop.stopped and (end is None or clock() < end):
            bridge.step(timeout_ms=2)
    finally:
        ready.close()
        stats = bridge.stats()
        bridge.close()
    log.info("bridge: %s", stats)
    if args.stats:
        Path(args.stats).write_text(json.dumps(stats, indent=2))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return run_command(_run, argv, (LayoutError, TransportError))
