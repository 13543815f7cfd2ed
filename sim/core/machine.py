"""Which CPU this is: its model and the flags that decide how fast the network's kernels run.

Why here: every speed figure names the CPU it came from (the benches, the trials, the learned
baseline's metadata, the precision cache's key), and platform.processor() is empty on Linux.
"""
from __future__ import annotations

import os
import platform
from pathlib import Path

CPU_FLAGS = ("amx_bf16", "avx512_bf16", "avx512_vnni", "avx512f", "avx2")
"""The /proc/cpuinfo flags that decide how fast bf16 and fp32 convolutions are."""


def read_cpuinfo(path: str | Path = "/proc/cpuinfo") -> dict[str, str]:
    """The first processor's fields of /proc/cpuinfo ({} where unreadable, e.g. not Linux)."""
    info: dict[str, str] = {}
    try:
        text = Path(path).read_text(errors="replace")
    except OSError:
        return info
    for line in text.splitlines():
        if not line.strip():
            if info:
                break
            continue
        key, sep, value = line.partition(":")
        if sep:
            info.setdefault(key.strip(), value.strip())
    return info


def cpu_model(info: dict[str, str] | None = None) -> str:
    info = read_cpuinfo() if info is None else info
    return info.get("model name") or platform.processor() or platform.machine() or "unknown"


def cpu_flags(info: dict[str, str] | None = None) -> list[str]:
    """Those of CPU_FLAGS this CPU has, in CPU_FLAGS order."""
    info = read_cpuinfo() if info is None else info
    have = set(info.get("flags", "").split())
    return [f for f in CPU_FLAGS if f in have]


def cpu_description(info: dict[str, str] | None = None) -> str:
    """One line naming the CPU for a report: model, the relevant flags, and the core count."""
    info = read_cpuinfo() if info is None else info
    flags = cpu_flags(info)
    return f"{cpu_model(info)} ({', '.join(flags) if flags else 'none of ' + '/'.join(CPU_FLAGS)}), {os.cpu_count()} cores"
