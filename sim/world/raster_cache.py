"""A cache entry of a field's rasters: rgb.npy, labels.npy and meta.json in one folder.

Procedural fields (keyed by their generator parameters) and decoded field folders (keyed by
their files) are kept this way. An entry is written as a whole (a temporary folder renamed into
place) and read memory-mapped and read-only: a mission touches the labels it warps and scores,
and the image only when ground textures are (re)built (the default field is 384 MB; reading it
all took 1 s of every mission's start), and the cache cannot be written through.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from sim.core.io import atomic_dir


def write_rasters(folder: Path, rgb: np.ndarray, labels: np.ndarray, meta: dict) -> None:
    """Write the entry as a whole; a damaged entry is replaced, and a concurrent writer that
    finished first keeps its (identical) entry."""
    with atomic_dir(folder, replace=folder.exists()) as tmp:
        np.save(tmp / "rgb.npy", rgb)
        np.save(tmp / "labels.npy", labels)
        (tmp / "meta.json").write_text(json.dumps(meta, indent=2) + "\n")


def read_rasters(folder: Path) -> tuple[np.ndarray, np.ndarray, dict]:
    """(rgb, labels, meta) of an entry, the rasters plain read-only ndarrays over the mapping.
    OSError when absent or unreadable, ValueError when damaged."""
    meta = json.loads((folder / "meta.json").read_text())
    rgb = np.asarray(np.load(folder / "rgb.npy", mmap_mode="r"))
    labels = np.asarray(np.load(folder / "labels.npy", mmap_mode="r"))
    if not isinstance(meta, dict) or rgb.ndim != 3 or rgb.dtype != np.uint8 or labels.dtype != np.uint8 \
            or rgb.shape[:2] != labels.shape:
        raise ValueError(f"raster cache entry {folder}: meta or rasters of the wrong kind")
    return rgb, labels, meta
