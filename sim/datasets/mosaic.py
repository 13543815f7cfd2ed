"""Putting shuffled tiles back together: edge matching, placement on a grid, mosaics.

Tiles cut from one orthomosaic agree along the edges they shared: the facing 1-px borders of true
neighbours differ by about 5 grey levels (mean absolute difference, MAD) against tens for random
pairs. Mutual best matches that pass a ratio test link tiles east-west and north-south; the links
grow components on integer grids, and a link that would put two tiles in one cell or contradict
a placement is dropped. Pure numpy, no I/O.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Mapping, Sequence

import numpy as np

from sim.core.classes import IGNORE


class RebuildError(RuntimeError):
    """The tiles do not assemble into fields (e.g. no tile holds data)."""


MIN_EDGE_DATA_PX = 24
"""An edge (1-px border row or column) takes part in matching only when at least this many of its
pixels hold data (any channel non-zero).  Nearly black edges at field borders would otherwise
match each other (black agrees with black) and chain unrelated tiles together."""
MATCH_MAX_MAD = 12.0  # grey levels; true neighbours are about 5, random pairs about 40
MATCH_RATIO = 0.6  # the best match must beat the second best by this factor, for both tiles

# --------------------------------------------------------------------------------------------
# edge matching

EDGES = ("north", "south", "west", "east")


def tile_edges(rgb: np.ndarray) -> dict[str, np.ndarray]:
    """The four 1-px borders of a tile, each (length, channels): north/south rows, west/east columns."""
    return {"north": rgb[0], "south": rgb[-1], "west": rgb[:, 0], "east": rgb[:, -1]}


def edge_takes_part(edge: np.ndarray, min_data_px: int = MIN_EDGE_DATA_PX) -> bool:
    """Whether an edge holds enough data to be matched (see MIN_EDGE_DATA_PX)."""
    return int(edge.any(axis=-1).sum()) >= min_data_px


def edge_mad(a: np.ndarray, b: np.ndarray, chunk: int = 32) -> np.ndarray:
    """(n, m) mean absolute difference between edges a[i] and b[j], over all pixels and channels.

    a: (n, L, C), b: (m, L, C), any numeric dtype.
    """
    a2 = a.reshape(len(a), -1).astype(np.float32)
    b2 = b.reshape(len(b), -1).astype(np.float32)
    if a2.shape[1] != b2.shape[1]:
        raise ValueError(f"edges differ in length: {a.shape[1:]} vs {b.shape[1:]}")
    out = np.empty((len(a2), len(b2)), np.float32)
    for i in range(0, len(a2), chunk):
        out[i:i + chunk] = np.abs(a2[i:i + chunk, None, :] - b2[None, :, :]).mean(axis=2)
    return out


def _best_two(cost: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per row: index of the smallest, the smallest and the second smallest (inf if none)."""
    n, m = cost.shape
    if m == 0:
        inf = np.full(n, np.inf)
        return np.zeros(n, int), inf, inf
    arg = cost.argmin(axis=1)
    best = cost[np.arange(n), arg]
    second = np.partition(cost, 1, axis=1)[:, 1] if m > 1 else np.full(n, np.inf)
    return arg, best, second


def mutual_best_matches(
    cost: np.ndarray, ratio: float = MATCH_RATIO, max_cost: float = MATCH_MAX_MAD,
) -> list[tuple[int, int, float]]:
    """(i, j, cost) for pairs that are each other's best match, below max_cost, and pass the ratio
    test on both sides (best < ratio x second best in row i and in column j).

    Use inf in `cost` for pairs that must not match (a tile with itself, edges without data).
    """
    cost = np.asarray(cost, dtype=np.float64)
    r_arg, r_best, r_second = _best_two(cost)
    c_arg, c_best, c_second = _best_two(cost.T)
    out = []
    for i in range(cost.shape[0]):
        j = int(r_arg[i])
        if not (r_best[i] < max_cost and r_best[i] < ratio * r_second[i]):
            continue
        if c_arg[j] == i and c_best[j] < ratio * c_second[j]:
            out.append((i, j, float(r_best[i])))
    return out


@dataclass(frozen=True)
class Link:
    """Tile b lies at (dr, dc) from tile a (east neighbour: (0, 1); south neighbour: (1, 0))."""

    a: int
    b: int
    dr: int
    dc: int
    cost: float


def match_links(
    edges: Sequence[Mapping[str, np.ndarray]], min_data_px: int = MIN_EDGE_DATA_PX,
    ratio: float = MATCH_RATIO, max_cost: float = MATCH_MAX_MAD,
) -> list[Link]:
    """Neighbour links between tiles from their edges: east against west, south against north."""
    links: list[Link] = []
    for near, far, (dr, dc) in (("east", "west", (0, 1)), ("south", "north", (1, 0))):
        if not edges:
            break
        a = np.stack([e[near] for e in edges])
        b = np.stack([e[far] for e in edges])
        cost = edge_mad(a, b).astype(np.float64)
        use_a = np.array([edge_takes_part(x, min_data_px) for x in a])
        use_b = np.array([edge_takes_part(x, min_data_px) for x in b])
        cost[~use_a, :] = np.inf
        cost[:, ~use_b] = np.inf
        np.fill_diagonal(cost, np.inf)  # a tile is not its own neighbour
        links += [Link(i, j, dr, dc, c) for i, j, c in mutual_best_matches(cost, ratio, max_cost)]
    return links


def place_tiles(n: int, links: Sequence[Link]) -> tuple[list[dict[int, tuple[int, int]]], list[Link]]:
    """Grow grid placements from links, most confident (lowest cost) first.

    A link that would put two tiles in one cell, or that contradicts the placement already
    grown, is dropped.  Returns the components, each {tile: (row, col)} with rows and columns
    from 0, largest first (ties: smallest tile id first), and the dropped links.
    """
    comp = list(range(n))
    pos = [(0, 0)] * n
    cells: dict[int, dict[tuple[int, int], int]] = {i: {(0, 0): i} for i in range(n)}
    dropped: list[Link] = []
    for link in sorted(links, key=lambda k: (k.cost, k.a, k.b, k.dr)):
        ca, cb = comp[link.a], comp[link.b]
        want = (pos[link.a][0] + link.dr, pos[link.a][1] + link.dc)
        if ca == cb:
            if pos[link.b] != want:
                dropped.append(link)
            continue
        shift = (want[0] - pos[link.b][0], want[1] - pos[link.b][1])  # moves b's component onto a's frame
        if len(cells[cb]) <= len(cells[ca]):
            src, dst = cb, ca
        else:
            src, dst, shift = ca, cb, (-shift[0], -shift[1])
        moved = {(r + shift[0], c + shift[1]): t for (r, c), t in cells[src].items()}
        if any(cell in cells[dst] for cell in moved):
            dropped.append(link)
            continue
        for cell, t in moved.items():
            comp[t], pos[t] = dst, cell
        cells[dst].update(moved)
        del cells[src]
    comps = []
    for members in cells.values():
        r0 = min(r for r, _ in members)
        c0 = min(c for _, c in members)
        comps.append({t: (r - r0, c - c0) for (r, c), t in members.items()})
    comps.sort(key=lambda m: (-len(m), min(m)))
    return comps, dropped


# --------------------------------------------------------------------------------------------
# mosaics


def row_major(n: int, cols: int) -> list[tuple[int, int]]:
    """Grid cells of tiles 0 .. n-1 laid out row by row, `cols` a row."""
    return [(i // cols, i % cols) for i in range(n)]


def assemble(
    cells: Mapping[object, tuple[int, int]], read: Callable[[object], tuple[np.ndarray, np.ndarray]],
    tile_w: int, tile_h: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Mosaic of rgb and labels from {tile: (row, col)}; read(tile) gives (rgb, labels); empty cells
    are black with IGNORE labels."""
    rows = 1 + max(r for r, _ in cells.values())
    cols = 1 + max(c for _, c in cells.values())
    rgb = np.zeros((rows * tile_h, cols * tile_w, 3), np.uint8)
    labels = np.full((rows * tile_h, cols * tile_w), IGNORE, np.uint8)
    for tile, (r, c) in cells.items():
        t_rgb, t_lab = read(tile)
        ys, xs = slice(r * tile_h, (r + 1) * tile_h), slice(c * tile_w, (c + 1) * tile_w)
        rgb[ys, xs], labels[ys, xs] = t_rgb, t_lab
    return rgb, labels


def crop_to_labels(rgb: np.ndarray, labels: np.ndarray) -> tuple[np.ndarray, np.ndarray, tuple[int, int]]:
    """Crop to the bounding box of the labelled pixels (label != IGNORE); also its top-left (x, y)."""
    rows = np.flatnonzero((labels != IGNORE).any(axis=1))
    cols = np.flatnonzero((labels != IGNORE).any(axis=0))
    if not len(rows):
        raise RebuildError("the mosaic holds no labelled pixel")
    y0, y1, x0, x1 = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
    return rgb[y0:y1, x0:x1].copy(), labels[y0:y1, x0:x1].copy(), (int(x0), int(y0))
