"""How long this process has been running: wall time since it started, interpreter start-up included.

Speed targets are "from process start", so they must count the imports too; Linux says when the
process started (/proc/self/stat, in clock ticks since boot) and how long ago boot was
(/proc/uptime). Elsewhere the age falls back to the time since this module was imported.
"""
from __future__ import annotations

import os
import time

_IMPORTED = time.perf_counter()


def process_age_s() -> float:
    """Wall seconds since this process started (about 10 ms resolution on Linux)."""
    try:
        with open("/proc/self/stat") as fh:
            stat = fh.read()
        start_ticks = int(stat.rsplit(")", 1)[1].split()[19])  # field 22, after the command name
        with open("/proc/uptime") as fh:
            uptime = float(fh.read().split()[0])
        return max(0.0, uptime - start_ticks / os.sysconf("SC_CLK_TCK"))
    except (OSError, ValueError, IndexError):
        return time.perf_counter() - _IMPORTED
