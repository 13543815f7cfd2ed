"""The GP decision rule: cold and warm fits, building the rule, one decision."""
from __future__ import annotations

import time

import numpy as np

from planner.decision import GPDecisionRule
from planner.gp import fit_gp


def bench_decision(n_points: int = 200, repeats: int = 5, seed: int = 0) -> dict:
    """Median wall times (ms) of the GP fits on made-up O/I-like data of n_points rows.

    Returns cold fits as done offline (default restarts) and warm online refits (0 restarts, started
    from the previous hyperparameters), plus one full GPDecisionRule construction and decide().
    """

    rng = np.random.default_rng(seed)
    levels = np.array([5.5, 8.25, 11.0, 13.75])
    h_max = 16.5
    dh = h_max - rng.choice(levels, n_points)
    sig = rng.uniform(0.02, 0.5, n_points)
    dsig = -sig * 0.1 * dh / 11.0 + rng.normal(0.0, 0.01, n_points)
    dmiou = -3.0 * np.abs(dsig) + rng.normal(0.0, 0.02, n_points)

    def median_ms(fn) -> float:
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t0)
        return 1000.0 * float(np.median(times))

    cold = fit_gp(dsig, dmiou)
    rule = GPDecisionRule(np.c_[dsig, dh, sig], np.c_[dsig, dmiou], h_max, levels, lambda h: 60.0 / h, 1e-4)
    return {
        "gp_points": n_points,
        "fit_cold_ms": median_ms(lambda: fit_gp(dsig, dmiou)),
        "fit_warm_ms": median_ms(lambda: fit_gp(dsig, dmiou, n_restarts_optimizer=0, kernel=cold.kernel_)),
        "rule_init_ms": median_ms(
            lambda: GPDecisionRule(np.c_[dsig, dh, sig], np.c_[dsig, dmiou], h_max, levels, lambda h: 60.0 / h, 1e-4)
        ),
        "decide_ms": median_ms(lambda: rule.decide(0.3, h_max)),
    }
