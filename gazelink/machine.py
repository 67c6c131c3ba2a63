"""What the benchmarks ran on, for their result files.

The same 2-core VM kind here has come with and without AVX-512 (and its BF16), which moves every
inference timing by up to 2x, so the results name the CPU and its vector extensions, not only
the platform.
"""

from __future__ import annotations

import os
import platform
from pathlib import Path


def cpu_fields(cpuinfo: str) -> tuple[str, list[str]]:
    """The CPU's model name and its vector extensions (AVX*, AMX*, FMA) from /proc/cpuinfo's text."""
    name = ""
    flags: list[str] = []
    for line in cpuinfo.splitlines():
        key, _, value = line.partition(":")
        if key.strip() == "model name" and not name:
            name = value.strip()
        elif key.strip() == "flags" and not flags:
            flags = value.split()
    return name, sorted(f for f in flags if f.startswith(("avx", "amx", "fma")))


def describe() -> dict[str, object]:
    """Platform, CPU model, CPUs this process may use, vector extensions, Python."""
    try:
        name, vector = cpu_fields(Path("/proc/cpuinfo").read_text())
    except OSError:
        name, vector = "", []
    return {"platform": platform.platform(), "cpu": name or platform.processor() or platform.machine(),
            "cpus": len(os.sched_getaffinity(0)), "vector": vector, "python": platform.python_version()}
