"""Mission strategies behind one small interface.

  decide(summary, h_max, chained_altitude=None) -> Decision
        at every h_max waypoint, from what its image shows (sim.core.summary.RegionSummary);
        chained_altitude: in chain mode, the altitude already chosen for the previous region of
        the same row (a descent there at the same altitude chains, and costs less)
  observe_descent(at_hmax, at_hprime, h_max, h_prime) -> bool
        after a descent, what the region showed from h_max and from h'; True when the strategy
        learned from it

Strategies are named variants (VARIANTS): a rule, frozen or learning online, with or without an
upper confidence bound (ucb) and chained descents (chain):
  "lawnmower"            never descends; the conductor flies it at --gsd
  "adaptive"             the paper's GP rule (planner.decision), O updated online
  "non-adaptive"         the same rule, O frozen after initialisation
  "linear"               h' continuous and linear in sigma, fitted to the init regions' best
                         altitudes (field gain minus its price, as the field-gain rule prices it)
  "adaptive-chain"       the paper's rule with chained descents (planner.route)
  "adaptive-field"       the field-gain rule (planner.field_gain), its reveal model updated online
  "non-adaptive-field"   the field-gain rule, frozen
  "adaptive-field-ucb"   the field-gain rule with an upper confidence bound (beta = 1)
  "adaptive-field-chain" the field-gain rule with chained descents
  "adaptive-field-ucb-chain"  both
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Protocol

import numpy as np

from planner.altitudes import AltitudeLevels
from planner.decision import Decision, GPDecisionRule, field_time_price
from planner.initialisation import InitialisationData
from sim.core.summary import RegionSummary


@dataclass(frozen=True)
class Variant:
    """What a strategy name stands for."""

    rule: str  # "lawnmower" | "paper" | "field" | "linear"
    frozen: bool = False
    ucb_beta: float = 0.0
    chain: bool = False


UCB_BETA = 1.0
VARIANTS: dict[str, Variant] = {
    "lawnmower": Variant("lawnmower"),
    "adaptive": Variant("paper"),
    "non-adaptive": Variant("paper", frozen=True),
    "linear": Variant("linear"),
    "adaptive-chain": Variant("paper", chain=True),
    "adaptive-field": Variant("field"),
    "non-adaptive-field": Variant("field", frozen=True),
    "adaptive-field-ucb": Variant("field", ucb_beta=UCB_BETA),
    "adaptive-field-chain": Variant("field", chain=True),
    "adaptive-field-ucb-chain": Variant("field", ucb_beta=UCB_BETA, chain=True),
}
STRATEGY_NAMES = tuple(VARIANTS)


def variant_of(name: str) -> Variant:
    key = name.strip().lower().replace("_", "-") if isinstance(name, str) else name
    if key not in VARIANTS:
        raise ValueError(f"unknown strategy {name!r}; expected one of {', '.join(STRATEGY_NAMES)}")
    return VARIANTS[key]


class Strategy(Protocol):
    name: str

    def decide(self, summary: RegionSummary, h_max: float, chained_altitude: float | None = None) -> Decision: ...

    def observe_descent(self, at_hmax: RegionSummary, at_hprime: RegionSummary, h_max: float, h_prime: float) -> bool: ...


def _check_summary(summary: RegionSummary) -> RegionSummary:
    if not isinstance(summary, RegionSummary):
        raise ValueError(f"a strategy decides from a RegionSummary, got {type(summary).__name__}")
    return summary


class LawnmowerStrategy:
    """Fixed-altitude coverage: always continue."""

    name = "lawnmower"

    def decide(self, summary: RegionSummary, h_max: float, chained_altitude: float | None = None) -> Decision:
        _check_summary(summary)
        return Decision(False, None, {"reason": "lawnmower never descends", "sigma": summary.sigma})

    def observe_descent(self, at_hmax: RegionSummary, at_hprime: RegionSummary, h_max: float, h_prime: float) -> bool:
        return False


class GPStrategy:
    """The paper's GP decision rule (it reads sigma); 'adaptive' learns online, 'non-adaptive' is frozen."""

    def __init__(self, rule: GPDecisionRule, name: str) -> None:
        self.rule = rule
        self.name = name

    def decide(self, summary: RegionSummary, h_max: float, chained_altitude: float | None = None) -> Decision:
        return self.rule.decide(_check_summary(summary).sigma, h_max, chained_altitude)

    def observe_descent(self, at_hmax: RegionSummary, at_hprime: RegionSummary, h_max: float, h_prime: float) -> bool:
        return self.rule.observe_descent(at_hmax.sigma, at_hprime.sigma, h_max, h_prime)


class FieldGainStrategy:
    """The field-gain rule (planner.field_gain)."""

    def __init__(self, rule, name: str) -> None:
        self.rule = rule
        self.name = name

    def decide(self, summary: RegionSummary, h_max: float, chained_altitude: float | None = None) -> Decision:
        return self.rule.decide(_check_summary(summary), h_max, chained_altitude)

    def observe_descent(self, at_hmax: RegionSummary, at_hprime: RegionSummary, h_max: float, h_prime: float) -> bool:
        return self.rule.observe_descent(at_hmax, at_hprime, h_max, h_prime)


def best_altitudes(init: InitialisationData, times_s: dict[float, float], time_price_per_s: float) -> np.ndarray:
    """Per region, the level altitude maximising gain - price * descent time (h_max: no gain, no
    time). The gain is the region's field gain (InitialisationData.field_gains) when the data has
    confusion matrices, else its own mIoU gain; the price must be in the same unit."""
    alts = init.altitudes_m
    field_gains = init.field_gains() if init.has_confusions else None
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


class LinearStrategy:
    """h'(sigma) = clip(a + b * sigma, h_min, h_max) by least squares of the best altitude on the init field."""

    name = "linear"

    def __init__(self, intercept_m: float, slope_m: float, h_min: float, h_max: float, epsilon_m: float = 0.25) -> None:
        if not (0 < h_min < h_max):
            raise ValueError(f"need 0 < h_min < h_max, got {h_min!r}, {h_max!r}")
        if not (epsilon_m >= 0):
            raise ValueError(f"epsilon_m must be >= 0, got {epsilon_m!r}")
        self.intercept_m, self.slope_m = float(intercept_m), float(slope_m)
        self.h_min, self.h_max, self.epsilon_m = float(h_min), float(h_max), float(epsilon_m)

    @classmethod
    def fit(
        cls, init: InitialisationData, times_s: dict[float, float], time_price_per_s: float, epsilon_m: float = 0.25
    ) -> "LinearStrategy":
        sigma = init.sigma_at(len(init.altitudes_m) - 1)
        target = best_altitudes(init, times_s, time_price_per_s)
        if sigma.size == 0:
            raise ValueError("linear strategy: the initialisation data has no regions")
        if np.ptp(sigma) > 0:
            slope, intercept = np.polyfit(sigma, target, 1)
        else:
            slope, intercept = 0.0, float(np.mean(target))
        return cls(intercept, slope, init.altitudes_m[0], init.h_max, epsilon_m)

    def altitude(self, sigma: float) -> float:
        return float(np.clip(self.intercept_m + self.slope_m * sigma, self.h_min, self.h_max))

    def decide(self, summary: RegionSummary, h_max: float, chained_altitude: float | None = None) -> Decision:
        sigma = _check_summary(summary).sigma
        if abs(h_max - self.h_max) > 1e-6 * max(1.0, self.h_max):
            raise ValueError(f"h_max {h_max!r} m differs from the fitted h_max {self.h_max!r} m")
        h = self.altitude(sigma)
        details = {"sigma": sigma, "h_linear_m": h, "intercept_m": self.intercept_m, "slope_m": self.slope_m}
        if h < self.h_max - self.epsilon_m:
            return Decision(True, h, {**details, "reason": "linear altitude below h_max"})
        return Decision(False, None, {**details, "reason": "linear altitude at h_max"})

    def observe_descent(self, at_hmax: RegionSummary, at_hprime: RegionSummary, h_max: float, h_prime: float) -> bool:
        return False


def _check_init_matches(levels: AltitudeLevels, init: InitialisationData) -> None:
    if len(init.altitudes_m) != len(levels.altitudes_m) or any(
        abs(a - b) > 1e-6 for a, b in zip(init.altitudes_m, levels.altitudes_m)
    ):
        raise ValueError(
            f"initialisation data was collected at altitudes {init.altitudes_m} m, "
            f"but the mission levels are {levels.altitudes_m} m (GSD {levels.gsd_cm} cm/px)"
        )
    if not init.regions:
        raise ValueError("initialisation data has no regions")


def make_strategy(
    name: str,
    *,
    levels: AltitudeLevels | None = None,
    init_data: InitialisationData | None = None,
    descent_time_s: Callable[[float], float] | None = None,
    chained_time_s: Callable[[float], float] | None = None,
    time_price_per_s: float | None = None,
    lawnmower_extra_time_s: Callable[[float], float] | None = None,
    price_scale: float = 1.0,
    linear_epsilon_m: float = 0.25,
    **rule_kwargs,
) -> Strategy:
    """Build a strategy by name (VARIANTS).

    All but "lawnmower" need levels, init_data and descent_time_s (and chained_time_s for a chain
    variant). The price of time is time_price_per_s when given; else, with
    lawnmower_extra_time_s(h) (the extra mission time per h_max region of flying the whole field
    at h instead of h_max), price_scale times the slope of the init data's lawnmower curve in the
    rule's own units: for the paper's rule the mean region mIoU gain of the lowest level over
    h_max divided by lawnmower_extra_time_s(h_min); for the field-gain rule, and for the linear
    one when the init data has confusion matrices (its best altitudes then maximise the field
    gain), the steepest chord of the init field's lawnmower curve from h_max, the field mIoU
    gain of a lower level over lawnmower_extra_time_s of that level
    (planner.field_gain.field_gain_price); else
    (paper's rule only) price_scale * planner.decision.field_time_price of the next level below
    h_max per second of its descent. rule_kwargs go to the rule (min_gain, random_state, ...).
    """
    variant = variant_of(name)
    key = name.strip().lower().replace("_", "-")
    if variant.rule == "lawnmower":
        return LawnmowerStrategy()
    if levels is None or init_data is None or descent_time_s is None:
        raise ValueError(f"strategy {key!r} needs levels, init_data and descent_time_s")
    if variant.chain and chained_time_s is None:
        raise ValueError(f"strategy {key!r} chains descents and needs chained_time_s")
    if len(levels) < 2:
        raise ValueError(f"strategy {key!r} needs at least two GSD levels, got {levels.gsd_cm}")
    _check_init_matches(levels, init_data)
    if not (price_scale >= 0):
        raise ValueError(f"price_scale must be >= 0, got {price_scale!r}")
    candidates = levels.lower_than(levels.h_max)
    times = {h: float(descent_time_s(h)) for h in candidates}
    chained = (lambda h: float(chained_time_s(h))) if variant.chain else None
    if variant.rule == "field":
        from planner.field_gain import FieldGainRule, field_gain_price

        if time_price_per_s is None:
            if lawnmower_extra_time_s is None:
                raise ValueError(f"strategy {key!r} prices time by the lawnmower curve and needs lawnmower_extra_time_s")
            time_price_per_s = price_scale * field_gain_price(init_data, lambda h: float(lawnmower_extra_time_s(h)))
        rule_kwargs = {k: v for k, v in rule_kwargs.items() if k in ("min_gain", "random_state")}
        return FieldGainStrategy(FieldGainRule(init_data, candidates, lambda h: times[h], time_price_per_s,
                                               chained_time_s=chained, frozen=variant.frozen,
                                               ucb_beta=variant.ucb_beta, **rule_kwargs), key)
    if variant.rule == "linear" and time_price_per_s is None and init_data.has_confusions and lawnmower_extra_time_s is not None:
        from planner.field_gain import field_gain_price

        # best altitudes by field gain, priced like the field-gain rule (the steepest lawnmower chord)
        time_price_per_s = price_scale * field_gain_price(init_data, lambda h: float(lawnmower_extra_time_s(h)))
    if time_price_per_s is None:
        top = len(levels) - 1
        if lawnmower_extra_time_s is not None:
            # the slope of the lawnmower curve: mIoU per second of flying the whole field at the
            # lowest level instead of h_max, per region
            time_price_per_s = price_scale * field_time_price(
                init_data.miou_at(top), init_data.miou_at(0), float(lawnmower_extra_time_s(levels.h_min))
            )
        else:
            next_index = len(levels) - 2
            time_price_per_s = price_scale * field_time_price(
                init_data.miou_at(top), init_data.miou_at(next_index), times[levels.altitudes_m[next_index]]
            )
    if variant.rule == "linear":
        return LinearStrategy.fit(init_data, times, time_price_per_s, linear_epsilon_m)
    rule = GPDecisionRule(
        init_data.o_rows(),
        init_data.i_rows(),
        levels.h_max,
        candidates,
        lambda h: times[h],
        time_price_per_s,
        frozen=variant.frozen,
        chained_time_s=chained,
        **rule_kwargs,
    )
    return GPStrategy(rule, key)
