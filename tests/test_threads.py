"""The network's thread budget: free cores, between one and the maximum, steady under blips."""
from __future__ import annotations

from sim.core.threads import ThreadBudget, available_cpus, runnable_threads


def _budget(samples, max_threads=2):
    it = iter(samples)
    return ThreadBudget(max_threads=max_threads, read=lambda: next(it))


def test_quiet_machine_gets_every_thread_and_a_busy_one_fewer():
    cpus = available_cpus()
    quiet = _budget([1, 1, 1])
    assert [quiet.threads() for _ in range(3)] == [min(2, cpus)] * 3
    busy = _budget([1 + cpus] * 3)  # every core taken by others
    assert [busy.threads() for _ in range(3)] == [1, 1, 1]


def test_a_passing_blip_does_not_take_a_thread_but_lasting_load_does():
    if available_cpus() < 2:
        return
    b = _budget([1, 3, 1, 2, 2, 2])  # others: 0, 2 (blip), 0, then 1 for a while
    assert [b.threads() for _ in range(6)] == [2, 2, 2, 2, 2, 1]


def test_unknown_load_keeps_the_maximum():
    assert _budget([None], max_threads=2).threads() == 2


def test_proc_stat_is_read_here():
    n = runnable_threads()
    assert n is None or n >= 1
