"""The field-gain rule's properties, in the style of tests/test_decision.py (fake init data)."""
from __future__ import annotations

import numpy as np
import pytest

from planner.altitudes import altitude_levels
from planner.coverage import field_lawnmower
from planner.decision import Decision
from planner.field_gain import (
    FieldGainRule,
    field_gain_price,
    reveal_rows,
    value_rows,
)
from planner.initialisation import InitialisationData, RegionRecord, Seen, field_miou, initialise
from planner.pricing import uniform_context
from planner.registry import make
from planner.rule import DescentOutcome
from sim.core.camera import CameraModel
from sim.core.geometry import Rect
from sim.core.summary import RegionSummary

CAM = CameraModel()
LEVELS = altitude_levels(CAM)
FW, FH = CAM.footprint(LEVELS.h_max)
W, H = 5 * FW, 4 * FH  # 5 x 4 regions, none clipped
CANDIDATES = LEVELS.lower_than(LEVELS.h_max)
PLAN = field_lawnmower(CAM, W, H, LEVELS.h_max)


def vegetation(x: float, y: float) -> float:
    """Made-up vegetation: sparse in the west, dense in the east."""
    return float(np.clip(0.02 + 0.5 * x / W, 0.0, 1.0))


class FieldFake:
    """Fake renderer + segmenter for a region's plan: coarser images predict fewer plants, weeds
    faster than crops (they are small), and the lost plants become soil."""

    def __call__(self, waypoints, gsd_m):
        mx, my = np.mean([w.x for w in waypoints]), np.mean([w.y for w in waypoints])
        parent = min(PLAN, key=lambda p: (p.x - mx) ** 2 + (p.y - my) ** 2)
        v, g = vegetation(parent.x, parent.y), 100.0 * gsd_m
        kept = np.array([1.0, 1.0 - 0.1 * (g - 1.0), 1.0 - 0.35 * (g - 1.0)])  # soil, crop, weed
        truth = np.array([1.0 - v, 0.7 * v, 0.3 * v]) * 10_000
        conf = np.zeros((3, 4))
        for c in range(3):
            conf[c, c] = truth[c] * kept[c]
            conf[c, 0] += truth[c] * (1.0 - kept[c])
        counts = conf[:, :3].sum(axis=0)
        summary = RegionSummary(crop=counts[1] / 10_000, weed=counts[2] / 10_000, uncertainty=0.05 * g)
        tp = np.diag(conf[:, :3])
        miou = float(np.mean(tp / (conf.sum(axis=1) + conf[:, :3].sum(axis=0) - tp)))
        return Seen(summary, miou, tuple(int(round(n)) for n in conf.ravel()))


def descent_time(h):
    return 15.0 + 400.0 / h


def lawnmower_extra(h):
    """Extra time per h_max region of a whole-field lawnmower at h: images grow as (h_max / h)^2."""
    return 40.0 * ((LEVELS.h_max / h) ** 2 - 1.0)


@pytest.fixture(scope="module")
def init_data() -> InitialisationData:
    return initialise(LEVELS, PLAN, FieldFake(), Rect(0.0, 0.0, W, H))


EXTRA = tuple(lawnmower_extra(h) for h in CANDIDATES)
CONTEXT = uniform_context(LEVELS, descent_time, lawnmower_extra_s=lawnmower_extra)


def rule(init, price=None, context=CONTEXT, **kw) -> FieldGainRule:
    return FieldGainRule(time_price_per_s=price, **kw).fit(init, context)


def test_field_gains_come_from_the_field_confusion():
    """Two regions: one bare, one whose weeds blur into soil at h_max. Seeing the weedy one at h'
    raises the whole field's mIoU; seeing the bare one changes nothing."""
    bare = (1000, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)  # all soil, right
    weedy_fine = (800, 0, 0, 0, 0, 150, 0, 0, 0, 0, 50, 0)
    weedy_coarse = (800, 0, 0, 0, 0, 150, 0, 0, 40, 0, 10, 0)  # 40 weed pixels predicted soil
    regions = [RegionRecord(0, 0, 0, (5.5, 16.5), (0.0, 0.0), (1.0, 1.0), (0, 0), (0, 0), (0, 0), (bare, bare)),
               RegionRecord(1, 1, 0, (5.5, 16.5), (0.2, 0.16), (0.9, 0.6), (0.15, 0.15), (0.05, 0.01), (0, 0),
                            (weedy_fine, weedy_coarse))]
    init = InitialisationData((1.0, 3.0), (5.5, 16.5), regions)
    gains = init.field_gains()
    base = np.reshape(bare, (3, 4)) + np.reshape(weedy_coarse, (3, 4))
    better = np.reshape(bare, (3, 4)) + np.reshape(weedy_fine, (3, 4))
    assert gains[1, 0] == pytest.approx(2 * (field_miou(better) - field_miou(base)))
    assert gains[1, 0] > 0 and gains[0, 0] == pytest.approx(0.0)
    assert np.all(gains[:, 1] == 0.0)  # h_max itself gains nothing


def test_training_rows_and_price(init_data):
    rx, ry = reveal_rows(init_data)
    vx, vz = value_rows(init_data)
    n = len(init_data.regions) * (len(LEVELS) - 1)
    assert rx.shape == (n, 4) and ry.shape == (n, 2) and vx.shape == (n, 6) and vz.shape == (n,)
    assert ry[:, 1].mean() > 0  # the fake network finds more weed lower down
    assert field_gain_price(init_data, EXTRA) > 0


def test_weedy_regions_descend_and_bare_ones_continue(init_data):
    r = rule(init_data)
    weedy = r.decide(RegionSummary(crop=0.28, weed=0.045, uncertainty=0.15))  # the east, from h_max
    bare = r.decide(RegionSummary(crop=0.011, weed=0.002, uncertainty=0.15))  # the west
    assert weedy.descend and weedy.altitude_m in CANDIDATES
    assert not bare.descend and bare.altitude_m is None
    g = [r.gains(RegionSummary(crop=0.7 * s, weed=0.3 * s, uncertainty=0.15)).max() for s in (0.05, 0.25, 0.5)]
    assert g[0] < g[1] < g[2]  # more vegetation that blurs: more to gain


def test_output_is_a_level_or_continue(init_data):
    r = rule(init_data, price=0.0)
    for s in np.linspace(0.0, 0.7, 8):
        d = r.decide(RegionSummary(crop=0.7 * s, weed=0.3 * s, uncertainty=0.1))
        assert isinstance(d, Decision) and (d.altitude_m is None or d.altitude_m in CANDIDATES)


def test_descents_that_reveal_nothing_make_later_descents_rarer_and_frozen_ignores_them(init_data):
    grid = [RegionSummary(crop=0.7 * s, weed=0.3 * s, uncertainty=0.15) for s in np.linspace(0.05, 0.7, 14)]
    adaptive, frozen = rule(init_data), rule(init_data, frozen=True)
    before = sum(adaptive.decide(x).descend for x in grid)
    frozen_before = [frozen.decide(x).altitude_m for x in grid]
    for x in grid[::2]:
        for h in CANDIDATES:
            assert adaptive.partial_fit(DescentOutcome(x, x, h)) is adaptive
            frozen.partial_fit(DescentOutcome(x, x, h))
            assert adaptive.learns_online and not frozen.learns_online
    after = sum(adaptive.decide(x).descend for x in grid)
    assert before > 0 and after < before
    assert [frozen.decide(x).altitude_m for x in grid] == frozen_before


def test_ucb_explores_a_novel_region_but_not_a_familiar_bare_one(init_data):
    """A region unlike anything in the initialisation (weed-dominated, the network unsure) is worth
    a look under the upper confidence bound; a bare region like the init field's is not."""
    novel = RegionSummary(crop=0.0, weed=0.45, uncertainty=0.9)
    familiar_bare = RegionSummary(crop=0.011, weed=0.002, uncertainty=0.15)
    price = field_gain_price(init_data, EXTRA)
    plain, ucb = rule(init_data, price=price), rule(init_data, price=price, ucb_beta=1.0)
    assert ucb.decide(novel).descend
    assert max(ucb.gains(novel)) > max(plain.gains(novel))
    assert not ucb.decide(familiar_bare).descend


def test_a_chained_descent_is_cheaper(init_data):
    price = field_gain_price(init_data, EXTRA)
    chain_context = uniform_context(LEVELS, descent_time, lawnmower_extra_s=lawnmower_extra,
                                    chained_s=lambda h: 0.3 * descent_time(h))
    r = FieldGainRule(time_price_per_s=price, chain=True).fit(init_data, chain_context)
    x = RegionSummary(crop=0.2, weed=0.03, uncertainty=0.15)
    alone = r.decide(x)
    chained = r.decide(x, chained_altitude=CANDIDATES[0])
    assert max(chained.details["score"]) > max(alone.details["score"])
    assert chained.details["time_s"][0] == pytest.approx(0.3 * descent_time(CANDIDATES[0]))


def test_the_registry_builds_the_field_variants(init_data):
    s = make("adaptive-field").fit(init_data, CONTEXT)
    assert isinstance(s, FieldGainRule) and not s.frozen and s.ucb_beta == 0
    assert make("non-adaptive-field").frozen
    assert make("adaptive-field-ucb").ucb_beta > 0
    chained = uniform_context(LEVELS, descent_time, lawnmower_extra_s=lawnmower_extra, chained_s=lambda h: 10.0)
    chain = make("adaptive-field-chain").fit(init_data, chained)
    assert chain.chain and chain.chained_times_s_.tolist() == [10.0] * len(CANDIDATES)
    assert make("adaptive-field").fit(init_data, chained).chained_times_s_.tolist() == [descent_time(h) for h in CANDIDATES]
    assert isinstance(Seen(RegionSummary(0.1, 0.1), 0.5).summary, RegionSummary)


def test_region_confusions_weigh_ground_area_not_image_pixels():
    """A region seen at 1 cm/px has 9 times the pixels it has at 3 cm/px, but the same ground: its
    confusion is rescaled to the h_max count, so seeing it lower does not weigh it 9 times."""
    coarse = (90, 0, 0, 0, 0, 9, 0, 0, 0, 0, 1, 0)  # 100 px at h_max: weeds blur into soil
    fine = tuple(9 * v for v in (90, 0, 0, 0, 0, 0, 0, 0, 0, 0, 10, 0))  # 900 px at h': all right
    other = (80, 0, 10, 0, 0, 5, 0, 0, 0, 0, 5, 0)
    regions = [RegionRecord(0, 0, 0, (5.5, 16.5), (0.1, 0.1), (1.0, 0.5), (0, 0), (0.1, 0.01), (0, 0.2), (fine, coarse)),
               RegionRecord(1, 1, 0, (5.5, 16.5), (0.1, 0.1), (0.8, 0.8), (0, 0), (0.1, 0.1), (0, 0), (other, other))]
    init = InitialisationData((1.0, 3.0), (5.5, 16.5), regions)
    conf = init.region_confusions()
    assert conf[0, 0].sum() == pytest.approx(100) and conf[0, 0] == pytest.approx(np.reshape(fine, (3, 4)) / 9)
    base = np.reshape(coarse, (3, 4)) + np.reshape(other, (3, 4))
    seen = np.reshape(fine, (3, 4)) / 9 + np.reshape(other, (3, 4))
    assert init.field_gains()[0, 0] == pytest.approx(2 * (field_miou(seen) - field_miou(base)))
    unscaled = np.reshape(fine, (3, 4)) + np.reshape(other, (3, 4))  # what counting image pixels would give
    assert init.field_gains()[0, 0] < 2 * (field_miou(unscaled) - field_miou(base))


def test_area_gains_are_nearly_additive(init_data):
    """Seeing every region at h' gains about the sum of the single-region gains (per region equivalent:
    their mean), so a per-descent gain can be compared with the lawnmower's."""
    z, lm = init_data.field_gains(), init_data.lawnmower_gains()
    assert lm[-1] == 0 and np.all(lm[:-1] > 0)
    for k in range(len(LEVELS) - 1):
        assert z[:, k].mean() == pytest.approx(lm[k], rel=0.15)


def test_price_is_the_steepest_chord_of_the_lawnmower_curve(init_data):
    lm = init_data.lawnmower_gains()
    chords = [lm[k] / lawnmower_extra(h) for k, h in enumerate(LEVELS.altitudes_m[:-1])]
    assert field_gain_price(init_data, EXTRA) == pytest.approx(max(chords))
    with pytest.raises(ValueError, match="extra time"):
        field_gain_price(init_data, (0.0,) * len(CANDIDATES))
    # a descent that buys less field mIoU per second than the lawnmower is refused: the init
    # field's mean region at every level, priced at the steepest chord with a descent that costs
    # what the whole-field lawnmower costs per region at that level
    r = rule(init_data, context=uniform_context(LEVELS, lawnmower_extra, lawnmower_extra_s=lawnmower_extra))
    top = len(LEVELS) - 1
    mean = RegionSummary(*(float(np.mean([getattr(q, a)[top] for q in init_data.regions])) for a in ("crop", "weed", "uncertainty")))
    assert max(r.decide(mean).details["score"]) < 0.01


def test_fitted_price_scale_keeps_the_best_margin_and_breaks_ties_to_the_larger_scale():
    from planner.field_gain import FITTED_PRICE_SCALES, fitted_price_scale

    margins = [0.0] * len(FITTED_PRICE_SCALES)
    assert fitted_price_scale(margins) == max(FITTED_PRICE_SCALES)  # nothing to win: the cautious price
    margins[2] = 0.03
    assert fitted_price_scale(margins) == FITTED_PRICE_SCALES[2]
    margins[5] = 0.03
    assert fitted_price_scale(margins) == FITTED_PRICE_SCALES[5]
    with pytest.raises(ValueError, match="one margin per scale"):
        fitted_price_scale([0.1])
