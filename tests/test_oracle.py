"""The oracle's greedy curve (planner.oracle) on hand-made confusions."""
from __future__ import annotations

import numpy as np
import pytest

from planner.initialisation import InitialisationData, RegionRecord, field_miou
from planner.oracle import oracle_curve

BARE = (1000, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)  # all soil, right at every level
WEEDY_FINE = (800, 0, 0, 0, 0, 150, 0, 0, 0, 0, 50, 0)
WEEDY_COARSE = (800, 0, 0, 0, 0, 150, 0, 0, 40, 0, 10, 0)  # 40 weed pixels predicted soil at h_max
CROPPY_FINE = (850, 0, 0, 0, 0, 150, 0, 0, 0, 0, 0, 0)
CROPPY_COARSE = (850, 0, 0, 0, 20, 130, 0, 0, 0, 0, 0, 0)  # 20 crop pixels predicted soil


def _init() -> InitialisationData:
    def region(i, fine, coarse):
        return RegionRecord(i, i, 0, (5.5, 16.5), (0.2, 0.2), (0.9, 0.7), (0.1, 0.1), (0.05, 0.05), (0, 0), (fine, coarse))
    return InitialisationData((1.0, 3.0), (5.5, 16.5),
                              [region(0, BARE, BARE), region(1, WEEDY_FINE, WEEDY_COARSE), region(2, CROPPY_FINE, CROPPY_COARSE)])


def test_oracle_takes_the_best_descent_first_and_scores_the_whole_field():
    steps = oracle_curve(_init(), [10.0], start_time_s=100.0)
    assert steps[0].region is None and steps[0].time_s == 100.0
    assert [s.region for s in steps[1:]] == [1, 2]  # the weedy region buys most; the bare one nothing
    assert [s.time_s for s in steps] == [100.0, 110.0, 120.0]
    rows = [np.reshape(r, (3, 4)) for r in (BARE, WEEDY_FINE, CROPPY_FINE)]
    assert steps[-1].score == pytest.approx(field_miou(sum(rows)))
    assert steps[0].score < steps[1].score < steps[2].score


def test_oracle_refuses_bad_descent_times():
    with pytest.raises(ValueError, match="descent_times_s"):
        oracle_curve(_init(), [0.0], start_time_s=100.0)
    with pytest.raises(ValueError, match="descent_times_s"):
        oracle_curve(_init(), [1.0, 2.0], start_time_s=100.0)


def test_the_oracle_command_takes_its_field_from_the_positional_argument(capsys):
    from sim.cli.oracle import main

    # FIELD is also a mission setting's name: the command once passed it to MissionConfig twice (TypeError)
    assert main(["/no/such/field", "--steps", "1"]) == 2
    assert "/no/such/field" in capsys.readouterr().err
