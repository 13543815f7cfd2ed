"""How uneven a field is at the scale of a camera footprint: pure statistics on a label raster.

The planner can only gain from adapting where the vegetation and the weeds are uneven at the
scale of one footprint; these numbers measure that, for calibrating the procedural field against
the real (WeedMap) ones.  Everything here is numpy on a label raster (0 soil, 1 crop, 2 weed,
255 no data); `field_statistics` takes anything with `labels`, `gsd_m` and `name` (a
sim Field) and a camera with `footprint(h)` and `altitude_for_gsd(g)`.

Conventions (they reproduce the "footprint_stats" of the WeedMap field.json files exactly):
- Footprint cells tile the field from its north-west corner (pixel row 0, column 0) in a grid of
  footprint size, as the lawnmower does: ceil(W / w) columns and ceil(H / h) rows, the last
  column / row reaching past the east / south edge.  Cell edges are rounded to whole pixels.
- A cell is kept when it lies wholly inside the raster and at least half of it is labelled
  (label != 255).  The lawnmower's overhanging last column / row is left out: keeping it when
  half of its full area (outside the raster counting as unlabelled) is labelled
  (partial_cells=True) gives 9 instead of 8 cells on weedmap-003 and 13 instead of 12 on
  weedmap-a, and no longer matches field.json.  On a field smaller than one footprint this
  leaves no cells at all.
- Per kept cell: sigma (vegetation ratio) = (crop + weed) / labelled pixels; weed fraction =
  weed / labelled pixels.  Means are plain means over kept cells (each cell counts once, not
  weighted by its labelled area); CV = population std (ddof 0) / mean; quantiles are numpy's
  linear interpolation.
- A cell has "no weed" when its weed fraction is below NO_WEED_THRESHOLD = 1e-4 (one weed pixel
  in 10,000 labelled ones: about 0.015 m2 in a 14.4 m x 10.8 m cell, i.e. a single small weed
  or stray labelling specks, well below anything worth a descent).
- Weed correlation length: weed fraction on a grid of square cells of round(1 m / gsd) pixels
  (same anchoring and half-labelled rule), the isotropic autocorrelation
  r(d) = sum_{pairs at lag ~d} (z_i - m)(z_j - m) / (n_pairs(d) * var), over all pairs of kept
  cells (m, var: mean and population variance of the kept cells), in lag bins one cell wide
  centred on 0, 1, 2, ... cells (bin distance = the pair-weighted mean distance in the bin), up
  to half the grid's smaller side.  The length is where r first drops below 1/e, linearly
  interpolated between the two bins either side (r(0) = 1); a length under one cell only says
  "shorter than the grid resolves" (white noise per cell gives ~0.75 cell).  None when the field has no weed
  (or no variance), or r stays above 1/e out to the largest lag (see `reached`).
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Iterable, Sequence

import numpy as np

from sim.core.camera import CameraModel
from sim.core.classes import CROP, SOIL, WEED

NO_WEED_THRESHOLD = 1e-4
MIN_LABELLED_FRACTION = 0.5
CORRELATION_CELL_M = 1.0
QUANTILES = (0.1, 0.5, 0.9)
_COUNT_TOL = 1e-9  # as planner.coverage: a field of exactly k footprints needs k, not k + 1


# --------------------------------------------------------------------------------------------
# cell grids


@dataclass(frozen=True, eq=False)
class CellGrid:
    """Pixel counts per cell of the lawnmower grid anchored at the raster's north-west corner.

    row_edges / col_edges: pixel boundaries of the full (unclipped) cells, length nrows + 1 /
    ncols + 1; the last may lie past the raster (the lawnmower's overhanging last row / column).
    Counts only see pixels inside the raster.  `keep` is the statistics' cell selection: at
    least min_labelled_fraction of the full cell labelled and, unless partial_cells, the cell
    wholly inside the raster (the convention of the WeedMap field.json numbers).
    """

    gsd_m: float
    cell_w_m: float
    cell_h_m: float
    raster_shape: tuple[int, int]
    row_edges: np.ndarray
    col_edges: np.ndarray
    labelled: np.ndarray
    vegetation: np.ndarray
    weed: np.ndarray
    min_labelled_fraction: float = MIN_LABELLED_FRACTION
    partial_cells: bool = False

    @property
    def shape(self) -> tuple[int, int]:
        return self.labelled.shape

    @property
    def cell_area_px(self) -> np.ndarray:
        """Full area of each cell in pixels, including any part outside the raster."""
        return np.outer(np.diff(self.row_edges), np.diff(self.col_edges)).astype(float)

    @property
    def labelled_fraction(self) -> np.ndarray:
        return self.labelled / self.cell_area_px

    @property
    def complete(self) -> np.ndarray:
        """Cells wholly inside the raster."""
        h, w = self.raster_shape
        return (self.row_edges[1:, None] <= h) & (self.col_edges[None, 1:] <= w)

    @property
    def keep(self) -> np.ndarray:
        """The cells the statistics use (see the class notes)."""
        k = (self.labelled > 0) & (self.labelled >= self.min_labelled_fraction * self.cell_area_px - 1e-9)
        return k if self.partial_cells else k & self.complete

    def _ratio(self, counts: np.ndarray) -> np.ndarray:
        out = np.full(self.shape, np.nan)
        k = self.keep
        out[k] = counts[k] / self.labelled[k]
        return out

    @property
    def sigma(self) -> np.ndarray:
        """(crop + weed) / labelled per kept cell; NaN elsewhere."""
        return self._ratio(self.vegetation)

    @property
    def weed_fraction(self) -> np.ndarray:
        """weed / labelled per kept cell; NaN elsewhere."""
        return self._ratio(self.weed)

    def extent_m(self) -> tuple[float, float, float, float]:
        """(x0, x1, y0, y1) of the whole grid in world metres (x east, y north, y = 0 the raster's south edge)."""
        g = self.gsd_m
        top = self.raster_shape[0] * g
        return 0.0, float(self.col_edges[-1]) * g, top - float(self.row_edges[-1]) * g, top


def grid_edges(extent_px: int, cell_px: float) -> np.ndarray:
    """Pixel edges of the lawnmower grid of cell_px cells covering extent_px from 0 (at least one cell):
    ceil(extent / cell) cells, edges rounded to whole pixels, the last edge possibly past extent_px."""
    if not (cell_px > 0):
        raise ValueError(f"cell size must be > 0 px, got {cell_px!r}")
    n = max(1, math.ceil(extent_px / cell_px - _COUNT_TOL))
    edges = np.rint(np.arange(n + 1) * cell_px).astype(np.int64)
    if np.any(np.diff(edges) <= 0):
        raise ValueError(f"cell size {cell_px} px rounds to an empty cell")
    return edges


def cell_grids(labels: np.ndarray, gsd_m: float, cells_m: Sequence[tuple[float, float]],
               min_labelled_fraction: float = MIN_LABELLED_FRACTION, partial_cells: bool = False) -> list[CellGrid]:
    """Counts of labelled (0, 1, 2), vegetation (1, 2) and weed (2) pixels per cell, for several
    cell sizes (width_m, height_m) at once: one pass over the raster for all of them."""
    labels = np.asarray(labels)
    if labels.ndim != 2 or labels.size == 0:
        raise ValueError(f"labels must be a non-empty 2-D array, got shape {labels.shape}")
    if not (gsd_m > 0):
        raise ValueError(f"gsd_m must be > 0 m/px, got {gsd_m!r}")
    if not (0.0 < min_labelled_fraction <= 1.0):
        raise ValueError(f"min_labelled_fraction must be in (0, 1], got {min_labelled_fraction!r}")
    h, w = labels.shape
    edges = [(grid_edges(h, ch / gsd_m), grid_edges(w, cw / gsd_m)) for cw, ch in cells_m]
    rcuts = np.unique(np.concatenate([np.minimum(r, h) for r, _ in edges] + [np.array([0, h])]))
    ccuts = np.unique(np.concatenate([np.minimum(c, w) for _, c in edges] + [np.array([0, w])]))
    weed = labels == WEED
    veg = weed | (labels == CROP)
    valid = veg | (labels == SOIL)
    integrals = []
    for mask in (valid, veg, weed):  # integral images sampled at the union of all cell edges
        blocks = np.add.reduceat(np.add.reduceat(mask, rcuts[:-1], axis=0, dtype=np.int64), ccuts[:-1], axis=1)
        integ = np.zeros((len(rcuts), len(ccuts)), np.int64)
        integ[1:, 1:] = blocks.cumsum(0).cumsum(1)
        integrals.append(integ)
    out = []
    for (cw, ch), (re, ce) in zip(cells_m, edges):
        ri, ci = np.searchsorted(rcuts, np.minimum(re, h)), np.searchsorted(ccuts, np.minimum(ce, w))
        counts = [I[np.ix_(ri[1:], ci[1:])] - I[np.ix_(ri[:-1], ci[1:])] - I[np.ix_(ri[1:], ci[:-1])] + I[np.ix_(ri[:-1], ci[:-1])]
                  for I in integrals]
        out.append(CellGrid(
            gsd_m=float(gsd_m), cell_w_m=float(cw), cell_h_m=float(ch), raster_shape=(h, w), row_edges=re, col_edges=ce,
            labelled=counts[0], vegetation=counts[1], weed=counts[2],
            min_labelled_fraction=float(min_labelled_fraction), partial_cells=bool(partial_cells),
        ))
    return out


def cell_grid(labels: np.ndarray, gsd_m: float, cell_w_m: float, cell_h_m: float,
              min_labelled_fraction: float = MIN_LABELLED_FRACTION, partial_cells: bool = False) -> CellGrid:
    """Counts per cell of cell_w_m x cell_h_m (see cell_grids)."""
    return cell_grids(labels, gsd_m, [(cell_w_m, cell_h_m)], min_labelled_fraction, partial_cells)[0]


# --------------------------------------------------------------------------------------------
# summaries


@dataclass(frozen=True)
class Summary:
    """Distribution of one per-cell quantity over the kept cells (None where there are none)."""

    n: int
    mean: float | None
    std: float | None
    cv: float | None
    q10: float | None
    q50: float | None
    q90: float | None


def summarize(values: Iterable[float]) -> Summary:
    """Mean, population std, CV (std / mean; None when the mean is 0) and 10/50/90 % quantiles."""
    v = np.asarray(list(values) if not isinstance(values, np.ndarray) else values, float).reshape(-1)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return Summary(0, None, None, None, None, None, None)
    mean, std = float(v.mean()), float(v.std())
    q = np.quantile(v, QUANTILES)
    return Summary(int(v.size), mean, std, std / mean if mean > 0 else None, float(q[0]), float(q[1]), float(q[2]))


@dataclass(frozen=True)
class FootprintLevelStats:
    """Footprint-cell statistics at one GSD level."""

    gsd_cm: float
    altitude_m: float
    footprint_m: tuple[float, float]
    grid: tuple[int, int]  # (columns, rows) of the tiling
    n_cells: int  # kept cells (at least half labelled; complete unless partial_cells)
    sigma: Summary
    weed: Summary
    no_weed_share: float | None


def footprint_level_stats(grid: CellGrid, gsd_cm: float = float("nan"), altitude_m: float = float("nan"),
                          no_weed_threshold: float = NO_WEED_THRESHOLD) -> FootprintLevelStats:
    keep = grid.keep
    sigma, weed = grid.sigma[keep], grid.weed_fraction[keep]
    return FootprintLevelStats(
        gsd_cm=float(gsd_cm), altitude_m=float(altitude_m), footprint_m=(grid.cell_w_m, grid.cell_h_m),
        grid=(grid.shape[1], grid.shape[0]), n_cells=int(keep.sum()), sigma=summarize(sigma), weed=summarize(weed),
        no_weed_share=float(np.mean(weed < no_weed_threshold)) if weed.size else None,
    )


def class_fractions(labels: np.ndarray) -> tuple[dict[str, float | None], int]:
    """Soil / crop / weed shares of the labelled pixels (255 excluded) and the labelled pixel count."""
    counts = np.bincount(np.asarray(labels).reshape(-1), minlength=256)
    n = int(counts[SOIL] + counts[CROP] + counts[WEED])
    names = {SOIL: "soil", CROP: "crop", WEED: "weed"}
    return {names[c]: (int(counts[c]) / n if n else None) for c in (SOIL, CROP, WEED)}, n


# --------------------------------------------------------------------------------------------
# spatial correlation


@dataclass(frozen=True)
class Correlogram:
    """Isotropic autocorrelation against lag: bin distances (m), r, and the pair count per bin."""

    cell_m: float
    lags_m: tuple[float, ...]
    r: tuple[float, ...]
    pairs: tuple[int, ...]


def correlogram(values: np.ndarray, mask: np.ndarray, cell_m: float, max_lag_cells: float | None = None,
                min_pairs: int = 10) -> Correlogram | None:
    """Autocorrelation of `values` over the cells in `mask` (see the module notes); None without variance.

    Lag bins are one cell wide, centred on 0, 1, 2, ... cells; max_lag_cells defaults to half the
    smaller side of the grid; bins with fewer than min_pairs (ordered) pairs are dropped.
    """
    values = np.asarray(values, float)
    mask = np.asarray(mask, bool) & np.isfinite(values)
    if values.shape != mask.shape or values.ndim != 2:
        raise ValueError(f"values and mask must be 2-D arrays of one shape, got {values.shape} and {mask.shape}")
    if mask.sum() < 2:
        return None
    z = values[mask]
    mean, var = float(z.mean()), float(z.var())
    if not (var > 1e-300):
        return None
    h, w = mask.shape
    if max_lag_cells is None:
        max_lag_cells = 0.5 * min(h, w)
    shape = (2 * h, 2 * w)  # zero padding: no wrap-around
    zc = np.where(mask, values - mean, 0.0)
    m = mask.astype(float)
    fz, fm = np.fft.rfft2(zc, shape), np.fft.rfft2(m, shape)
    cov = np.fft.irfft2(fz * np.conj(fz), shape)
    npairs = np.rint(np.fft.irfft2(fm * np.conj(fm), shape))
    dy = np.fft.fftfreq(shape[0], 1.0 / shape[0])[:, None]  # signed lags in cells
    dx = np.fft.fftfreq(shape[1], 1.0 / shape[1])[None, :]
    dist = np.hypot(dy, dx)
    ok = (npairs > 0.5) & (dist <= max_lag_cells + 0.5)
    bins = np.rint(dist[ok]).astype(np.int64)
    wts = npairs[ok]
    nb = int(bins.max()) + 1 if bins.size else 0
    sum_cov = np.bincount(bins, cov[ok], nb)
    sum_n = np.bincount(bins, wts, nb)
    sum_d = np.bincount(bins, wts * dist[ok], nb)
    lags, r, pairs = [], [], []
    for k in range(nb):
        if sum_n[k] < max(1, min_pairs) and k > 0:
            continue
        if sum_n[k] <= 0:
            continue
        lags.append(float(sum_d[k] / sum_n[k] * cell_m))
        r.append(float(sum_cov[k] / (sum_n[k] * var)))
        pairs.append(int(sum_n[k]))
    return Correlogram(float(cell_m), tuple(lags), tuple(r), tuple(pairs))


def correlation_length(lags_m: Sequence[float], r: Sequence[float], threshold: float = 1.0 / math.e) -> float | None:
    """First lag where r drops below threshold, linear between the bins either side; None if never."""
    for i in range(1, len(r)):
        if r[i] < threshold:
            d0, d1, r0, r1 = lags_m[i - 1], lags_m[i], r[i - 1], r[i]
            t = (r0 - threshold) / (r0 - r1) if r0 != r1 else 0.0
            return float(d0 + t * (d1 - d0))
    return None


@dataclass(frozen=True)
class WeedCorrelation:
    """Spatial correlation of the weed fraction on ~1 m cells."""

    cell_m: float
    n_cells: int
    length_m: float | None
    reached: bool  # False: no weed / no variance, or r stays above 1/e out to max_lag_m
    max_lag_m: float
    correlogram: Correlogram | None


def correlation_cell_m(gsd_m: float, cell_m: float = CORRELATION_CELL_M) -> float:
    """The correlation grid's cell: round(cell_m / gsd_m) whole pixels (so the cells are square)."""
    return max(1, int(round(cell_m / gsd_m))) * gsd_m


def weed_correlation_from_grid(grid: CellGrid) -> WeedCorrelation:
    """Correlation length of the weed fraction over the kept cells of a square-cell grid."""
    keep = grid.keep
    max_lag = 0.5 * min(grid.shape)
    cell = grid.cell_w_m
    cg = correlogram(grid.weed_fraction, keep, cell, max_lag) if grid.weed[keep].sum() > 0 else None
    length = correlation_length(cg.lags_m, cg.r) if cg is not None else None
    return WeedCorrelation(float(cell), int(keep.sum()), length, length is not None, float(max_lag * cell), cg)


def weed_correlation(labels: np.ndarray, gsd_m: float, cell_m: float = CORRELATION_CELL_M,
                     min_labelled_fraction: float = MIN_LABELLED_FRACTION, partial_cells: bool = False) -> WeedCorrelation:
    """Correlation length of the weed fraction on square cells of round(cell_m / gsd_m) pixels."""
    cell = correlation_cell_m(gsd_m, cell_m)
    return weed_correlation_from_grid(cell_grid(labels, gsd_m, cell, cell, min_labelled_fraction, partial_cells))


# --------------------------------------------------------------------------------------------
# a field


@dataclass(frozen=True)
class FieldStatistics:
    """Everything `field_statistics` measures for one field; `to_dict` is the JSON form."""

    name: str
    gsd_m: float
    size_m: tuple[float, float]
    labelled_area_m2: float
    class_fractions: dict
    levels: tuple[FootprintLevelStats, ...]
    weed_correlation: WeedCorrelation
    no_weed_threshold: float = NO_WEED_THRESHOLD
    min_labelled_fraction: float = MIN_LABELLED_FRACTION
    partial_cells: bool = False
    spec: str = ""

    def level(self, gsd_cm: float) -> FootprintLevelStats:
        for lv in self.levels:
            if abs(lv.gsd_cm - gsd_cm) < 1e-9:
                return lv
        raise KeyError(f"no statistics at {gsd_cm} cm/px (have {[lv.gsd_cm for lv in self.levels]})")

    def to_dict(self, correlogram: bool = False) -> dict:
        """Plain JSON-able dict; the correlogram (lags, r, pairs) only when asked for."""
        d = asdict(self)
        if not correlogram:
            d["weed_correlation"].pop("correlogram", None)
        return d


def field_statistics(field, camera: CameraModel, gsd_levels_cm: Iterable[float],
                     min_labelled_fraction: float = MIN_LABELLED_FRACTION, no_weed_threshold: float = NO_WEED_THRESHOLD,
                     correlation_cell: float = CORRELATION_CELL_M, partial_cells: bool = False, spec: str = "") -> FieldStatistics:
    """Footprint-scale statistics of `field` (labels, gsd_m, name) for `camera` at each GSD (cm/px).

    partial_cells=True also keeps the lawnmower's
    overhanging edge cells (at least half labelled of their full area); the default, complete
    cells only, is the convention of the WeedMap field.json numbers.
    """
    return measure_field(field, camera, gsd_levels_cm, (), min_labelled_fraction, no_weed_threshold,
                         correlation_cell, partial_cells, spec)[0]


def measure_field(field, camera: CameraModel, gsd_levels_cm: Iterable[float], map_gsd_cm: Iterable[float] = (),
                  min_labelled_fraction: float = MIN_LABELLED_FRACTION, no_weed_threshold: float = NO_WEED_THRESHOLD,
                  correlation_cell: float = CORRELATION_CELL_M, partial_cells: bool = False,
                  spec: str = "") -> tuple[FieldStatistics, dict[float, CellGrid]]:
    """field_statistics plus the footprint CellGrids at map_gsd_cm (for maps), from one pass over the raster."""
    gsd_levels_cm = [float(x) for x in gsd_levels_cm]
    extra = [float(x) for x in map_gsd_cm]
    if not all(x > 0 and math.isfinite(x) for x in gsd_levels_cm + extra):
        raise ValueError(f"GSD levels must be > 0 cm/px, got {gsd_levels_cm + extra}")
    labels, g = np.asarray(field.labels), float(field.gsd_m)
    alts = [camera.altitude_for_gsd(x / 100.0) for x in gsd_levels_cm + extra]
    cells = [tuple(camera.footprint(a)) for a in alts]
    corr_cell = correlation_cell_m(g, correlation_cell)
    grids = cell_grids(labels, g, cells + [(corr_cell, corr_cell)], min_labelled_fraction, partial_cells)
    corr_grid = grids[-1]
    n_lab, n_veg, n_weed = (int(a.sum()) for a in (corr_grid.labelled, corr_grid.vegetation, corr_grid.weed))
    fractions = {"soil": (n_lab - n_veg) / n_lab if n_lab else None, "crop": (n_veg - n_weed) / n_lab if n_lab else None,
                 "weed": n_weed / n_lab if n_lab else None}
    levels = tuple(footprint_level_stats(gr, x, a, no_weed_threshold)
                   for gr, x, a in zip(grids[:len(gsd_levels_cm)], gsd_levels_cm, alts))
    h, w = labels.shape
    stats = FieldStatistics(
        name=str(getattr(field, "name", "")), gsd_m=g, size_m=(w * g, h * g), labelled_area_m2=n_lab * g * g,
        class_fractions=fractions, levels=levels, weed_correlation=weed_correlation_from_grid(corr_grid),
        no_weed_threshold=float(no_weed_threshold), min_labelled_fraction=float(min_labelled_fraction),
        partial_cells=bool(partial_cells), spec=spec,
    )
    return stats, dict(zip(extra, grids[len(gsd_levels_cm):-1]))


def footprint_grid(field, gsd_cm: float, camera: CameraModel, min_labelled_fraction: float = MIN_LABELLED_FRACTION,
                   partial_cells: bool = False) -> CellGrid:
    """The footprint CellGrid of `field` at gsd_cm (for maps)."""
    fw, fh = camera.footprint(camera.altitude_for_gsd(gsd_cm / 100.0))
    return cell_grid(field.labels, float(field.gsd_m), fw, fh, min_labelled_fraction, partial_cells)

