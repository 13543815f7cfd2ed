r"""The field-gain rule: descend where a closer look buys more of the *field's* objective per
second than the lawnmower would.

The objective is the mission's (sim.core.objective: field mIoU by default, or the crop/weed mIoU,
or weed IoU); below "mIoU" stands for it.

The paper's rule prices the gain in per-image mIoU as a function of the vegetation ratio sigma.
The field metric, however, rewards getting each class right where it is: a weed patch seen at
3 cm/px loses most of its weed IoU, which is a large share of the whole field's weed class, while
a bare region loses nothing. This rule predicts, per region, the rise of the field mIoU that a
descent to h' buys, from what the h_max image shows, with two models as the paper has two GPs:

  reveal model R (online, no ground truth needed): how a descent by dh changes the predicted
      class shares, R(x, dh) -> (dcrop, dweed) = shares at h' minus shares at h_max, where
      x = (crop, weed, uncertainty) of the h_max image (a RegionSummary). Fitted offline on the
      init field's regions at every level, and refitted after every descent of the mission with
      the shares the descent revealed.
  value model V (offline, from ground truth): the per-region-equivalent field gain z of a
      descent, V(x, dh, dcrop, dweed) -> z, fitted on the init field's regions and lower levels
      with the reveal each one showed. V reads the h_max summary itself (the gain is mostly in
      how much vegetation there is and how unsure the network is of it: the reveal alone is a
      poor predictor, misclassifications cancel in the shares) and the reveal, which at decision
      time is R's prediction, so what the mission learns about reveals still moves later gains.
      Kernel: anisotropic RBF plus a linear term on standardised inputs, so a region beyond the
      init field's range (more weed, a less sure network) extrapolates the trend, not the mean.

The gain z: z = n_regions x (field mIoU with that one region seen at h' - field mIoU with all at
h_max), from the regions' confusion matrices, each rescaled to the region's ground area
(InitialisationData.field_gains). Rescaled so, z is close to additive over regions, which is what
lets a rule price one region's descent on its own (README, Decision rules, has the measurements).

For the summary x just observed at h_max and each candidate h' < h_max:
  reveal  (dc, dw), (sc, sw) = mean and standard deviation of R(x, h_max - h')
  gain    G(h') = V(x, dh, dc, dw)                  (beta = 0)
          G(h') = max over the corners (dc +- beta sc, dw +- beta sw) and the mean of
                  V_mean + beta V_std               (beta > 0: upper confidence bound, so a region
                  unlike anything seen, where R and V are unsure, can be worth a look)
  score   S(h') = G(h') - lambda T(h')
  descend to argmax S (ties to the higher, cheaper h') iff S > 0 and G > min_gain.
T(h') is the descent's extra mission time, or, for a region whose neighbour in the row is being
descended at the same h' (chained descents, planner.route), the cheaper chained time. lambda is
the slope of the init field's lawnmower curve where it leaves h_max, in the same units: the
steepest chord from h_max to a lower level h_k,
  lambda = max(0, max_k dF_lm(h_k) / dT_lm(h_k)),
dF_lm(h_k) the rise of the init field's mIoU when every region is seen at h_k (the same rescaled
confusions) and dT_lm(h_k) the extra time per h_max region of the whole-field lawnmower at h_k.
A descent is then taken only when it buys field mIoU faster than flying the whole field lower
would, i.e. when it moves the mission above the lawnmower curve. (A descent flies down and back
up for one region; the lawnmower spreads that over the field, so only regions with much more
than the mean gain clear this price.) A bare region with a confident network gains ~0 and continues.

The steepest chord is a cautious price: a concave lawnmower curve is steepest where it leaves
h_max, and a mission with several descents ends where the curve is flatter. With fit_price the
rule instead chooses lambda = s x the chord, s from FITTED_PRICE_SCALES, cross-fitted on the init
field: its regions split into two halves in coverage order (two halves of the field), the models
fitted on one half fly the other half's region tiles (planner.tile_mission, frozen, as the oracle
scores) at every s, and the s whose two missions lie furthest above their halves' own lawnmower
curves (summed; ties to the larger s) prices the rule fitted on the whole init field. Scored in
sample instead, the models know every init region's gain and every s looks good (on a 1 ha farm
field +0.025 mIoU above the curve even at s = 1); cross-fitted, s sees what the models predict
for ground they were not fitted on. Nothing of the test field enters; the regime map measures it.
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from planner.decision import DEFAULT_MIN_GAIN, Decision, check_price, checked_candidates, choose
from planner.gp import StandardisedGP, fit_gp_nd
from planner.initialisation import InitialisationData
from planner.pricing import PricingContext
from planner.rule import DescentOutcome, Rule, check_init_matches
from sim.core.objective import check_objective
from sim.core.summary import RegionSummary


def reveal_rows(init: InitialisationData) -> tuple[np.ndarray, np.ndarray]:
    """R's training set: inputs (crop, weed, uncertainty, dh), outputs (dcrop, dweed), per region and lower level."""
    x, y = [], []
    top = len(init.altitudes_m) - 1
    for r in init.regions:
        for k in range(top):
            x.append((r.crop[top], r.weed[top], r.uncertainty[top], init.h_max - init.altitudes_m[k]))
            y.append((r.crop[k] - r.crop[top], r.weed[k] - r.weed[top]))
    return np.array(x, dtype=float).reshape(-1, 4), np.array(y, dtype=float).reshape(-1, 2)


def value_rows(init: InitialisationData, objective: str = "miou") -> tuple[np.ndarray, np.ndarray]:
    """V's training set: inputs (crop, weed, uncertainty, dh, dcrop, dweed), output the field gain z
    of the objective (InitialisationData.field_gains), per region with ground truth and lower level."""
    gains = init.field_gains(objective)
    x, z = [], []
    top = len(init.altitudes_m) - 1
    for i, r in enumerate(init.regions):
        if not math.isfinite(r.miou[top]):
            continue
        for k in range(top):
            x.append((r.crop[top], r.weed[top], r.uncertainty[top], init.h_max - init.altitudes_m[k],
                      r.crop[k] - r.crop[top], r.weed[k] - r.weed[top]))
            z.append(gains[i, k])
    return np.array(x, dtype=float).reshape(-1, 6), np.array(z, dtype=float)


def field_gain_price(init: InitialisationData, lawnmower_extra_s: Sequence[float], objective: str = "miou") -> float:
    """lambda (per-region-equivalent objective per second): the steepest chord of the init field's
    lawnmower curve from h_max, max over lower levels h_k of init.lawnmower_gains(objective) /
    lawnmower_extra_s[k] (the extra time per h_max region of covering the init field at h_k instead
    of h_max); >= 0."""
    gains = init.lawnmower_gains(objective)
    if len(lawnmower_extra_s) != len(init.altitudes_m) - 1:
        raise ValueError(f"field_gain_price: need one lawnmower time per level below h_max "
                         f"({len(init.altitudes_m) - 1}), got {len(lawnmower_extra_s)}")
    slopes = []
    for k, h in enumerate(init.altitudes_m[:-1]):
        t = float(lawnmower_extra_s[k])
        if not (t > 0):
            raise ValueError(f"field_gain_price: the lawnmower's extra time at {h} m must be > 0 s, got {t!r}")
        slopes.append(gains[k] / t)
    return max(0.0, max(slopes)) if slopes and all(math.isfinite(s) for s in slopes) else 0.0


FITTED_PRICE_SCALES = (0.0, 0.02, 0.05, 0.1, 0.2, 0.35, 0.5, 0.75, 1.0)
"""The price scales fit_price tries, as multiples of the steepest chord."""


def fitted_price_scale(margins: Sequence[float], scales: Sequence[float] = FITTED_PRICE_SCALES) -> float:
    """The scale whose init-field mission lies furthest above the curve; ties (within 1e-9) to the larger."""
    if len(margins) != len(scales) or not scales:
        raise ValueError(f"fitted_price_scale: need one margin per scale ({len(scales)}), got {len(margins)}")
    best = max(margins)
    return max(s for s, m in zip(scales, margins) if m >= best - 1e-9)


def value_kernel(d: int):
    """V's kernel on d standardised inputs: anisotropic RBF plus a linear term, plus noise."""
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel, DotProduct, WhiteKernel

    return (ConstantKernel(1.0, (1e-3, 1e3)) * RBF(np.ones(d), (1e-2, 1e2))
            + ConstantKernel(0.1, (1e-4, 1e2)) * DotProduct(1.0, (1e-3, 1e2)) + WhiteKernel(0.1, (1e-6, 1e1)))


class FieldGainRule(Rule):
    """The rule of the module docstring; R is refitted after every descent unless frozen."""

    def __init__(
        self,
        *,
        frozen: bool = False,
        chain: bool = False,
        ucb_beta: float = 0.0,
        objective: str = "miou",
        price_scale: float = 1.0,
        time_price_per_s: float | None = None,
        min_gain: float = DEFAULT_MIN_GAIN,
        fit_price: bool = False,
        random_state: int = 0,
    ) -> None:
        self.frozen = frozen
        self.chain = chain
        self.ucb_beta = ucb_beta
        self.objective = objective
        self.price_scale = price_scale
        self.time_price_per_s = time_price_per_s
        self.min_gain = min_gain
        self.fit_price = fit_price
        self.random_state = random_state

    def price(self, init: InitialisationData, context: PricingContext) -> float:
        """lambda: time_price_per_s when set, else price_scale times the steepest chord of the
        init field's lawnmower curve from h_max (field_gain_price)."""
        check_price(self.time_price_per_s, self.price_scale, type(self).__name__)
        if self.time_price_per_s is not None:
            return float(self.time_price_per_s)
        return self.price_scale * field_gain_price(init, context.lawnmower_extra(), self.objective)

    def fit(self, init: InitialisationData, context: PricingContext) -> "FieldGainRule":
        """Fit V on the init regions' field gains and R on their reveals; price time."""
        check_init_matches(init, context)
        if not (isinstance(self.ucb_beta, (int, float)) and math.isfinite(self.ucb_beta) and self.ucb_beta >= 0):
            raise ValueError(f"ucb_beta must be a finite value >= 0, got {self.ucb_beta!r}")
        price = self.price(init, context)
        descent, chained = context.descent_times(self.chain)
        self.candidates_, self.descent_times_s_, self.chained_times_s_ = checked_candidates(
            context.candidates, context.h_max, price, descent, chained)
        self.h_max_ = float(init.h_max)
        self.time_price_per_s_ = float(price)
        self.reveal_inputs_, self.reveal_targets_ = reveal_rows(init)
        check_objective(self.objective)
        value_inputs, value_targets = value_rows(init, self.objective)
        if len(self.reveal_inputs_) == 0 or len(value_targets) == 0:
            raise ValueError("the field-gain rule needs initialisation data with regions and ground truth")
        self.value_gp_ = fit_gp_nd(value_inputs, value_targets, random_state=self.random_state,
                                   kernel=value_kernel(value_inputs.shape[1]))
        self.n_online_ = 0
        self._fit_reveal(kernels=None)
        self.price_scale_ = 1.0
        if self.fit_price:
            self._fit_price_scale(init, context)
        return self

    def _fit_price_scale(self, init: InitialisationData, context: PricingContext) -> None:
        """lambda = s x the chord, s cross-fitted on two halves of the init field (module docstring)."""
        import copy
        import dataclasses

        from planner.tile_mission import curve_at, lawnmower_tiles, tile_mission

        chord = self.time_price_per_s_
        half = len(init.regions) // 2
        if half < 2:
            raise ValueError(f"fit_price needs an init field of at least 4 regions, got {len(init.regions)}")
        folds = [init.regions[:half], init.regions[half:]]
        margins = np.zeros(len(FITTED_PRICE_SCALES))
        for fit_on, fly_on in ((folds[0], folds[1]), (folds[1], folds[0])):
            part = dataclasses.replace(init, regions=list(fly_on))
            lawnmower_s = [len(fly_on) * t for t in context.lawnmower_extra()] + [0.0]  # beyond the h_max lawnmower
            curve = lawnmower_tiles(part, lawnmower_s, self.objective)
            fitted = type(self)(**{**self.get_params(), "fit_price": False, "frozen": True, "time_price_per_s": chord})
            fitted.fit(dataclasses.replace(init, regions=list(fit_on)), context)
            for j, scale in enumerate(FITTED_PRICE_SCALES):
                trial = copy.copy(fitted)
                trial.time_price_per_s_ = scale * chord
                run = tile_mission(trial, part, context, self.objective, 0.0, context.per_image_s)
                margins[j] += run.score - curve_at(curve, run.time_s)
        self.price_scale_ = fitted_price_scale(margins.tolist())
        self.price_fit_margins_ = tuple(float(m) for m in margins)
        self.time_price_per_s_ = self.price_scale_ * chord

    def _fit_reveal(self, kernels) -> None:
        scaling = None if kernels is None else (self.reveal_gps_[0].mean, self.reveal_gps_[0].scale)
        self.reveal_gps_: list[StandardisedGP] = [
            fit_gp_nd(self.reveal_inputs_, self.reveal_targets_[:, j], random_state=self.random_state,
                      kernel=None if kernels is None else kernels[j], standardise=scaling)
            for j in range(2)
        ]

    # ----------------------------------------------------------------- deciding
    def gains(self, summary: RegionSummary) -> np.ndarray:
        """G(h') for every candidate (ascending altitude)."""
        self.check_fitted()
        x = np.array([[summary.crop, summary.weed, summary.uncertainty, self.h_max_ - h] for h in self.candidates_])
        (crop_change, crop_spread), (weed_change, weed_spread) = (gp.predict(x) for gp in self.reveal_gps_)
        beta = self.ucb_beta
        corners = [(0.0, 0.0)] if beta == 0 else [(0.0, 0.0), (1, 1), (1, -1), (-1, 1), (-1, -1)]
        best = np.full(len(self.candidates_), -np.inf)
        for a, b in corners:
            v = np.column_stack([x, crop_change + a * beta * crop_spread, weed_change + b * beta * weed_spread])
            mean, spread = self.value_gp_.predict(v)
            best = np.maximum(best, mean + beta * spread)
        return best

    def decide(self, summary: RegionSummary, chained_altitude: float | None = None) -> Decision:
        self.check_fitted()
        if not isinstance(summary, RegionSummary):
            raise ValueError(f"a rule decides from a RegionSummary, got {type(summary).__name__}")
        g = self.gains(summary)
        best, times, scores = choose(self.candidates_, g, self.descent_times_s_, self.chained_times_s_,
                                     self.time_price_per_s_, chained_altitude)
        details = {"crop": summary.crop, "weed": summary.weed, "uncertainty": summary.uncertainty,
                   "candidates_m": list(self.candidates_), "gain": g.tolist(), "time_s": times.tolist(),
                   "score": scores.tolist(), "time_price_per_s": self.time_price_per_s_}
        if scores[best] > 0.0 and g[best] > self.min_gain:
            return Decision(True, self.candidates_[best], {**details, "reason": "field gain worth its time"})
        return Decision(False, None, {**details, "reason": "field gain not worth its time"})

    # ----------------------------------------------------------------- learning
    def partial_fit(self, outcome: DescentOutcome) -> "FieldGainRule":
        """Add what the descent revealed to R and refit it (warm start); a frozen rule ignores it."""
        self.check_fitted()
        if not (0 < outcome.altitude_m < self.h_max_):
            raise ValueError(f"need 0 < h' < h_max, got h'={outcome.altitude_m!r}, h_max={self.h_max_!r}")
        if self.frozen:
            return self
        at_hmax, at_hprime = outcome.at_hmax, outcome.at_hprime
        self.reveal_inputs_ = np.vstack([self.reveal_inputs_, [at_hmax.crop, at_hmax.weed, at_hmax.uncertainty,
                                                               self.h_max_ - outcome.altitude_m]])
        self.reveal_targets_ = np.vstack([self.reveal_targets_, [at_hprime.crop - at_hmax.crop,
                                                                 at_hprime.weed - at_hmax.weed]])
        self.n_online_ += 1
        self._fit_reveal(kernels=[gp.kernel_ for gp in self.reveal_gps_])
        return self
