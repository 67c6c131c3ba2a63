"""Waiting on live `gazelink` subprocesses by what they do, never by how long they usually take."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TypeVar

import zmq

from gazelink.protocol import codec
from gazelink.protocol.transport import Subscriber

T = TypeVar("T")
#: how long a wait may take before the test fails as hung; far above any real wait, so it is no
#: speed limit (pytest-timeout is the suite's backstop)
HANG_S = 120.0


def clean_env(**extra: str) -> dict[str, str]:
    """The test process's environment without any GAZELINK_* setting, plus `extra`."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("GAZELINK_")}
    env.pop("WAYLAND_DISPLAY", None)
    return env | extra


def gazelink(*args: str, env: dict[str, str] | None = None, cwd: Path | None = None,
             **popen: object) -> subprocess.Popen:
    """`gazelink ARGS` started, with a clean environment unless `env` is given (build it with
    `clean_env`)."""
    return subprocess.Popen([sys.executable, "-m", "gazelink", *args], env=env or clean_env(), cwd=cwd, **popen)


def run(*args: str, env: dict[str, str] | None = None, cwd: Path | None = None,
        **kwargs: object) -> subprocess.CompletedProcess:
    """`gazelink ARGS` run to its end (text output captured), with a clean environment unless `env` is given."""
    options: dict[str, object] = {"capture_output": True, "text": True, "timeout": HANG_S} | kwargs
    return subprocess.run([sys.executable, "-m", "gazelink", *args], env=env or clean_env(), cwd=cwd,
                          **options)  # type: ignore[call-overload]


def ready(path: Path, proc: subprocess.Popen) -> dict[str, str]:
    """What `proc` wrote to its `--ready-file PATH` once bound (`publish`, `clock`, ...): the
    endpoints the OS gave it. Fails if it exits first."""
    def written() -> dict[str, str] | None:
        try:
            return json.loads(path.read_text())  # written whole or not at all (renamed into place)
        except FileNotFoundError:
            return None

    return wait_until(f"{path.name} from {proc.args[3:5]}", written, [proc])


def listening(*args: str, ready_file: Path, env: dict[str, str] | None = None, cwd: Path | None = None,
              **popen: object) -> tuple[subprocess.Popen, dict[str, str]]:
    """`gazelink ARGS --ready-file READY_FILE` started and bound: the process and the endpoints
    it reports (give its own endpoints port 0, `tests.support.ports.ANY`)."""
    proc = gazelink(*args, "--ready-file", str(ready_file), env=env, cwd=cwd, **popen)
    try:
        return proc, ready(ready_file, proc)
    except BaseException:
        proc.kill()
        proc.wait()
        raise


def wait_until(what: str, check: Callable[[], T | None], alive: Sequence[subprocess.Popen] = (),
               every_s: float = 0.05) -> T:
    """Poll `check` until it returns something; fail if a process in `alive` exits first."""
    end = time.monotonic() + HANG_S
    while time.monotonic() < end:
        got = check()
        if got is not None and got is not False:
            return got
        for proc in alive:
            if proc.poll() is not None:
                stream = proc.stderr or proc.stdout  # stderr, or the output it was merged into
                said = stream.read() if stream else ""
                said = (said.decode(errors="replace") if isinstance(said, bytes) else said)[-2000:]
                raise AssertionError(f"{what}: {proc.args[3:5]} exited ({proc.returncode}) before it happened\n{said}")
        time.sleep(every_s)
    raise AssertionError(f"{what}: not after {HANG_S:.0f} s (hung?)")


def wait_for_state(endpoint: str, site: str, alive: Sequence[subprocess.Popen] = ()) -> codec.Frame:
    """The first state frame a publisher at `endpoint` sends for `site`: it is up and sending.
    On a context of its own, so that what it waits on is the publisher alone."""
    ctx = zmq.Context()
    sub = Subscriber([endpoint], context=ctx)
    sub.follow(site)
    try:
        def arrived() -> codec.Frame | None:
            got = sub.poll(50)
            return codec.decode_frame(got[0].data) if got else None

        return wait_until(f"state from {site} at {endpoint}", arrived, alive, every_s=0.0)
    finally:
        sub.close()
        ctx.destroy(linger=0)


def context_delivers(ctx: zmq.Context, guard_s: float = HANG_S) -> bool:
    """Whether a frame still goes through `ctx` over TCP loopback, i.e. its I/O thread runs. A
    blocked one (libzmq blocks it on a monitor event it cannot deliver) silences every socket on
    the context at once, and every later network test in the process fails for no reason of
    its own."""
    pull = ctx.socket(zmq.PULL)
    push = ctx.socket(zmq.PUSH)
    try:
        for sock in (pull, push):
            sock.setsockopt(zmq.LINGER, 0)
        port = pull.bind_to_random_port("tcp://127.0.0.1")
        push.connect(f"tcp://127.0.0.1:{port}")
        push.send(b"alive?")
        return bool(pull.poll(int(guard_s * 1000)))  # a hang guard: a running thread answers in ms
    finally:
        push.close()
        pull.close()


def stop(proc: subprocess.Popen) -> int:
    """SIGTERM (a command's clean stop: it writes its outputs) and its exit code."""
    if proc.poll() is None:
        proc.terminate()
    try:
        return proc.wait(timeout=HANG_S)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        raise AssertionError(f"{proc.args[3:5]} did not stop on SIGTERM") from None


def kept_pace(stats: dict) -> bool:
    """Whether a receiver drew (nearly) every tick: at most a tenth of its frames stood in for
    ticks it was too late for (its `frames` and `late_frames`)."""
    return stats["late_frames"] <= 0.1 * max(1, stats["frames"])


def stream_floor(stats: dict, paced: int) -> int:
    """How many conflated state samples a receiver must have taken: `paced` when it kept pace;
    else some (5, or half the frames it drew if it drew fewer than ten; at least one). State is
    conflated, so a receiver that a loaded machine slows takes fewer, newer samples, about one
    per frame it draws: how many depends on the machine's speed, not on what was sent
    (`kept_pace` tells which case a run was)."""
    drawn = stats["frames"] - stats["late_frames"]
    return paced if kept_pace(stats) else max(1, min(5, drawn // 2))
