"""Where a field has data: cell grid from labels or a polygon, rectangle queries, bounds."""
from __future__ import annotations

import numpy as np
import pytest

from sim.core.classes import IGNORE
from sim.core.datamask import DataMask, points_in_polygon
from sim.core.field import Field
from sim.core.geometry import Rect


def test_from_labels_marks_cells_with_any_labelled_pixel():
    labels = np.full((40, 60), IGNORE, np.uint8)  # 0.6 m x 0.4 m at 1 cm/px
    labels[5, 7] = 1  # one labelled pixel near the north-west corner
    mask = DataMask.from_labels(labels, 0.01, IGNORE, cell_m=0.1)
    assert mask.cells.shape == (4, 6) and mask.cells.sum() == 1 and mask.cells[0, 0]
    assert mask.any(Rect(0.0, 0.3, 0.1, 0.4)) and not mask.any(Rect(0.2, 0.0, 0.6, 0.4))
    b = mask.bounds
    assert (b.x0, b.y0, b.x1, b.y1) == pytest.approx((0.0, 0.3, 0.1, 0.4))


def test_rectangle_counts_match_brute_force():
    rng = np.random.default_rng(3)
    cells = rng.random((30, 50)) < 0.2
    mask = DataMask(cells, 0.5, 25.0, 15.0)
    for _ in range(200):
        x0, x1 = np.sort(rng.uniform(-2, 27, 2))
        y0, y1 = np.sort(rng.uniform(-2, 17, 2))
        c0, c1 = max(0, int(np.floor(x0 / 0.5))), min(50, int(np.ceil(x1 / 0.5)))
        r0, r1 = max(0, int(np.floor((15 - y1) / 0.5))), min(30, int(np.ceil((15 - y0) / 0.5)))
        expected = int(cells[r0:r1, c0:c1].sum()) if (c1 > c0 and r1 > r0) else 0
        assert mask.count(Rect(x0, y0, x1, y1)) == expected


def test_polygon_mask_and_even_odd_rule():
    tri = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]])
    mask = DataMask.from_polygon(tri, 10.0, 10.0, cell_m=1.0)
    assert mask.cells.sum() == 45  # cell centres strictly below the diagonal x + y = 10
    assert mask.any(Rect(0.0, 0.0, 1.0, 1.0)) and not mask.any(Rect(9.0, 9.0, 10.0, 10.0))
    square = np.array([[0, 0], [4, 0], [4, 4], [0, 4]], float)
    assert points_in_polygon(np.array([2.0, 5.0]), np.array([2.0, 2.0]), square).tolist() == [True, False]
    with pytest.raises(ValueError, match="3 finite"):
        DataMask.from_polygon(np.array([[0.0, 0.0], [1.0, 1.0]]), 1.0, 1.0)


def test_field_data_mask_everywhere_without_no_data_and_from_the_boundary_when_given():
    rgb = np.zeros((20, 30, 3), np.uint8)
    full = Field("f", rgb, np.zeros((20, 30), np.uint8), 0.1)
    assert full.data_mask.bounds == Rect(0.0, 0.0, 3.0, 2.0)
    poly = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    bounded = Field("g", rgb, np.zeros((20, 30), np.uint8), 0.1, boundary_m=poly)
    assert bounded.data_mask.any(Rect(0.2, 0.2, 0.4, 0.4)) and not bounded.data_mask.any(Rect(2.0, 1.5, 3.0, 2.0))
    assert DataMask(np.zeros((2, 2), bool), 1.0, 2.0, 2.0).bounds is None
