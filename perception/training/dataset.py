"""Training / validation data for ERFNet: simulator renders with pixel-exact ground truth.

Nothing is flown.  For each field the camera is placed at random positions and yaws at
altitudes covering a GSD range (default 0.8-3.5 cm/px) and `sim.world.World.capture` renders
the RGB image and its labels.  Pairs are written as PNG (rgb/NNNNNN.png, labels/NNNNNN.png)
with a manifest of JSON lines (field, pose, GSD, files) and a summary dataset.json.

Rects: a source may restrict the camera to a world rectangle (e.g. the western 75 % of a
real field, holding its eastern 25 % out for evaluation).  The footprint is placed inside the
region whenever it fits; any label pixel whose ground point lies outside the region (or outside
the field) is set to IGNORE, so a held-out region is never scored in training and only the
held-out region is scored in validation.

Default sources: procedural fields with seeds 101, 102, 103 (30 x 20 m) for training, seed 201
for validation (the default field is seed 0 and is never used), plus potato-north when present
(training: western 75 %, validation: eastern 25 %).
"""
from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator, Sequence

import cv2
import numpy as np

from sim.core.camera import CameraModel
from sim.core.capture import pixels_inside
from sim.core.classes import IGNORE
from sim.core.field import Field
from sim.core.geometry import Rect
from sim.core.io import read_json_object
from sim.core.pose import Pose
from sim.core.resources import reference_fields_dir

SHARED_FIELDS = reference_fields_dir()
POTATO_NORTH = SHARED_FIELDS / "potato-north"
# CIR network: trained on weedmap-a and weedmap-b only (weedmap-c and weedmap-003 stay unseen, one
# to initialise the decision function and one to test, as in the paper's split). Validation is
# the southern part of weedmap-b holding this share of its labelled pixels.
WEEDMAP_TRAIN_FIELDS = ("weedmap-a", "weedmap-b")
WEEDMAP_VAL_FIELD = "weedmap-b"
WEEDMAP_VAL_FRACTION = 0.2
# WeedMap rasters are ~50-60 % no-data; renders must show mostly labelled field.
WEEDMAP_MIN_LABELLED = 0.5
TRAIN_SEEDS = (101, 102, 103)
VAL_SEEDS = (201,)
# Calibration (perception.training.calibrate) needs a field that is neither trained on nor evaluated on.
CALIB_SEEDS = (301,)
PROCEDURAL_SIZE_M = (30.0, 20.0)
TRAINING_PRESET = "classic"
"""The preset the shipped RGB weights were trained on (the generator before presets)."""
GSD_RANGE_M = (0.008, 0.035)
# Validation renders are taken exactly at these GSDs (m/px); bins are reported by their centre.
VAL_GSDS_M = (0.010, 0.015, 0.020, 0.025, 0.030, 0.035)
HOLDOUT_EAST_FRACTION = 0.25
MANIFEST = "manifest.jsonl"
SUMMARY = "dataset.json"


@dataclass(frozen=True)
class Source:
    """A field to render from, a name for the manifest and the region the camera may see."""

    name: str
    load: Callable[[], Field]
    region: Callable[[Field], Rect] | None = None
    min_labelled: float = 0.0  # least share of labelled (not IGNORE) pixels a render must show


def footprint_half_extents(camera: CameraModel, altitude_m: float, yaw: float) -> tuple[float, float]:
    """Half widths in world x and y of the axis-aligned box around a yawed footprint."""
    fw, fh = camera.footprint(altitude_m)
    c, s = abs(math.cos(yaw)), abs(math.sin(yaw))
    return 0.5 * (fw * c + fh * s), 0.5 * (fw * s + fh * c)


def sample_pose(
    rng: np.random.Generator, camera: CameraModel, region: Rect, gsd_m: float, tries: int = 20
) -> Pose:
    """A random pose at GSD `gsd_m` whose footprint lies inside `region` when any yaw allows it.

    Tries random yaws; if none fits, the footprint is centred on the region (its overhang is
    masked to IGNORE later).
    """
    z = camera.altitude_for_gsd(gsd_m)
    for _ in range(tries):
        yaw = float(rng.uniform(-math.pi, math.pi))
        ex, ey = footprint_half_extents(camera, z, yaw)
        if region.x1 - region.x0 >= 2 * ex and region.y1 - region.y0 >= 2 * ey:
            x = float(rng.uniform(region.x0 + ex, region.x1 - ex))
            y = float(rng.uniform(region.y0 + ey, region.y1 - ey))
            return Pose(x, y, z, yaw)
    # No yaw fits: take the axis-aligned yaw with the least overhang, centred where it overhangs.
    best = None
    for yaw in (0.0, math.pi / 2):
        ex, ey = footprint_half_extents(camera, z, yaw)
        over = max(0.0, 2 * ex - (region.x1 - region.x0)) * 2 * ey + max(0.0, 2 * ey - (region.y1 - region.y0)) * 2 * ex
        if best is None or over < best[0]:
            best = (over, yaw, ex, ey)
    _, yaw, ex, ey = best
    yaw += float(rng.choice([0.0, math.pi]))
    cx, cy = 0.5 * (region.x0 + region.x1), 0.5 * (region.y0 + region.y1)
    x = float(rng.uniform(region.x0 + ex, region.x1 - ex)) if region.x1 - region.x0 > 2 * ex else cx
    y = float(rng.uniform(region.y0 + ey, region.y1 - ey)) if region.y1 - region.y0 > 2 * ey else cy
    return Pose(x, y, z, yaw)


def max_gsd_for_region(camera: CameraModel, region: Rect, overhang: float = 1.25) -> float:
    """Largest GSD whose footprint's short side is at most `overhang` x the region's short side.

    Keeps renders of a narrow real field from being mostly off-field (IGNORE) pixels.
    """
    short_region = min(region.x1 - region.x0, region.y1 - region.y0)
    short_px = min(camera.image_width_px, camera.image_height_px)
    return overhang * short_region / short_px



def procedural_source(seed: int, size_m: tuple[float, float] = PROCEDURAL_SIZE_M, gsd_m: float = 0.005,
                      preset: str = TRAINING_PRESET) -> Source:
    """A procedural field of one preset (sim.world.procedural.PRESETS)."""
    def load() -> Field:
        from sim.world.procedural import load_or_generate

        return load_or_generate(seed, size_m[0], size_m[1], gsd_m=gsd_m, config=preset)

    return Source(f"synthetic:{seed}:{size_m[0]:g}x{size_m[1]:g}:{preset}", load)


def folder_source(path: Path, part: str, min_labelled: float = 0.0) -> Source:
    """A real field folder, its western part ('train') or eastern held-out part ('holdout')."""
    if part not in ("train", "holdout", "whole"):
        raise ValueError(f"part must be 'train', 'holdout' or 'whole', got {part!r}")

    def load() -> Field:
        from sim.world.field_io import load_field_folder

        return load_field_folder(path)

    def region(field: Field) -> Rect:
        split = (1.0 - HOLDOUT_EAST_FRACTION) * field.width_m
        if part == "train":
            return Rect(0.0, 0.0, split, field.height_m)
        if part == "holdout":
            return Rect(split, 0.0, field.width_m, field.height_m)
        return field.rect

    suffix = {"train": "-west75", "holdout": "-east25", "whole": ""}[part]
    return Source(f"{Path(path).name}{suffix}", load, region, min_labelled=min_labelled)



def south_split_y(labels: np.ndarray, gsd_m: float, fraction: float) -> float:
    """World y (m) below which `fraction` of the field's labelled pixels lie (row 0 is the north edge)."""
    per_row = (labels != IGNORE).sum(axis=1)[::-1]  # south first
    cum = np.cumsum(per_row)
    if cum[-1] == 0:
        raise ValueError("south_split_y: the field has no labelled pixels")
    rows_south = int(np.searchsorted(cum, fraction * cum[-1]))
    return rows_south * gsd_m


def weedmap_source(name: str, part: str, root: Path = SHARED_FIELDS) -> Source:
    """A WeedMap field folder: 'whole', or weedmap-b's 'train' (north) / 'holdout' (south) parts."""
    path = Path(root) / name

    def load() -> Field:
        from sim.world.field_io import load_field_folder

        return load_field_folder(path)

    def region(field: Field) -> Rect:
        if part == "whole":
            return field.rect
        y = south_split_y(field.labels, field.gsd_m, WEEDMAP_VAL_FRACTION)
        if part == "train":
            return Rect(0.0, y, field.width_m, field.height_m)
        return Rect(0.0, 0.0, field.width_m, y)

    if part not in ("whole", "train", "holdout"):
        raise ValueError(f"part must be 'whole', 'train' or 'holdout', got {part!r}")
    suffix = {"whole": "", "train": "-north80", "holdout": "-south20"}[part]
    return Source(f"{name}{suffix}", load, region, min_labelled=WEEDMAP_MIN_LABELLED)


def weedmap_sources(split: str, root: Path = SHARED_FIELDS) -> list[Source]:
    """The CIR network's training ('train') or validation ('val') sources."""
    if split == "val":
        return [weedmap_source(WEEDMAP_VAL_FIELD, "holdout", root)]
    return [weedmap_source(n, "train" if n == WEEDMAP_VAL_FIELD else "whole", root) for n in WEEDMAP_TRAIN_FIELDS]


def labelled_fraction(field: Field, camera: CameraModel, pose: Pose, grid: tuple[int, int] = (24, 18)) -> float:
    """Share of a coarse grid of image points whose ground lies on labelled field (cheap: no render)."""
    from sim.core.camera import image_to_ground

    gu, gv = grid
    u = (np.arange(gu) + 0.5) * camera.image_width_px / gu
    v = (np.arange(gv) + 0.5) * camera.image_height_px / gv
    uu, vv = np.meshgrid(u, v)
    pts = np.stack([uu.ravel(), vv.ravel(), np.ones(uu.size)])
    fx, fy, _ = field.world_to_pixel_matrix() @ image_to_ground(camera, pose) @ pts
    col, row = np.floor(fx).astype(int), np.floor(fy).astype(int)
    inside = (col >= 0) & (col < field.width_px) & (row >= 0) & (row < field.height_px)
    labelled = np.zeros(col.shape, bool)
    labelled[inside] = field.labels[row[inside], col[inside]] != IGNORE
    return float(labelled.mean())


def default_sources(split: str, real_fields: Sequence[Path] | None = None,
                    presets: Sequence[str] = (TRAINING_PRESET,)) -> list[Source]:
    """Training ('train'), validation ('val') or calibration ('calib') sources.

    Procedural fields of each preset; real fields default to potato-north when present; 'calib'
    is procedural only, since the real field's only held-out part is its validation region.
    """
    if split not in ("train", "val", "calib"):
        raise ValueError(f"split must be 'train', 'val' or 'calib', got {split!r}")
    seeds = {"train": TRAIN_SEEDS, "val": VAL_SEEDS, "calib": CALIB_SEEDS}[split]
    sources = [procedural_source(s, preset=p) for p in presets for s in seeds]
    if split == "calib":
        return sources
    reals = list(real_fields) if real_fields is not None else ([POTATO_NORTH] if POTATO_NORTH.is_dir() else [])
    for path in reals:
        sources.append(folder_source(Path(path), "train" if split == "train" else "holdout"))
    return sources


def render_samples(
    world, field: Field, region: Rect, camera: CameraModel, gsds: Sequence[float], rng: np.random.Generator,
    min_labelled: float = 0.0, tries: int = 50,
) -> Iterator[tuple[Pose, float, np.ndarray, np.ndarray]]:
    """Yield (pose, gsd, rgb, labels) per requested GSD, labels outside `region` set to IGNORE.

    min_labelled: poses are redrawn (up to `tries` times) until at least this share of the image
    sees labelled field; the last draw is kept otherwise.
    """
    for gsd in gsds:
        for _ in range(tries):
            pose = sample_pose(rng, camera, region, float(gsd))
            if min_labelled <= 0 or labelled_fraction(field, camera, pose) >= min_labelled:
                break
        cap = world.capture(camera, pose)
        yield pose, float(cap.gsd_m), cap.rgb, labels_in_region(cap, field, region)


def labels_in_region(capture, field: Field, region: Rect) -> np.ndarray:
    """A copy of the capture's labels, IGNORE where a pixel's ground lies outside `region`."""
    labels = capture.labels.copy()
    labels[~pixels_inside(capture, field, region)] = IGNORE
    return labels


GSD_SAMPLINGS = ("uniform", "log")


def sample_gsds(rng: np.random.Generator, lo: float, hi: float, n: int, sampling: str = "uniform") -> np.ndarray:
    """n GSDs in [lo, hi]: uniform, or uniform in log GSD ('log': as many images per octave, so the
    fine end, where an image holds few plants, is drawn more densely than uniform would)."""
    if sampling == "uniform":
        return rng.uniform(lo, hi, size=n)
    if sampling == "log":
        return np.exp(rng.uniform(np.log(lo), np.log(hi), size=n))
    raise ValueError(f"gsd_sampling must be one of {', '.join(GSD_SAMPLINGS)}, got {sampling!r}")


def generate_dataset(
    out_dir: str | Path,
    sources: Sequence[Source],
    per_source: int,
    *,
    gsds: Sequence[float] | None = None,
    gsd_range: tuple[float, float] = GSD_RANGE_M,
    gsd_sampling: str = "uniform",
    camera: CameraModel | None = None,
    seed: int = 0,
    renderer: str = "auto",
    time_budget_s: float | None = None,
    progress: bool = True,
) -> Path:
    """Render `per_source` pairs per source into out_dir; returns the manifest path.

    gsds: explicit GSDs (m/px) cycled through (validation), else drawn in gsd_range by
    `gsd_sampling` (sample_gsds).
    time_budget_s: stop cleanly (a complete, consistent manifest) once exceeded, sharing the
    budget equally between the sources.
    """
    from sim.world.world import World

    if per_source < 1:
        raise ValueError(f"per_source must be >= 1, got {per_source}")
    if not sources:
        raise ValueError("generate_dataset: no sources given")
    lo, hi = gsd_range
    if not (0 < lo <= hi):
        raise ValueError(f"gsd_range must satisfy 0 < lo <= hi, got {gsd_range}")
    camera = camera or CameraModel()
    out = Path(out_dir)
    (out / "rgb").mkdir(parents=True, exist_ok=True)
    (out / "labels").mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    started = time.perf_counter()
    index = 0
    counts = np.zeros(256, dtype=np.int64)
    per_field: dict[str, int] = {}
    used_renderer = None
    bands: tuple[str, ...] | None = None
    tmp_manifest = out / (MANIFEST + ".tmp")
    with open(tmp_manifest, "w") as manifest:
        for si, source in enumerate(sources):
            field = source.load()
            if bands is not None and field.bands != bands:
                raise ValueError(f"source {source.name}: bands {list(field.bands)} differ from the other sources' {list(bands)}")
            bands = field.bands
            region = source.region(field) if source.region else field.rect
            if gsds is not None:
                wanted = [float(gsds[i % len(gsds)]) for i in range(per_source)]
            else:
                cap = max(lo, min(hi, max_gsd_for_region(camera, region)))
                wanted = [float(g) for g in sample_gsds(rng, lo, cap, per_source, gsd_sampling)]
            deadline = None if time_budget_s is None else started + time_budget_s * (si + 1) / len(sources)
            bar = None
            if progress:
                from tqdm import tqdm

                bar = tqdm(total=per_source, desc=source.name, file=sys.stderr, leave=False)
            with World(field, renderer=renderer) as world:
                used_renderer = world.renderer
                done = 0
                for pose, gsd, rgb, labels in render_samples(world, field, region, camera, wanted, rng,
                                                             min_labelled=source.min_labelled):
                    name = f"{index:06d}.png"
                    cv2.imwrite(str(out / "rgb" / name), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_PNG_COMPRESSION, 1])
                    cv2.imwrite(str(out / "labels" / name), labels, [cv2.IMWRITE_PNG_COMPRESSION, 1])
                    counts += np.bincount(labels.ravel(), minlength=256)
                    record = {
                        "index": index,
                        "field": source.name,
                        "pose": {"x": pose.x, "y": pose.y, "z": pose.z, "yaw": pose.yaw},
                        "gsd_m": gsd,
                        "rgb": f"rgb/{name}",
                        "labels": f"labels/{name}",
                        "region": region.as_dict(),
                    }
                    manifest.write(json.dumps(record) + "\n")
                    index += 1
                    done += 1
                    if bar is not None:
                        bar.update(1)
                    if deadline is not None and time.perf_counter() > deadline:
                        break
            per_field[source.name] = done
            if bar is not None:
                bar.close()
            del field
    tmp_manifest.replace(out / MANIFEST)
    summary = {
        "samples": index,
        "per_field": per_field,
        "camera": {
            "sensor_width_mm": camera.sensor_width_mm,
            "focal_length_mm": camera.focal_length_mm,
            "image_width_px": camera.image_width_px,
            "image_height_px": camera.image_height_px,
        },
        "gsd_range_m": list(gsd_range) if gsds is None else None,
        "gsd_sampling": gsd_sampling if gsds is None else None,
        "gsds_m": list(gsds) if gsds is not None else None,
        "label_counts": {"soil": int(counts[0]), "crop": int(counts[1]), "weed": int(counts[2]), "ignore": int(counts[255])},
        "renderer": used_renderer,
        "bands": list(bands) if bands is not None else None,
        "seed": seed,
        "generation_s": round(time.perf_counter() - started, 1),
    }
    (out / SUMMARY).write_text(json.dumps(summary, indent=2) + "\n")
    return out / MANIFEST


def read_summary(data_dir: str | Path | None) -> dict:
    """The dataset.json of a render folder (renderer, GSDs, label counts); {} when there is none."""
    if data_dir is None or not (Path(data_dir) / SUMMARY).is_file():
        return {}
    return read_json_object(Path(data_dir) / SUMMARY, "dataset summary")


def read_manifest(data_dir: str | Path) -> list[dict]:
    """Records of a generated dataset; checks that the manifest and every file it names exist."""
    data_dir = Path(data_dir)
    path = data_dir / MANIFEST
    if not path.is_file():
        raise FileNotFoundError(f"dataset manifest {path} not found (generate it with python -m sim train-data)")
    records = []
    with open(path) as fh:
        for lineno, line in enumerate(fh, 1):
            if not line.strip():
                continue
            try:
                rec = json.loads(line)
                _ = rec["rgb"], rec["labels"], rec["gsd_m"], rec["field"]
            except (json.JSONDecodeError, KeyError, TypeError) as exc:
                raise ValueError(f"{path}:{lineno}: bad manifest record ({exc})") from exc
            records.append(rec)
    if not records:
        raise ValueError(f"dataset manifest {path} is empty")
    return records


def load_pair(data_dir: str | Path, record: dict) -> tuple[np.ndarray, np.ndarray]:
    """(rgb H x W x 3 uint8 RGB, labels H x W uint8) of one manifest record."""
    data_dir = Path(data_dir)
    rgb_path, lab_path = data_dir / record["rgb"], data_dir / record["labels"]
    bgr = cv2.imread(str(rgb_path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise FileNotFoundError(f"dataset image {rgb_path} missing or unreadable")
    labels = cv2.imread(str(lab_path), cv2.IMREAD_UNCHANGED)
    if labels is None:
        raise FileNotFoundError(f"dataset labels {lab_path} missing or unreadable")
    if labels.shape != bgr.shape[:2]:
        raise ValueError(f"dataset pair {rgb_path.name}: labels {labels.shape} do not match image {bgr.shape[:2]}")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), labels
