"""A peer for the meeting tests, run inside a namespace: `python -m tests.support.stranger ACTION`.

- `listen`: subscribe to everything at --connect, proving --server-key; on SIGTERM print
  {"frames": N, "marked": M} (M: frames with the marker sequence number MARK_SEQ).
- `publish`: publish gaze under --as-site, sequence number MARK_SEQ, until SIGTERM.
- `clock`: answer clock probes at --bind, 10 s ahead, to anyone it can.

Its identity: the key pair in --config-dir (a trusted one), else a fresh key no one trusts.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import time

from gazelink.keys import KeyStore
from gazelink.protocol import codec
from gazelink.protocol.messages import GazeState, TrackingState
from gazelink.protocol.transport import ClockServer, Peer, Publisher, Security, Tap, curve_keypair

MARK_SEQ = 4242


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("action", choices=("listen", "publish", "clock"))
    p.add_argument("--connect")
    p.add_argument("--bind")
    p.add_argument("--server-key", default="")
    p.add_argument("--as-site", default="a")
    p.add_argument("--config-dir")
    p.add_argument("--admit", action="append", default=[], help="SITE=KEY the forged clock admits")
    args = p.parse_args()
    keys = KeyStore(args.config_dir).keys() if args.config_dir else curve_keypair()
    admit = dict(item.split("=", 1) for item in args.admit)
    security = Security(keys, {s: k.encode() for s, k in admit.items()}, args.as_site)
    stopped = []
    signal.signal(signal.SIGTERM, lambda *_: stopped.append(1))
    server_key = args.server_key.encode() or None
    if args.action == "listen":
        tap = Tap([Peer(args.connect, server_key)], security=security)
        print("ready", flush=True)
        frames = marked = 0
        while not stopped:
            for r in tap.poll(20):
                frames += 1
                marked += codec.decode_frame(r.data).packet.seq == MARK_SEQ
        print(json.dumps({"frames": frames, "marked": marked}), flush=True)
    elif args.action == "publish":
        pub = Publisher(args.connect, bind=False, server_key=server_key, security=security)
        print("ready", flush=True)
        body = GazeState((0.0, 1.2, 0.9), 1.0, 1.0, 1.0, TrackingState.TRACKING, "", 0)
        sent = 0
        while not stopped:
            pub.send(codec.encode_frame(args.as_site, body, MARK_SEQ, time.monotonic_ns()))
            sent += 1
            time.sleep(0.01)
        print(json.dumps({"sent": sent}), flush=True)
    else:
        server = ClockServer(args.bind, clock=lambda: time.monotonic_ns() + 10**10, security=security)
        print("ready", flush=True)
        while not stopped:
            server.serve(20)
        print(json.dumps({"answered": server.answered}), flush=True)
    sys.exit(0)


if __name__ == "__main__":
    main()
