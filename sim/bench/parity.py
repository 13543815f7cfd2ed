"""`python -m sim parity`: does TinyRenderer get the same science as EGL?

Renders the same poses with EGL, with TinyRenderer as it is now (textures that reproduce EGL's
filtering, see sim.world.ground) and, with --before, with TinyRenderer binding the plain LOD levels
(World(..., match_egl=False), the behaviour before the fix).  Per field and GSD level it prints:

- MAD: mean absolute difference per pixel and channel (grey levels, over the field's pixels) of
  each TinyRenderer image against EGL's, and of each image against an ideal reference: the field
  area-averaged (cv2.INTER_AREA) to exactly the capture's GSD and warped bilinearly through the
  capture's homography;
- mIoU: the shipped network's image mIoU against the warped ground truth for each renderer, the
  mean difference to EGL and the mean absolute per-image difference;
- the median capture time (render + labels) per renderer.

--mission also flies the CI mission (sim.run, adaptive, synthetic:3:16x10 with init field
synthetic:4:16x10, levels 1.0,2.0,3.0, compute time 0.05 s), as CI does and with --price-scale 0
(which descends), with each renderer and compares the decisions: the images (kind, GSD, sigma,
mIoU) and the descents.  The missions get a fresh
offline-initialisation cache per renderer variant (fields and ground textures are shared with
$UAVSIM_CACHE): that cache is keyed by the renderer's name, which does not change with the texture
method (World.render_id does).

This module may import perception (an entry point); sim.world may not.
"""
from __future__ import annotations

import math
import statistics
import time
from pathlib import Path

import cv2
import numpy as np

from sim.core.camera import CameraModel
from sim.core.field import Field
from sim.core.io import cache_dir as core_cache_dir
from sim.core.pose import Pose
from sim.core.resources import reference_fields_dir
from sim.world.field_io import resolve_field
from sim.world.render import to_cv2_inverse_map
from sim.world.world import World

LEVELS_CM = (1.0, 1.5, 2.0, 2.5, 3.0)
MISSION_ARGS = ["--strategy", "adaptive", "--field", "synthetic:3:16x10", "--init-field", "synthetic:4:16x10",
                "--gsd-levels", "1.0,2.0,3.0", "--compute-time", "0.05", "--no-progress"]
ALTITUDE_SCATTER = 0.003  # relative: flown poses reach a waypoint within 0.1 m


def default_fields() -> list[str]:
    specs = ["synthetic:201:30x20:classic", "synthetic:201:30x20"]
    potato = reference_fields_dir() / "potato-north"
    if potato.is_dir():
        specs.append(str(potato))
    return specs


def poses_for(field: Field, camera: CameraModel, gsd_m: float, n: int, rng: np.random.Generator) -> list[Pose]:
    """n poses at the GSD (altitude scattered like flown poses), footprint inside the field where it fits."""
    z0 = camera.altitude_for_gsd(gsd_m)
    fw, fh = camera.footprint(z0)
    out = []
    for _ in range(n):
        xs = (0.5 * fw, field.width_m - 0.5 * fw) if field.width_m > fw else (0.5 * field.width_m,) * 2
        ys = (0.5 * fh, field.height_m - 0.5 * fh) if field.height_m > fh else (0.5 * field.height_m,) * 2
        out.append(Pose(float(rng.uniform(*xs)), float(rng.uniform(*ys)),
                        z0 * float(1.0 + rng.uniform(-ALTITUDE_SCATTER, ALTITUDE_SCATTER)), float(rng.uniform(-math.pi, math.pi))))
    return out


def area_reference(small: np.ndarray, field: Field, image_to_field: np.ndarray, camera: CameraModel) -> np.ndarray:
    """The ideal image: `small` (the field area-averaged to the GSD) warped bilinearly."""
    to_small = np.diag([small.shape[1] / field.width_px, small.shape[0] / field.height_px, 1.0])
    return cv2.warpAffine(small, to_cv2_inverse_map(to_small @ image_to_field),
                          (camera.image_width_px, camera.image_height_px), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)


def _mad(a: np.ndarray, b: np.ndarray, mask: np.ndarray) -> float:
    return float(np.abs(a.astype(np.int16) - b.astype(np.int16))[mask].mean())


def _texture_mb(world: World) -> float:
    """Size of the textures the world's ground has loaded (their cached files; a streamed
    ground: the raw textures its render client holds now), MB."""
    g = world.ground
    if world.streamed:
        return g.held_mb
    return sum(g.cache.variant_path(t.spec, v).stat().st_size for t in g.tiles for v in t.textures) / 1e6


def gt_class_miou(conf: np.ndarray) -> float:
    """Mean IoU over the classes present in the ground truth (rows with pixels).

    The conductor's image mIoU (perception.metrics) averages over the classes present in the
    ground truth or the prediction, so one stray predicted pixel of a class the image lacks adds an
    IoU of 0 and moves the image's mIoU by 0.3; this variant keeps the class set fixed per image.
    """
    from perception.metrics import iou_per_class

    ious = iou_per_class(conf)
    present = conf.sum(axis=1) > 0
    return float(np.mean(ious[present])) if present.any() else float("nan")


def measure_field(spec: str, segmenter, *, gsd_levels_cm=LEVELS_CM, poses: int = 10, before: bool = True,
                  seed: int = 0, camera: CameraModel | None = None, ground: str = "auto") -> dict:
    """Per GSD level: MADs, mIoUs and capture times of each renderer at the same poses (see module doc)."""
    from perception.metrics import confusion_matrix, evaluate, scores_from_confusion

    camera = camera or CameraModel()
    field = resolve_field(spec)
    rng = np.random.default_rng(seed)
    worlds: dict[str, World] = {}
    try:
        worlds["egl"] = World(field, "egl", ground=ground)
        worlds["tiny"] = World(field, "tiny", ground=ground)
        if before:
            worlds["tiny_before"] = World(field, "tiny", match_egl=False, ground=ground)
        rows = []
        for level in gsd_levels_cm:
            gsd = level / 100.0
            k = gsd / field.gsd_m
            small = cv2.resize(field.rgb, (round(field.width_px / k), round(field.height_px / k)), interpolation=cv2.INTER_AREA)
            per: dict[str, list[float]] = {}
            pooled = {name: np.zeros((3, 4), np.int64) for name in worlds}
            ms: dict[str, list[float]] = {name: [] for name in worlds}
            for pose in poses_for(field, camera, gsd, poses, rng):
                caps = {}
                for name, world in worlds.items():
                    t0 = time.perf_counter()
                    caps[name] = world.capture(camera, pose)
                    ms[name].append(1000.0 * (time.perf_counter() - t0))
                labels = caps["egl"].labels
                mask = labels != 255
                if not mask.any():
                    continue
                ref = area_reference(small, field, caps["egl"].image_to_field, camera)
                preds = dict(zip(caps, segmenter.segment([c.rgb for c in caps.values()])))
                for name, cap in caps.items():
                    conf = confusion_matrix(labels, preds[name])
                    pooled[name] += conf
                    per.setdefault(f"miou_{name}", []).append(evaluate(labels, preds[name]).miou)
                    per.setdefault(f"gtmiou_{name}", []).append(gt_class_miou(conf))
                    per.setdefault(f"mad_ref_{name}", []).append(_mad(cap.rgb, ref, mask))
                    if name != "egl":
                        per.setdefault(f"mad_egl_{name}", []).append(_mad(cap.rgb, caps["egl"].rgb, mask))
                        per.setdefault(f"agree_{name}", []).append(float((preds[name] == preds["egl"])[mask].mean()))
            row: dict = {"gsd_cm": level, "images": len(per.get("miou_egl", []))}
            for key, vals in per.items():
                row[key] = float(np.nanmean(vals))
            for name in worlds:
                row[f"pooled_{name}"] = scores_from_confusion(pooled[name]).miou
                row[f"capture_ms_{name}"] = statistics.median(ms[name])
                if name == "egl" or f"miou_{name}" not in per:
                    continue
                for metric in ("miou", "gtmiou"):
                    d = np.array(per[f"{metric}_{name}"]) - np.array(per[f"{metric}_egl"])
                    row[f"d{metric}_{name}"] = float(np.nanmean(d))
                    row[f"absd{metric}_{name}"] = float(np.nanmean(np.abs(d)))
                    row[f"maxabsd{metric}_{name}"] = float(np.nanmax(np.abs(d)))
                row[f"dpooled_{name}"] = row[f"pooled_{name}"] - row["pooled_egl"]
            rows.append(row)
        textures = {name: _texture_mb(w) for name, w in worlds.items()}
    finally:
        for w in worlds.values():
            w.close()
    return {"field": spec, "field_px": [field.width_px, field.height_px], "field_gsd_cm": 100 * field.gsd_m,
            "rows": rows, "texture_mb": textures, "ground": ground}


# ---------------------------------------------------------------- the CI mission


def _mission_cache(root: Path) -> Path:
    """A cache folder sharing $UAVSIM_CACHE's fields and ground textures, with its own init cache."""
    shared = core_cache_dir(None)
    root.mkdir(parents=True)
    for sub in ("fields", "ground"):
        (shared / sub).mkdir(parents=True, exist_ok=True)
        (root / sub).symlink_to(shared / sub, target_is_directory=True)
    return root


def compare_missions(results: dict) -> dict:
    """Decisions of each TinyRenderer mission against EGL's: images, descents, sigma and mIoU per image.
    `results`: per variant, (its MissionSummary, wall seconds)."""
    egl = results["egl"][0]
    out = {}
    for name, (res, wall) in results.items():
        imgs = res.per_image
        out[name] = {
            "images": len(imgs),
            "descents": [(d["parent_image"], round(d["gsd_cm"], 2), d["images"]) for d in res.descents],
            "mission_s": res.time_s.total,
            "map_miou": res.miou,
            "mean_image_miou": float(np.nanmean([r["miou"] for r in imgs])),
            "wall_s": wall,
            "capture_wall_s": res.wall_per_stage_s.get("capture"),
            "init_miou_per_level": (res.init_field or {}).get("mean_miou_per_level", {}),
        }
        if name != "egl":
            same_path = [(r["kind"], round(r["gsd_cm"], 1)) for r in imgs] == [(r["kind"], round(r["gsd_cm"], 1))
                                                                                for r in egl.per_image]
            out[name]["same_decisions"] = same_path and out[name]["descents"] == out["egl"]["descents"]
            n = min(len(imgs), len(egl.per_image))
            ds = [abs(imgs[i]["sigma"] - egl.per_image[i]["sigma"]) for i in range(n)]
            dm = [abs(imgs[i]["miou"] - egl.per_image[i]["miou"]) for i in range(n)]
            out[name]["max_abs_dsigma"] = max(ds, default=float("nan"))
            out[name]["max_abs_dmiou"] = max(dm, default=float("nan"))
            out[name]["mean_abs_dmiou"] = float(np.mean(dm)) if dm else float("nan")
    return out
