"""Machines on one box: network namespaces on a private Ethernet, for the meeting tests.

`Lan` makes a switch (a bridge in a namespace of its own) and, per `machine()`, a namespace
joined to it by a veth pair, with an address in 10.231.0.0/24 (private; these namespaces are
the only ones that carry it). Processes run inside with `ip netns exec`. Everything is torn
down on `close()`: processes killed, namespaces deleted (which deletes their links).

Needs root and `ip netns` (iproute2); `Lan.unavailable()` says why not, for a skip.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import threading
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from tests.support.live import clean_env

SUBNET = "10.231.0"
ROOT = Path(__file__).resolve().parents[2]
#: Guards against a hung child, never a speed requirement: the events waited for come in seconds.
HANG_GUARD_S = 120.0


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, text=True)


class Output:
    """A process's combined output, read in a thread, so a test can wait for a line."""

    def __init__(self, proc: subprocess.Popen[str]) -> None:
        self.proc = proc
        self.lines: list[str] = []
        self._changed = threading.Condition()
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            with self._changed:
                self.lines.append(line.rstrip("\n"))
                self._changed.notify_all()
        with self._changed:
            self._changed.notify_all()

    def wait_for(self, pattern: str, *, after: int = 0) -> str:
        """The first line matching `pattern` from line `after` on; fails if the process ends
        without one."""
        return self.lines[self.wait_for_lines(pattern, 1, after=after)[0]]

    def wait_for_lines(self, pattern: str, count: int, *, after: int = 0) -> list[int]:
        """The indices of the first `count` lines matching `pattern` from line `after` on, once
        there are that many; fails if the process ends first."""
        rx = re.compile(pattern)
        with self._changed:
            while True:
                found = [i for i in range(after, len(self.lines)) if rx.search(self.lines[i])][:count]
                if len(found) == count:
                    return found
                if not self._thread.is_alive():
                    raise AssertionError(f"ended with {len(found)} of {count} lines matching {pattern!r}:\n"
                                         + self.text)
                if not self._changed.wait(HANG_GUARD_S):
                    raise AssertionError(f"hung waiting for {pattern!r}:\n" + self.text)

    def matching(self, pattern: str, *, after: int = 0) -> list[re.Match[str]]:
        """The matches of `pattern` in the lines so far, from line `after` on."""
        rx = re.compile(pattern)
        with self._changed:
            return [m for line in self.lines[after:] if (m := rx.search(line)) is not None]

    def finish(self) -> str:
        self._thread.join(HANG_GUARD_S)
        return self.text

    @property
    def text(self) -> str:
        return "\n".join(self.lines)


@dataclass
class Machine:
    name: str
    netns: str
    address: str
    procs: list[subprocess.Popen[str]] = field(default_factory=list)

    def endpoint(self, port: int) -> str:
        return f"tcp://{self.address}:{port}"

    def start(self, argv: Sequence[str], env: dict[str, str] | None = None) -> Output:
        """Run `argv` inside this machine (its output merged and captured), with no GAZELINK_*
        setting but those in `env`."""
        proc = subprocess.Popen(["ip", "netns", "exec", self.netns, *argv], cwd=ROOT, text=True,
                                env=clean_env(**(env or {})), stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        self.procs.append(proc)
        return Output(proc)

    def gazelink(self, *args: str, env: dict[str, str] | None = None) -> Output:
        return self.start([sys.executable, "-m", "gazelink", *args], env)

    def python(self, *args: str) -> Output:
        return self.start([sys.executable, *args])


class Lan:
    def __init__(self, tag: str) -> None:
        self.tag = re.sub(r"[^a-z0-9]", "", tag.lower())[:6] + str(os.getpid() % 100000)
        self.switch = f"gzl-{self.tag}-sw"
        self.machines: list[Machine] = []
        _ip("netns", "add", self.switch)
        try:
            _ip("-n", self.switch, "link", "add", "br0", "type", "bridge")
            _ip("-n", self.switch, "link", "set", "br0", "up")
        except BaseException:
            self.close()
            raise

    @staticmethod
    def unavailable() -> str | None:
        """Why namespaces cannot be made here, or None."""
        if os.geteuid() != 0:
            return "network namespaces need root"
        if shutil.which("ip") is None:
            return "iproute2's `ip` is not installed"
        probe = f"gzl-probe-{os.getpid()}"
        done = subprocess.run(["ip", "netns", "add", probe], capture_output=True, text=True)
        if done.returncode != 0:
            return f"`ip netns add` is not permitted here: {done.stderr.strip()}"
        subprocess.run(["ip", "netns", "del", probe], capture_output=True)
        return None

    def machine(self, name: str) -> Machine:
        n = len(self.machines) + 1
        m = Machine(name, f"gzl-{self.tag}-{name}", f"{SUBNET}.{n}")
        _ip("netns", "add", m.netns)
        self.machines.append(m)
        port = f"gz{self.tag[-6:]}{n}"[:15]  # interface names: 15 characters at most
        _ip("-n", self.switch, "link", "add", port, "type", "veth", "peer", "name", "eth0", "netns", m.netns)
        _ip("-n", self.switch, "link", "set", port, "master", "br0")
        _ip("-n", self.switch, "link", "set", port, "up")
        _ip("-n", m.netns, "addr", "add", f"{m.address}/24", "dev", "eth0")
        _ip("-n", m.netns, "link", "set", "eth0", "up")
        _ip("-n", m.netns, "link", "set", "lo", "up")
        return m

    def close(self) -> None:
        for m in self.machines:
            for proc in m.procs:
                if proc.poll() is None:
                    proc.kill()
                proc.wait()
        for netns in [m.netns for m in self.machines] + [self.switch]:
            subprocess.run(["ip", "netns", "del", netns], capture_output=True)
