"""This project's strategies, registered by name (planner.registry): the rule each name builds
and its settings. A strategy is a rule, frozen or learning online, with or without an upper
confidence bound (ucb_beta) and chained descents (chain):

  "lawnmower"            never descends; the conductor flies it at --gsd
  "adaptive"             the paper's GP rule (planner.decision), O updated online
  "non-adaptive"         the same rule, O frozen after initialisation
  "linear"               h' continuous and linear in sigma, fitted to the init regions' best
                         altitudes (field gain minus its price, as the field-gain rule prices it)
  "adaptive-chain"       the paper's rule with chained descents (planner.route)
  "adaptive-field"       the field-gain rule (planner.field_gain), its reveal model updated online
  "non-adaptive-field"   the field-gain rule, frozen
  "adaptive-field-ucb"   the field-gain rule with an upper confidence bound (beta = 1)
  "adaptive-field-fit"   the field-gain rule, its price of time cross-fitted on the init field's
                         tiles (a multiple of the steepest chord; planner.field_gain)
  "adaptive-field-chain" the field-gain rule with chained descents
  "adaptive-field-ucb-chain"  both

A user's own rule is one register() call away (README, "Your own rule").
"""
from __future__ import annotations

import math

import numpy as np

from planner.decision import Decision, check_price, field_time_price
from planner.initialisation import InitialisationData
from planner.pricing import PricingContext
from planner.registry import register
from planner.rule import Rule, check_init_matches
from sim.core.summary import RegionSummary

UCB_BETA = 1.0


class LawnmowerRule(Rule):
    """Fixed-altitude coverage: always continue (the conductor flies it at its own GSD)."""

    def __init__(self) -> None:
        pass

    def fit(self, init: InitialisationData | None = None, context: PricingContext | None = None) -> "LawnmowerRule":
        self.fitted_ = True
        return self

    def decide(self, summary: RegionSummary, chained_altitude: float | None = None) -> Decision:
        self.check_fitted()
        if not isinstance(summary, RegionSummary):
            raise ValueError(f"a rule decides from a RegionSummary, got {type(summary).__name__}")
        return Decision(False, None, {"reason": "lawnmower never descends", "sigma": summary.sigma})


def best_altitudes(init: InitialisationData, times_s: dict[float, float], time_price_per_s: float,
                   objective: str = "miou") -> np.ndarray:
    """Per region, the level altitude maximising gain - price * descent time (h_max: no gain, no
    time). The gain is the region's field gain of the objective (InitialisationData.field_gains)
    when the data has confusion matrices, else its own mIoU gain; the price must be in the same unit."""
    alts = init.altitudes_m
    field_gains = init.field_gains(objective) if init.has_confusions else None
    best = []
    for i, r in enumerate(init.regions):
        values = []
        for k, h in enumerate(alts):
            if k == len(alts) - 1:
                values.append(0.0)
            elif field_gains is not None and math.isfinite(r.miou[-1]):
                values.append(field_gains[i, k] - time_price_per_s * times_s[h])
            elif field_gains is None and math.isfinite(r.miou[k]) and math.isfinite(r.miou[-1]):
                values.append(r.miou[k] - r.miou[-1] - time_price_per_s * times_s[h])
            else:
                values.append(-math.inf)
        best.append(alts[int(np.argmax(values))])
    return np.array(best, dtype=float)


class LinearRule(Rule):
    """h'(sigma) = clip(a + b sigma, h_min, h_max), a and b by least squares of the init regions'
    best altitudes (best_altitudes); descend when h' lies epsilon_m or more below h_max."""

    def __init__(self, *, objective: str = "miou", price_scale: float = 1.0, time_price_per_s: float | None = None,
                 epsilon_m: float = 0.25) -> None:
        self.objective = objective
        self.price_scale = price_scale
        self.time_price_per_s = time_price_per_s
        self.epsilon_m = epsilon_m

    def price(self, init: InitialisationData, context: PricingContext) -> float:
        """lambda: time_price_per_s when set; with confusion matrices and lawnmower times the
        field-gain rule's price (its best altitudes then maximise the field gain), else the paper's."""
        from planner.field_gain import field_gain_price

        check_price(self.time_price_per_s, self.price_scale, type(self).__name__)
        if self.time_price_per_s is not None:
            return float(self.time_price_per_s)
        if init.has_confusions and context.lawnmower_extra_s is not None:
            return self.price_scale * field_gain_price(init, context.lawnmower_extra(), self.objective)
        top = len(init.altitudes_m) - 1
        if context.lawnmower_extra_s is not None:
            return self.price_scale * field_time_price(init.miou_at(top), init.miou_at(0), context.lawnmower_extra()[0])
        return self.price_scale * field_time_price(init.miou_at(top), init.miou_at(top - 1), context.descent_s[-1])

    def fit(self, init: InitialisationData, context: PricingContext) -> "LinearRule":
        check_init_matches(init, context)
        if not (isinstance(self.epsilon_m, (int, float)) and self.epsilon_m >= 0):
            raise ValueError(f"epsilon_m must be >= 0, got {self.epsilon_m!r}")
        if not init.regions:
            raise ValueError("linear strategy: the initialisation data has no regions")
        times = dict(zip(context.candidates, context.descent_s))
        self.time_price_per_s_ = self.price(init, context)
        sigma = init.sigma_at(len(init.altitudes_m) - 1)
        target = best_altitudes(init, times, self.time_price_per_s_, self.objective)
        if np.ptp(sigma) > 0:
            slope, intercept = np.polyfit(sigma, target, 1)
        else:
            slope, intercept = 0.0, float(np.mean(target))
        self.intercept_m_, self.slope_m_ = float(intercept), float(slope)
        self.h_min_, self.h_max_ = float(init.altitudes_m[0]), float(init.h_max)
        return self

    def altitude(self, sigma: float) -> float:
        self.check_fitted()
        return float(np.clip(self.intercept_m_ + self.slope_m_ * sigma, self.h_min_, self.h_max_))

    def decide(self, summary: RegionSummary, chained_altitude: float | None = None) -> Decision:
        self.check_fitted()
        if not isinstance(summary, RegionSummary):
            raise ValueError(f"a rule decides from a RegionSummary, got {type(summary).__name__}")
        sigma = summary.sigma
        h = self.altitude(sigma)
        details = {"sigma": sigma, "h_linear_m": h, "intercept_m": self.intercept_m_, "slope_m": self.slope_m_}
        if h < self.h_max_ - self.epsilon_m:
            return Decision(True, h, {**details, "reason": "linear altitude below h_max"})
        return Decision(False, None, {**details, "reason": "linear altitude at h_max"})


PAPER = "planner.decision:GPDecisionRule"
FIELD = "planner.field_gain:FieldGainRule"
register("lawnmower", LawnmowerRule, description="never descends; flown at --gsd")
register("adaptive", PAPER, description="the paper's GP rule, O updated online")
register("non-adaptive", PAPER, frozen=True, description="the paper's GP rule, frozen after initialisation")
register("linear", LinearRule, description="h' linear in sigma (the journal version's baseline)")
register("adaptive-chain", PAPER, chain=True, description="the paper's rule, a row's descents in one low pass")
register("adaptive-field", FIELD, description="the field-gain rule, its reveal model updated online")
register("non-adaptive-field", FIELD, frozen=True, description="the field-gain rule, frozen")
register("adaptive-field-ucb", FIELD, ucb_beta=UCB_BETA, description="the field-gain rule with an upper confidence bound")
register("adaptive-field-fit", FIELD, fit_price=True,
         description="the field-gain rule, its price of time fitted by flying it over the init field's tiles")
register("adaptive-field-chain", FIELD, chain=True, description="the field-gain rule with chained descents")
register("adaptive-field-ucb-chain", FIELD, ucb_beta=UCB_BETA, chain=True, description="both")
