"""How many threads the network may use now: the cores nobody else is running on.

PyTorch's OpenMP threads spin while they wait for each other at the end of every layer. That is
the fastest on a quiet machine (19 ms per 480 x 360 image with 2 threads here, against 35 ms with
one), but when another process holds one of the two cores the partner thread is descheduled and
the spinner burns the other core meanwhile: with one busy sibling process the median image took
383 ms, up to 0.8 s (all measured here). Making the threads wait passively (OMP_WAIT_POLICY)
removes the spinning but costs every call on a quiet machine (35-47 ms with 2 threads).

The root cause is oversubscription, so the fix is not to oversubscribe: before each call the
network uses as many threads as there are cores free of other runnable threads (/proc/stat
"procs_running" less this process's own running threads, the smallest of the last few samples
so that a passing blip does not count).
With one busy sibling it runs on one thread (about 38 ms), without spinning.
"""
from __future__ import annotations

import os
from collections import deque

PROC_STAT = "/proc/stat"


def available_cpus() -> int:
    """CPUs this process may run on (its affinity mask), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def runnable_threads(path: str = PROC_STAT) -> int | None:
    """Threads in the running state system-wide right now, this one included (None where unknown)."""
    try:
        with open(path) as fh:
            for line in fh:
                if line.startswith("procs_running"):
                    return int(line.split()[1])
    except (OSError, ValueError, IndexError):
        return None
    return None


def own_running_threads(task_dir: str = "/proc/self/task") -> int | None:
    """This process's threads in the running state now (the calling one included; None where unknown)."""
    try:
        entries = list(os.scandir(task_dir))
    except OSError:
        return None
    n = 0
    for entry in entries:
        try:
            with open(os.path.join(entry.path, "stat")) as fh:
                text = fh.read()
        except OSError:  # the thread ended meanwhile
            continue
        state_at = text.rfind(")") + 2  # the state follows "(comm) "
        n += text[state_at:state_at + 1] == "R"
    return n


def competing_runnable_threads(path: str = PROC_STAT, task_dir: str = "/proc/self/task") -> int | None:
    """Runnable threads system-wide, this one included but none of this process's others.

    This process's own threads do not compete for the network's cores: most are the network's
    OpenMP workers, which spin for a while after each call. Counted, they took a thread from the
    next call on a quiet machine about one call in three."""
    total = runnable_threads(path)
    if total is None:
        return None
    own = own_running_threads(task_dir)
    return total if own is None else max(1, total - own + 1)


class ThreadBudget:
    """Threads for the next compute call: free cores, between 1 and `max_threads`.

    sample() reads the runnable-thread count; the budget is max_threads minus the other runnable
    threads, taking the smallest count of the last `history` samples.
    """

    def __init__(self, max_threads: int | None = None, history: int = 3, read=competing_runnable_threads) -> None:
        self.max_threads = max(1, int(max_threads if max_threads is not None else available_cpus()))
        self._read = read
        self._recent: deque[int] = deque(maxlen=max(1, int(history)))

    def threads(self) -> int:
        running = self._read()
        if running is None:
            return self.max_threads
        self._recent.append(max(0, running - 1))  # the others: not this thread
        busy = min(self._recent)
        return max(1, min(self.max_threads, available_cpus() - busy))
