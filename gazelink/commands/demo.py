"""`gazelink demo`: a two-site session on loopback, end to end.

Starts, as separate processes with real ZeroMQ sockets: a sender and a receiver per site
(the scripted participants look at each other's eyes, look away and blink) and a recorder.
Writes into the output folder a WebM (VP9, plays in browsers) of what each viewer sees, a PNG
contact sheet, the session recording, summary.json (messages sent/received/dropped per site,
one-way latency) and index.html, a page showing all of it.
"""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from gazelink import report_pages
from gazelink.commands.common import Fatal, output_folder, run_command
from gazelink.protocol.layout import LayoutError, SessionLayout, load_layout
from gazelink.commands.options import number, whole



def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="gazelink demo", description=__doc__)
    p.add_argument("--out", default="gazelink-out/demo", help="output folder (default: gazelink-out/demo)")
    p.add_argument("--duration", type=number(above=0.0, hi=3600.0), default=10.0,
                   help="seconds of session (default 10)")
    p.add_argument("--width", type=whole(16, 7680), default=640)
    p.add_argument("--height", type=whole(16, 4320), default=360)
    p.add_argument("--fps", type=number(1.0, 240.0), default=30.0)
    p.add_argument("--seed", type=whole(0, 2**32 - 1), default=1)
    p.add_argument("--sites", type=int, choices=(2, 3), default=2,
                   help="2: peer to peer (bundled default layout); 3: three sites meeting at a proxy "
                        "(bundled three-sites layout)")
    p.add_argument("--layout", default=None, help="session layout TOML (default: bundled)")
    p.add_argument("--force", action="store_true", help="replace the outputs of an earlier demo in --out")
    return p


def _label(img: np.ndarray, text: str, color: tuple[int, int, int]) -> np.ndarray:
    out = img.copy()
    cv2.rectangle(out, (0, 0), (out.shape[1], 22), (0, 0, 0), -1)
    cv2.putText(out, text, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.48, color, 1, cv2.LINE_AA)
    return out


def classify(entry: dict) -> str:
    """'blink', 'contact' (an avatar meets the viewer's eyes), 'away' (none does) or 'moving'."""
    avatars = list(entry["avatars"].values())
    if not avatars:
        return "none"
    if any(max(av["lids"]) < 0.35 for av in avatars):
        return "blink"
    if any(max(av["gaze_to_viewer_deg"]) < 1.0 for av in avatars):
        return "contact"
    if all(min(av["gaze_to_viewer_deg"]) > 5.0 for av in avatars):
        return "away"
    return "moving"


def describe(entry: dict, names: dict[str, str]) -> str:
    """Who looks at whom: 'B->you', 'B->C', 'B->-' (at neither); ASCII, for OpenCV's font."""
    parts = []
    for site, av in entry["avatars"].items():
        seen = av.get("looking_at", "")
        parts.append(f"{site.upper()}->{'you' if seen == 'you' else (seen.upper() or '-')}")
    return " ".join(parts)


def pick_moments(timeline: list[dict], count: int = 6) -> list[tuple[dict, str]]:
    """One eye-contact, one look-away and one blink moment (if any), then evenly spaced ones."""
    chosen: list[tuple[dict, str]] = []
    for wanted in ("contact", "away", "blink"):
        for entry in timeline[len(timeline) // 10:]:
            if classify(entry) == wanted:
                chosen.append((entry, wanted))
                break
    step = max(1, len(timeline) // (count - len(chosen) + 1))
    for entry in timeline[step::step][: count - len(chosen)]:
        chosen.append((entry, classify(entry)))
    return sorted(chosen, key=lambda c: c[0]["t"])


def contact_sheet(out: Path, fps: float, names: dict[str, str], sites: list[str]) -> Path:
    colors = {"contact": (80, 220, 80), "away": (255, 180, 80), "blink": (80, 200, 255)}  # BGR
    rows = []
    for site in sites:
        timeline = [json.loads(line) for line in (out / f"timeline-{site}.jsonl").read_text().splitlines()]
        cap = cv2.VideoCapture(str(out / f"site-{site}.webm"))
        total = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        tiles = []
        for entry, kind in pick_moments(timeline):
            cap.set(cv2.CAP_PROP_POS_FRAMES, min(total - 1, round(entry["t"] * fps)))
            ok, frame = cap.read()
            if not ok:
                continue
            frame = cv2.resize(frame, (320, 180), interpolation=cv2.INTER_AREA)
            text = f"at {site.upper()} t={entry['t']:.1f}s {kind}: {describe(entry, names)}"
            tiles.append(_label(frame, text, colors.get(kind, (220, 220, 220))))
        cap.release()
        if tiles:
            rows.append(np.hstack(tiles + [np.zeros_like(tiles[0])] * (6 - len(tiles))))
    if not rows:
        raise Fatal(f"the videos in {out} could not be read back")
    path = out / "contact_sheet.png"
    cv2.imwrite(str(path), np.vstack(rows))
    return path


@dataclass(frozen=True)
class DemoConfig:
    """One demo session: which sites of which layout, for how long, drawn how, written where."""

    out: Path
    sites: tuple[str, ...]
    layout: str | None = None
    duration_s: float = 10.0
    width: int = 640
    height: int = 360
    fps: float = 30.0
    seed: int = 1

    def __post_init__(self) -> None:
        if not 2 <= self.duration_s <= 600:
            raise ValueError("--duration must be 2..600 seconds")

    @property
    def outputs(self) -> list[Path]:
        """What a demo writes that a second one must not overwrite without --force."""
        return [self.out / f"site-{s}.webm" for s in self.sites] + [self.out / "summary.json",
                                                                    self.out / "session.gzr"]


#: Every process of a demo binds where the OS chooses and says where in its ready file.
ANY_PORT = "tcp://127.0.0.1:0"
Start = Callable[[str, list[str]], None]
Bound = Callable[[str], dict[str, str]]


def _launch_session(config: DemoConfig, start: Start, bound: Bound) -> None:
    """Start every process of the session: per site a sender and a receiver, a recorder, and —
    for more than two sites — the proxy they meet at. Only the receivers have a duration (the
    videos' length); the others run until `run_session` stops them once every receiver is done,
    so a receiver that starts late on a busy machine still sees its whole duration of gaze.
    `start(name, argv)` starts one with `--ready-file` (the proxy and the senders, which bind
    port 0); `bound(name)` waits until it has bound and gives its endpoints."""
    args, sites, out = config, list(config.sites), config.out
    py = [sys.executable, "-m", "gazelink"]
    layout_args = ["--layout", args.layout] if args.layout else []
    proxy = None
    if len(sites) > 2:
        start("proxy", py + ["proxy", "--xsub", ANY_PORT, "--xpub", ANY_PORT])
        proxy = bound("proxy")
    for s in sites:
        publish = ["--connect", proxy["xsub"], "--clock-bind", ANY_PORT] if proxy else ["--bind", ANY_PORT]
        start(f"send-{s}", py + ["send", "--site", s, *publish, "--duration", "0",  # until stopped
                                 "--seed", str(args.seed + ord(s)), "--stats", str(out / f"send-{s}.json")]
              + layout_args)
    senders = {s: bound(f"send-{s}") for s in sites}  # started together, waited for in turn
    taps = [proxy["xpub"]] if proxy else [senders[s]["publish"] for s in sites]
    start("record", py + ["record", str(out / "session.gzr"), "--force"]
          + [x for ep in taps for x in ("--connect", ep)] + layout_args)
    for s in sites:
        others = [o for o in sites if o != s]
        if proxy:
            clocks = [x for o in others for x in ("--clock", f"{o}={senders[o]['clock']}")]
            inputs = ["--connect", proxy["xpub"]] + clocks
            head = []  # the viewer's own head pose reaches the receiver through the proxy too
        else:  # each sender's clock on its publish port + 1, where a receiver dials it
            inputs = [x for o in others for x in ("--peer", f"{o}={senders[o]['publish']}")]
            head = ["--track-head", senders[s]["publish"]]
        start(f"receive-{s}", py + ["receive", "--site", s, *inputs, *head, "--duration", str(args.duration_s),
                                    "--width", str(args.width), "--height", str(args.height), "--fps", str(args.fps),
                                    "--samples", "0", "--video", str(out / f"site-{s}.webm"),
                                    "--stats", str(out / f"receive-{s}.json"),
                                    "--timeline", str(out / f"timeline-{s}.jsonl"), "--force"] + layout_args)


def _run(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    if args.sites == 3 and args.layout is None:
        args.layout = "three-sites"
    layout = load_layout(args.layout)
    sites = layout.site_ids()[: args.sites]
    if len(sites) < args.sites:
        raise Fatal(f"{layout.source} has {len(layout.sites)} sites; --sites {args.sites} needs as many")
    try:
        config = DemoConfig(Path(args.out), tuple(sites), args.layout, args.duration, args.width, args.height,
                            args.fps, args.seed)
    except ValueError as exc:
        raise Fatal(str(exc)) from None
    existing = [str(p) for p in config.outputs if p.exists()]
    if existing and not args.force:
        raise Fatal(f"{config.out} already holds a demo ({existing[0]}); pass --force or choose --out")
    how = "through a proxy" if len(sites) > 2 else "peer to peer"
    print(f"demo: {len(sites)} sites on loopback ({how}) for {config.duration_s:.0f} s -> {config.out}/", flush=True)
    run_session(config)
    summary_sites = summarise(config, layout)
    out = config.out
    for s, info in summary_sites.items():
        lat = info["one_way_latency_ms"] or {}
        print(f"site {s}: sent {sum(info['sent_by_this_site'].values())} "
              f"received {sum(info['received_from_others'].values())} "
              f"dropped {info['decode_errors']} latency p50 {lat.get('p50', float('nan')):.2f} ms "
              f"p99 {lat.get('p99', float('nan')):.2f} ms")
    print(f"videos:        {'  '.join(str(out / f'site-{s}.webm') for s in sites)}")
    print(f"contact sheet: {out / 'contact_sheet.png'}")
    print(f"summary:       {out / 'summary.json'}")
    print(f"recording:     {out / 'session.gzr'}")
    print(f"report:        {report_pages.demo_page(out)}")
    return 0


def run_session(config: DemoConfig) -> None:
    """Run the session's processes to their end, with a progress line; one that fails is one
    line naming it and its log's last line."""
    out = config.out
    output_folder(out)
    for path in config.outputs:
        path.unlink(missing_ok=True)
    procs: dict[str, subprocess.Popen[bytes]] = {}
    logs = {}

    def ready_file(name: str) -> Path:
        return out / f"ready-{name}.json"

    def start(name: str, cmd: list[str]) -> None:
        logs[name] = open(out / f"{name}.log", "wb")  # noqa: SIM115
        if not name.startswith(("record", "receive-")):  # these bind nothing
            ready_file(name).unlink(missing_ok=True)  # left by a demo that was killed
            cmd = cmd + ["--ready-file", str(ready_file(name))]
        procs[name] = subprocess.Popen(cmd, stdout=logs[name], stderr=subprocess.STDOUT)

    def bound(name: str) -> dict[str, str]:
        """The endpoints `name` bound, once it has (it writes its ready file then)."""
        while True:
            try:
                return json.loads(ready_file(name).read_text())  # renamed into place: whole or absent
            except FileNotFoundError:
                if procs[name].poll() is not None:
                    tail = (out / f"{name}.log").read_text(errors="replace").strip().splitlines()[-1:]
                    raise Fatal(f"{name} exited with {procs[name].returncode} before it was listening: "
                                f"{tail[0] if tail else ''} (logs in {out})") from None
            time.sleep(0.02)

    t0 = time.monotonic()
    shown = ""
    try:
        _launch_session(config, start, bound)
        viewers = [p for name, p in procs.items() if name.startswith("receive-")]
        others = {name: p for name, p in procs.items() if not name.startswith("receive-")}
        while any(p.poll() is None for p in viewers) and all(p.poll() is None for p in others.values()):
            elapsed = time.monotonic() - t0
            progress = f"demo: {min(elapsed, config.duration_s):4.1f} / {config.duration_s:.0f} s"
            if sys.stdout.isatty():
                print(f"\r{progress}", end="", flush=True)
            elif int(elapsed * 2) % 4 == 0 and progress != shown:  # the last one once, not per wait
                print(progress, flush=True)
                shown = progress
            time.sleep(0.5)
            if elapsed > config.duration_s + 60:
                raise Fatal("the session did not finish in time; see the logs in " + str(out))
        for p in others.values():  # the receivers are done: senders, recorder and proxy end cleanly
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in others.values():
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
        for f in logs.values():
            f.close()
    if sys.stdout.isatty():
        print()
    failed = {n: p.returncode for n, p in procs.items() if p.returncode != 0}
    if failed:
        name = next(iter(failed))
        tail = (out / f"{name}.log").read_text(errors="replace").strip().splitlines()[-1:]
        raise Fatal(f"{name} exited with {failed[name]}: {tail[0] if tail else ''} (logs in {out})")


def summarise(config: DemoConfig, layout: SessionLayout) -> dict[str, dict[str, Any]]:
    """Per site, from the processes' stats files: what was sent and received, latency, frames;
    then the contact sheet and summary.json."""
    out, sites = config.out, list(config.sites)
    summary_sites: dict[str, dict[str, Any]] = {}
    for s in sites:
        sent = json.loads((out / f"send-{s}.json").read_text())
        recv = json.loads((out / f"receive-{s}.json").read_text())
        summary_sites[s] = {
            "sent_by_this_site": sent["sent"], "received_from_others": recv["received"], "dropped": recv["dropped"],
            "decode_errors": recv["dropped_total"], "blink_events_received": recv["blink_events"],
            "missed_blinks": recv["missed_blinks"], "one_way_latency_ms": recv["one_way_latency_ms"],
            "clock_offset_ns": recv["clock_offset_ns"], "render_ms": recv["render_ms"],
            "frames": recv["frames"], "late_frames": recv["late_frames"], "video": str(out / f"site-{s}.webm")}
    names = {s.id: s.display_name for s in layout.sites}
    sheet = contact_sheet(out, config.fps, names, sites)
    summary = {"duration_s": config.duration_s, "sites": summary_sites, "contact_sheet": str(sheet),
               "recording": str(out / "session.gzr"), "layout": layout.source,
               "notes": "one_way_latency_ms: sender capture -> receiver loop takes the message "
                        "(clock offset estimated NTP-style; includes waiting while a frame renders)"}
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary_sites


def main(argv: Sequence[str] | None = None) -> int:
    return run_command(_run, argv, (LayoutError,))
