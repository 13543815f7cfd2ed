r"""The GP decision function: from the vegetation ratio of the current image to "continue" or "descend to h'".

The paper (Stache et al., ECMR 2021) fits two GPs but does not say how h' follows from them.
This module defines the rule.

Data (collected offline on the initialisation field, see planner.initialisation):
  O = rows (dsigma, dh),     dh = h_max - h',  dsigma = sigma_hmax - sigma_h'
      (each row also keeps sigma_hmax, the ratio at which it was seen);
  I = rows (dsigma, dmIoU),  dmIoU = mIoU_hmax - mIoU_h'.
O grows online (one row per descent on the mission field); I never changes online.

Models (scikit-learn GaussianProcessRegressor, kernel ConstantKernel * RBF + WhiteKernel,
hyperparameters by maximum log marginal likelihood, normalize_y=True so the zero-mean prior is
on the standardised targets):
  O-GP  rho(dh):        inputs dh, targets rho = dsigma / sigma_hmax (the *relative* change of
                        the vegetation ratio a descent by dh reveals).  Rows with
                        sigma_hmax < sigma_min_ratio (default 0.01) are left out of this fit:
                        their ratio is dominated by noise.  Predictive mean m_O(dh).
  I-GP  dmIoU(dsigma):  inputs dsigma, targets dmIoU.  Predictive mean m_I(dsigma).

Rule, for the sigma just observed at h_max and each candidate level h' < h_max:
  predicted change       dsigma_hat(sigma, h') = sigma * m_O(h_max - h')
  predicted gain         G(sigma, h')  = m_I(0) - m_I(dsigma_hat(sigma, h'))
                         (mIoU the region gains by the descent, relative to a descent that
                         reveals no change; so G(0, h') = 0)
  monotone envelope      G*(sigma, h') = piecewise-linear interpolation over a fixed grid
                         0 = s_0 < s_1 < ... < s_K = 1 of  max_{k' <= k} G(s_k', h')
  score                  S(sigma, h')  = G*(sigma, h') - lambda * T(h')
  decision               h* = argmax_{h'} S(sigma, h')  (ties: the higher h', it is cheaper);
                         descend to h* iff S(sigma, h*) > 0 and G*(sigma, h*) > min_gain,
                         otherwise continue.  sigma = 0 always continues.
T(h') = descent_time_s(h') is the extra flight time of the descent (injected; the conductor
computes it with the same Ruckig limits as the flight); with chained descents (planner.route),
a region whose row neighbour is already chosen at the same h' is priced at chained_time_s(h').  lambda is the price of time in mIoU per
second (planner.strategies.make_strategy).  The mission uses the slope of the lawnmower curve on
the initialisation field, per h_max region:
  lambda = max(0, mean_regions(mIoU_{h_min} - mIoU_{h_max})) / dT_lm(h_min),
  dT_lm(h) = (mission time of the whole-field lawnmower at h - at h_max) / number of h_max regions,
so a region is re-observed only where a descent gains accuracy faster than flying the whole field
at the lowest level would; that is what puts an adaptive mission above the lawnmower curve.
Without lawnmower times the fallback is the gain of the next level h_1 per second of its descent,
  lambda = max(0, mean_regions(mIoU_{h_1} - mIoU_{h_max})) / T(h_1).
A user value may replace either.

Properties (unit-tested): G* is non-decreasing in sigma for every h' (the running max of a
function on a grid, interpolated linearly), so max_{h'} S is non-decreasing in sigma: more
vegetation never makes descending less likely (the chosen h' may change).  The GP alone does not
guarantee this; the envelope enforces it.  Zero vegetation gives G* = 0 and continues.
Observations with dsigma ~ 0 pull m_O towards 0 and so shrink every G: later descents become
rarer.  The output is always one of the level altitudes or "continue".  With frozen=True
observations are ignored (the non-adaptive strategy).

Cost: the hyperparameters are learned on at most hyper_points rows (default 64) and the model is
then conditioned, hyperparameters fixed, on at most max_points rows (default 400).  A capped
subset keeps the newest half of the cap (online rows are appended last) plus an evenly spaced
subset of the older rows.  The optimizer starts from a data-informed kernel (length scale at half
the input spread; n_restarts_optimizer=0 by default, more on request, random_state fixed) and an
online refit starts from the previous hyperparameters; this keeps a fit of ~200 rows under 50 ms
(`python -m sim.bench` times it).  After each fit G* is tabulated on the
sigma grid, so a decision is an interpolation.
"""
from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable, Sequence

import numpy as np

from planner.gp import DEFAULT_MAX_POINTS, fit_gp

if TYPE_CHECKING:
    from sklearn.gaussian_process.kernels import Kernel

DEFAULT_SIGMA_MIN_RATIO = 0.01
DEFAULT_MIN_GAIN = 1e-3
DEFAULT_GRID_SIZE = 201


@dataclass(frozen=True)
class Decision:
    """What to do at an h_max waypoint: descend to altitude_m, or continue (altitude_m None)."""

    descend: bool
    altitude_m: float | None
    details: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.descend != (self.altitude_m is not None):
            raise ValueError(f"Decision: descend={self.descend} needs altitude_m set exactly when descending, got {self.altitude_m!r}")


def field_time_price(miou_hmax: Sequence[float], miou_next: Sequence[float], descent_time_next_s: float) -> float:
    """lambda (mIoU per second): mean region gain of flying one level lower, per second of that descent."""
    a, b = np.asarray(miou_hmax, dtype=float), np.asarray(miou_next, dtype=float)
    if a.shape != b.shape or a.size == 0:
        raise ValueError(f"field_time_price: need equal, non-empty mIoU lists, got {a.shape} and {b.shape}")
    if not (descent_time_next_s > 0):
        raise ValueError(f"field_time_price: descent time must be > 0 s, got {descent_time_next_s!r}")
    ok = np.isfinite(a) & np.isfinite(b)
    if not ok.any():
        raise ValueError("field_time_price: no region has a finite mIoU at both levels")
    return max(0.0, float(np.mean(b[ok] - a[ok]))) / float(descent_time_next_s)


def monotone_envelope(values: np.ndarray) -> np.ndarray:
    """Running maximum along the last axis: the smallest non-decreasing function above `values`."""
    return np.maximum.accumulate(values, axis=-1)


def checked_candidates(
    candidate_altitudes: Sequence[float], h_max: float, time_price_per_s: float,
    descent_time_s: Callable[[float], float], chained_time_s: Callable[[float], float] | None,
) -> tuple[tuple[float, ...], np.ndarray, np.ndarray]:
    """(altitudes, descent times, chained times) a rule chooses among, checked: the altitudes in
    (0, h_max), the price finite and >= 0, every time finite and >= 0. The chained time is that of
    a region whose row neighbour is descended at the same h' (planner.route); the descent time
    when none is given."""
    cands = tuple(sorted(float(h) for h in candidate_altitudes))
    if not cands or any(not (0 < h < h_max) for h in cands):
        raise ValueError(f"candidate_altitudes must be non-empty and in (0, h_max={h_max}), got {list(candidate_altitudes)}")
    if not (time_price_per_s >= 0 and math.isfinite(time_price_per_s)):
        raise ValueError(f"time_price_per_s must be a finite value >= 0 (mIoU per second), got {time_price_per_s!r}")
    times = np.array([float(descent_time_s(h)) for h in cands])
    chained = np.array([float(chained_time_s(h)) for h in cands]) if chained_time_s is not None else times
    for name, t in (("descent_time_s", times), ("chained_time_s", chained)):
        if not np.all(np.isfinite(t)) or np.any(t < 0):
            raise ValueError(f"{name} must return finite times >= 0 s, got {t.tolist()}")
    return cands, times, chained


class GPDecisionRule:
    """The rule of the module docstring, with O updated online unless frozen."""

    def __init__(
        self,
        o_rows: np.ndarray,
        i_rows: np.ndarray,
        h_max: float,
        candidate_altitudes: Sequence[float],
        descent_time_s: Callable[[float], float],
        time_price_per_s: float,
        *,
        frozen: bool = False,
        chained_time_s: Callable[[float], float] | None = None,
        min_gain: float = DEFAULT_MIN_GAIN,
        sigma_min_ratio: float = DEFAULT_SIGMA_MIN_RATIO,
        max_points: int = DEFAULT_MAX_POINTS,
        n_restarts_optimizer: int = 0,
        random_state: int = 0,
        grid_size: int = DEFAULT_GRID_SIZE,
    ) -> None:
        """o_rows: n x 3 (dsigma, dh, sigma_hmax); i_rows: m x 2 (dsigma, dmIoU)."""
        o = np.asarray(o_rows, dtype=float)
        i = np.asarray(i_rows, dtype=float)
        if o.ndim != 2 or o.shape[1] != 3:
            raise ValueError(f"o_rows must be n x 3 (dsigma, dh, sigma_hmax), got shape {o.shape}")
        if i.ndim != 2 or i.shape[1] != 2 or i.shape[0] == 0:
            raise ValueError(f"i_rows must be m x 2 (dsigma, dmIoU) with m >= 1, got shape {i.shape}")
        if not (h_max > 0):
            raise ValueError(f"h_max must be > 0 m, got {h_max!r}")
        self.candidates, self.times_s, self.chained_times_s = checked_candidates(
            candidate_altitudes, h_max, time_price_per_s, descent_time_s, chained_time_s)
        if grid_size < 2:
            raise ValueError(f"grid_size must be >= 2, got {grid_size!r}")
        self.h_max = float(h_max)
        self.time_price_per_s = float(time_price_per_s)
        self.frozen = bool(frozen)
        self.min_gain = float(min_gain)
        self.sigma_min_ratio = float(sigma_min_ratio)
        self.max_points = int(max_points)
        self.random_state = int(random_state)
        self.sigma_grid = np.linspace(0.0, 1.0, grid_size)
        self._o = o.copy()
        self._n_online = 0
        self._i_gp = fit_gp(i[:, 0], i[:, 1], max_points=max_points, n_restarts_optimizer=n_restarts_optimizer,
                            random_state=random_state)
        self._i_at_zero = float(self._i_gp.predict(np.zeros((1, 1)))[0])
        self._fit_o(n_restarts_optimizer, kernel=None)

    # ----------------------------------------------------------------- fitting
    @property
    def o_rows(self) -> np.ndarray:
        """Current O (dsigma, dh, sigma_hmax), offline rows first, then online rows."""
        return self._o.copy()

    @property
    def n_online(self) -> int:
        return self._n_online

    def _fit_o(self, n_restarts: int, kernel: Kernel | None) -> None:
        usable = self._o[:, 2] >= self.sigma_min_ratio
        if not usable.any():
            raise ValueError(
                f"O has no row with sigma_hmax >= {self.sigma_min_ratio}: cannot fit the relative change of sigma"
            )
        rows = self._o[usable]
        rho = rows[:, 0] / rows[:, 2]
        self._o_gp = fit_gp(rows[:, 1], rho, max_points=self.max_points, n_restarts_optimizer=n_restarts,
                            random_state=self.random_state, kernel=kernel)
        self._tabulate()

    def _tabulate(self) -> None:
        from threadpoolctl import threadpool_limits

        with threadpool_limits(limits=1, user_api="blas"):
            self._tabulate_unlimited()

    def _tabulate_unlimited(self) -> None:
        dh = self.h_max - np.array(self.candidates)
        self.rho_mean = self._o_gp.predict(dh[:, None])
        dsig = self.rho_mean[:, None] * self.sigma_grid[None, :]
        m_i = self._i_gp.predict(dsig.reshape(-1, 1)).reshape(dsig.shape)
        self.gain_raw = self._i_at_zero - m_i
        self.gain_table = monotone_envelope(self.gain_raw)

    def observe_descent(self, sigma_hmax: float, sigma_hprime: float, h_max: float, h_prime: float) -> bool:
        """Add the descent's (dsigma, dh) to O and refit (warm start); returns False when frozen."""
        for name, v in (("sigma_hmax", sigma_hmax), ("sigma_hprime", sigma_hprime)):
            if not (0.0 <= v <= 1.0):
                raise ValueError(f"{name} must be a ratio in [0, 1], got {v!r}")
        if not (0 < h_prime < h_max):
            raise ValueError(f"need 0 < h_prime < h_max, got h_prime={h_prime!r}, h_max={h_max!r}")
        self._check_h_max(h_max)
        if self.frozen:
            return False
        self._o = np.vstack([self._o, [sigma_hmax - sigma_hprime, h_max - h_prime, sigma_hmax]])
        self._n_online += 1
        self._fit_o(0, kernel=self._o_gp.kernel_)
        return True

    # ---------------------------------------------------------------- deciding
    def _check_h_max(self, h_max: float) -> None:
        if abs(h_max - self.h_max) > 1e-6 * max(1.0, self.h_max):
            raise ValueError(f"h_max {h_max!r} m differs from the rule's h_max {self.h_max!r} m")

    def gains(self, sigma: float) -> np.ndarray:
        """G*(sigma, h') for every candidate (ascending altitude)."""
        return np.array([np.interp(sigma, self.sigma_grid, row) for row in self.gain_table])

    def predicted_dsigma(self, sigma: float) -> np.ndarray:
        return sigma * self.rho_mean

    def decide(self, sigma: float, h_max: float, chained_altitude: float | None = None) -> Decision:
        if not (isinstance(sigma, numbers.Real) and 0.0 <= float(sigma) <= 1.0):
            raise ValueError(f"sigma must be a vegetation ratio in [0, 1], got {sigma!r}")
        self._check_h_max(h_max)
        sigma = float(sigma)
        if sigma <= 0.0:
            return Decision(False, None, {"reason": "no vegetation", "sigma": sigma})
        g = self.gains(sigma)
        times = np.where([chained_altitude is not None and abs(h - chained_altitude) < 1e-6 for h in self.candidates],
                         self.chained_times_s, self.times_s)
        scores = g - self.time_price_per_s * times
        # highest altitude first so that ties go to the cheaper descent
        order = list(range(len(self.candidates)))[::-1]
        best = max(order, key=lambda k: (scores[k], self.candidates[k]))
        details = {
            "sigma": sigma,
            "candidates_m": list(self.candidates),
            "gain": g.tolist(),
            "time_s": times.tolist(),
            "score": scores.tolist(),
            "time_price_per_s": self.time_price_per_s,
            "predicted_dsigma": self.predicted_dsigma(sigma).tolist(),
        }
        if scores[best] > 0.0 and g[best] > self.min_gain:
            details["reason"] = "gain worth its time"
            return Decision(True, self.candidates[best], details)
        details["reason"] = "gain not worth its time"
        return Decision(False, None, details)
