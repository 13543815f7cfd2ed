"""Dev tool: a side-by-side PNG of a real field and a procedural one at the same scale.

    python -m sim.field_preview --out /tmp/compare.png [--seed 0] [--real ../shared/fields/potato-north]

Top: a real-field crop resampled to the procedural GSD beside a procedural crop of the same
metres; bottom: the same at a closer zoom, with the label maps under each (the project's label colours: brown soil, green crop,
red weed).  For judging the looks by eye; nothing depends on it.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

from sim.core.classes import colourise
from sim.core.field import Field
from sim.world.procedural import class_fractions, generate_field



def _crop_m(field: Field, x0_m: float, y0_m: float, w_m: float, h_m: float, gsd_m: float) -> tuple[np.ndarray, np.ndarray]:
    """RGB and label crop of [x0, x0 + w] x [y0, y0 + h] metres from the field's top-left, at gsd_m."""
    g = field.gsd_m
    c0, r0 = int(x0_m / g), int(y0_m / g)
    c1, r1 = min(field.width_px, c0 + int(w_m / g)), min(field.height_px, r0 + int(h_m / g))
    out = (int(round((c1 - c0) * g / gsd_m)), int(round((r1 - r0) * g / gsd_m)))
    interp = cv2.INTER_AREA if g < gsd_m else cv2.INTER_LINEAR
    rgb = cv2.resize(field.rgb[r0:r1, c0:c1], out, interpolation=interp)
    lab = cv2.resize(field.labels[r0:r1, c0:c1], out, interpolation=cv2.INTER_NEAREST)
    return rgb, lab


def compare_image(real: Field | None, synth: Field, w_m: float = 6.0, h_m: float = 3.0) -> np.ndarray:
    """RGB mosaic: rows of (real | synthetic) crops with their labels below."""
    g = synth.gsd_m
    panels = []
    for scale, (xs, ys) in ((1.0, (0.25, 0.3)), (0.4, (0.5, 0.5))):
        cw, ch = w_m * scale, h_m * scale
        row = []
        for f in ([real] if real is not None else []) + [synth]:
            x0 = max(0.0, min(f.width_m - cw, xs * (f.width_m - cw)))
            y0 = max(0.0, min(f.height_m - ch, ys * (f.height_m - ch)))
            rgb, lab = _crop_m(f, x0, y0, cw, ch, g)
            if scale < 1.0:  # show the close-up magnified so single leaves are visible
                rgb = cv2.resize(rgb, None, fx=1 / scale, fy=1 / scale, interpolation=cv2.INTER_NEAREST)
                lab = cv2.resize(lab, None, fx=1 / scale, fy=1 / scale, interpolation=cv2.INTER_NEAREST)
            row.append(np.vstack([rgb, colourise(lab)]))
        hmax = max(p.shape[0] for p in row)
        row = [np.pad(p, ((0, hmax - p.shape[0]), (0, 8), (0, 0)), constant_values=255) for p in row]
        panels.append(np.hstack(row))
    wmax = max(p.shape[1] for p in panels)
    panels = [np.pad(p, ((0, 8), (0, wmax - p.shape[1]), (0, 0)), constant_values=255) for p in panels]
    return np.vstack(panels)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("/tmp/compare.png"))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--size", default="12x8", help="procedural field size WxH in metres")
    p.add_argument("--real", type=Path, default=Path(__file__).resolve().parents[2] / "shared/fields/potato-north")
    args = p.parse_args(argv)
    from sim.world.field_io import load_field_folder

    real = load_field_folder(args.real) if (args.real / "field.json").is_file() else None
    w_m, h_m = (float(s) for s in args.size.lower().split("x"))
    synth = generate_field(args.seed, w_m, h_m)
    print({k: round(v, 4) for k, v in class_fractions(synth.labels).items()})
    cv2.imwrite(str(args.out), compare_image(real, synth)[:, :, ::-1])
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
