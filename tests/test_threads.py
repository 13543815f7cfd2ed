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


def _fake_proc(tmp_path, procs_running: int, states: list[str]):
    stat = tmp_path / "stat"
    stat.write_text(f"cpu  1 2 3\nprocs_running {procs_running}\nprocs_blocked 0\n")
    tasks = tmp_path / "task"
    for i, state in enumerate(states):
        (tasks / str(100 + i)).mkdir(parents=True)
        (tasks / str(100 + i) / "stat").write_text(f"{100 + i} (py thread) {state} 1 2 3\n")
    return str(stat), str(tasks)


def test_this_process_spinning_workers_do_not_count_as_competition(tmp_path):
    from sim.core.threads import competing_runnable_threads, own_running_threads

    # 3 running system-wide: this thread and its own spinning OpenMP worker, plus one other process
    stat, tasks = _fake_proc(tmp_path, 3, ["R", "R", "S"])
    assert own_running_threads(tasks) == 2
    assert competing_runnable_threads(stat, tasks) == 2  # this thread + the other process
    budget = ThreadBudget(max_threads=2, read=lambda: competing_runnable_threads(stat, tasks))
    assert budget.threads() == max(1, min(2, available_cpus() - 1))  # one core is the other process's


def test_unreadable_task_list_falls_back_to_the_system_count(tmp_path):
    from sim.core.threads import competing_runnable_threads

    stat, _ = _fake_proc(tmp_path, 2, [])
    assert competing_runnable_threads(stat, str(tmp_path / "missing")) == 2
