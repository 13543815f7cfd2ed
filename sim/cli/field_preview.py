"""Dev tool: the procedural field beside real ones at one scale, as a PNG to judge by eye.

    python -m sim field-preview --out /tmp/compare.png [--field synthetic:0] [--real DIR ...]
    python -m sim field-preview --farm synthetic:7:300x300:farm --out /tmp/farm.png [--real DIR]

Top: whole-field overviews at one scale (default 10 cm/px), the image above a class map (the
project's label colours: brown soil, green crop, red weed, grey no data; crop and weed shares
of each overview pixel are shown x4 so that sparse plants stay visible).  Bottom: a close-up of
each field at the procedural field's GSD (real fields resampled to it), the image above its
pixel labels; the window is the fully labelled one with the most of both crop and weed.

Real fields default to weedmap-003 (a CIR composite: near infrared shows as red, so compare the
label maps and the textures' structure, not the colours) and potato-north (RGB) from
the reference fields folder ($UAVSIM_FIELDS or ../shared/fields); missing ones are skipped.

With --farm, two figures instead: the farm field beside the first real field at one scale (its
overview from the painted tiles when all are painted, else from the layout without painting),
axes in metres and 50 m scale bars; and OUT-zoom.png, a 6 m x 4 m window of each at 1 cm/px
with its labels (the farm's window is the one with the most crop and weed; only the tiles under
it are painted).  Nothing depends on this tool.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np

from sim.core.classes import CROP, IGNORE, LABEL_COLOURS, SOIL, WEED, colourise
from sim.core.field import Field
from sim.core.resources import reference_fields_dir

DEFAULT_REAL = ("weedmap-003", "potato-north")
SHARE_GAIN = 4.0
_PAD = 8
_TITLE_H = 22


def _crop_m(field: Field, x0_m: float, y0_m: float, w_m: float, h_m: float, gsd_m: float) -> tuple[np.ndarray, np.ndarray]:
    """RGB and label crop of [x0, x0 + w] x [y0, y0 + h] metres from the field's top-left, at gsd_m."""
    g = field.gsd_m
    c0, r0 = int(x0_m / g), int(y0_m / g)
    c1, r1 = min(field.width_px, c0 + int(round(w_m / g))), min(field.height_px, r0 + int(round(h_m / g)))
    out = (max(1, int(round((c1 - c0) * g / gsd_m))), max(1, int(round((r1 - r0) * g / gsd_m))))
    interp = cv2.INTER_AREA if g < gsd_m else cv2.INTER_LINEAR
    rgb = cv2.resize(field.rgb[r0:r1, c0:c1], out, interpolation=interp)
    lab = cv2.resize(field.labels[r0:r1, c0:c1], out, interpolation=cv2.INTER_NEAREST)
    return rgb, lab


def class_shares(labels: np.ndarray, block_px: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(crop, weed, no-data) shares per block of ~block_px x block_px pixels (float32 rasters)."""
    h, w = labels.shape
    out = (max(1, int(round(w / block_px))), max(1, int(round(h / block_px))))
    shares = []
    for cls in (CROP, WEED, IGNORE):
        m = (labels == cls).astype(np.float32)
        shares.append(cv2.resize(m, out, interpolation=cv2.INTER_AREA))
    return tuple(shares)


def share_map(crop: np.ndarray, weed: np.ndarray, ignore: np.ndarray, gain: float = SHARE_GAIN) -> np.ndarray:
    """RGB class map of shares: soil colour blended towards crop and weed by gain x share."""
    soil, c_col, w_col = (LABEL_COLOURS[k].astype(np.float32) for k in (SOIL, CROP, WEED))
    tc = np.clip(gain * crop, 0.0, 1.0)[..., None]
    tw = np.clip(gain * weed, 0.0, 1.0)[..., None]
    img = soil + (c_col - soil) * tc
    img = img + (w_col - img) * tw
    img[ignore > 0.5] = LABEL_COLOURS[IGNORE]
    return np.clip(img, 0, 255).astype(np.uint8)


def _title(panel: np.ndarray, text: str, width: int | None = None) -> np.ndarray:
    w = max(panel.shape[1], width or 0)
    bar = np.full((_TITLE_H, w, 3), 255, np.uint8)
    cv2.putText(bar, text, (2, _TITLE_H - 7), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    body = np.pad(panel, ((0, 0), (0, w - panel.shape[1]), (0, 0)), constant_values=255)
    return np.vstack([bar, body])


def _hstack(panels: list[np.ndarray]) -> np.ndarray:
    hmax = max(p.shape[0] for p in panels)
    return np.hstack([np.pad(p, ((0, hmax - p.shape[0]), (0, _PAD), (0, 0)), constant_values=255) for p in panels])


def _vstack(rows: list[np.ndarray]) -> np.ndarray:
    wmax = max(r.shape[1] for r in rows)
    return np.vstack([np.pad(r, ((0, _PAD), (0, wmax - r.shape[1]), (0, 0)), constant_values=255) for r in rows])


def _describe(field: Field) -> str:
    counts = np.bincount(field.labels.reshape(-1), minlength=256)
    n = max(1, int(counts[SOIL] + counts[CROP] + counts[WEED]))
    bands = "" if tuple(getattr(field, "bands", ("red", "green", "blue"))) == ("red", "green", "blue") else " CIR"
    return (f"{field.name}{bands}  {field.width_m:.0f}x{field.height_m:.0f} m  "
            f"soil/crop/weed {100 * counts[SOIL] / n:.1f}/{100 * counts[CROP] / n:.1f}/{100 * counts[WEED] / n:.1f} %")


def overview_panel(field: Field, m_per_px: float) -> np.ndarray:
    """The whole field at m_per_px: image above its class-share map, with a title."""
    block = m_per_px / field.gsd_m
    out = (max(1, int(round(field.width_px / block))), max(1, int(round(field.height_px / block))))
    rgb = cv2.resize(field.rgb, out, interpolation=cv2.INTER_AREA)
    crop, weed, ignore = class_shares(field.labels, block)
    crop, weed, ignore = (cv2.resize(a, out, interpolation=cv2.INTER_NEAREST) for a in (crop, weed, ignore))
    return _title(np.vstack([rgb, share_map(crop, weed, ignore)]), _describe(field), 330)


def closeup_window(field: Field, w_m: float, h_m: float, step_m: float = 0.5) -> tuple[float, float]:
    """Top-left (x0, y0) metres of the w_m x h_m window, fully labelled, with the most min(crop, weed) share."""
    step = step_m / field.gsd_m
    crop, weed, ignore = class_shares(field.labels, step)
    kw, kh = max(1, int(round(w_m / step_m))), max(1, int(round(h_m / step_m)))
    if crop.shape[0] < kh or crop.shape[1] < kw:
        return 0.0, 0.0

    def box(a: np.ndarray) -> np.ndarray:
        c = np.pad(a.astype(np.float64).cumsum(0).cumsum(1), ((1, 0), (1, 0)))
        return (c[kh:, kw:] - c[:-kh, kw:] - c[kh:, :-kw] + c[:-kh, :-kw]) / (kw * kh)

    score = np.minimum(box(crop), box(weed))
    score[box(ignore) > 0.01] = -1.0
    iy, ix = np.unravel_index(int(np.argmax(score)), score.shape)
    return float(ix * step_m), float(iy * step_m)


def closeup_panel(field: Field, w_m: float, h_m: float, gsd_m: float, title: str = "") -> np.ndarray:
    x0, y0 = closeup_window(field, w_m, h_m)
    rgb, lab = _crop_m(field, x0, y0, w_m, h_m, gsd_m)
    return _title(np.vstack([rgb, colourise(lab)]), f"{title or field.name} close-up {w_m:g}x{h_m:g} m at ({x0:.1f}, {y0:.1f}) m")


def preview_image(synth: Field, real: list[Field], m_per_px: float = 0.1,
                  closeup_m: tuple[float, float] = (3.0, 1.5)) -> np.ndarray:
    """RGB mosaic: overviews of every field (real ones first) at m_per_px, then close-ups at synth's GSD."""
    fields = list(real) + [synth]
    over = _hstack([overview_panel(f, m_per_px) for f in fields])
    close = _hstack([closeup_panel(f, closeup_m[0], closeup_m[1], synth.gsd_m) for f in fields])
    head = _title(np.zeros((0, over.shape[1], 3), np.uint8),
                  f"overview {100 * m_per_px:g} cm/px (class map: crop and weed shares x{SHARE_GAIN:g});"
                  f" close-ups {1000 * synth.gsd_m:g} mm/px")
    return _vstack([head, over, close])


def compare_image(real: Field | None, synth: Field, w_m: float = 6.0, h_m: float = 3.0) -> np.ndarray:
    """RGB mosaic: rows of (real | synthetic) crops with their labels below (a fixed window)."""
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
        panels.append(_hstack(row))
    return _vstack(panels)


# --------------------------------------------------------------------------------------------
# a farm field beside a real one


def _legend_handles():
    from matplotlib.patches import Patch

    return [Patch(color=LABEL_COLOURS[k] / 255.0, label=name) for k, name in ((SOIL, "soil"), (CROP, "crop"), (WEED, "weed"),
                                                                               (IGNORE, "no data"))]


def _scale_bar(ax, length_m: float, label: str | None = None) -> None:
    from mpl_toolkits.axes_grid1.anchored_artists import AnchoredSizeBar

    bar = AnchoredSizeBar(ax.transData, length_m, label or f"{length_m:g} m", "lower left", pad=0.4, sep=3, frameon=True,
                          size_vertical=length_m / 40, color="black", fontproperties={"size": 8})
    bar.patch.set_alpha(0.75)
    ax.add_artist(bar)


def _field_overview(field: Field, m_per_px: float) -> tuple[np.ndarray, np.ndarray]:
    """(rgb, class map) of a whole-array field at m_per_px (as overview_panel, without the title)."""
    block = m_per_px / field.gsd_m
    out = (max(1, int(round(field.width_px / block))), max(1, int(round(field.height_px / block))))
    rgb = cv2.resize(field.rgb, out, interpolation=cv2.INTER_AREA)
    crop, weed, ignore = (cv2.resize(a, out, interpolation=cv2.INTER_NEAREST) for a in class_shares(field.labels, block))
    return rgb, share_map(crop, weed, ignore)


def _farm_window(farm, w_m: float, h_m: float, step_m: float = 0.5) -> tuple[int, int]:
    """Top-left pixel (row, col) of the w_m x h_m farm window inside the boundary, between the
    headlands where possible, with the most min(crop, weed / 2) cover, found on the farm's 0.5 m
    overview from its layout (nothing is painted)."""
    _, sh = farm.overview(step_m, source="model")
    crop, weed, nodata = sh[..., 1], sh[..., 2], sh[..., 3]
    kw, kh = max(1, int(round(w_m / step_m))), max(1, int(round(h_m / step_m)))

    def box(a: np.ndarray) -> np.ndarray:
        c = np.pad(a.astype(np.float64).cumsum(0).cumsum(1), ((1, 0), (1, 0)))
        return (c[kh:, kw:] - c[:-kh, kw:] - c[kh:, :-kw] + c[:-kh, :-kw]) / (kw * kh)

    score = np.minimum(box(crop), 0.5 * box(weed))
    score[box(nodata) > 0.0] = -1.0
    lay = farm.layout  # prefer windows between the headlands (the rows a mission mostly sees)
    v = (np.arange(score.shape[0]) + 0.5 * kh) * step_m / farm.gsd_m
    u = (np.arange(score.shape[1]) + 0.5 * kw) * step_m / farm.gsd_m
    uu, vv = np.meshgrid(u, v)
    score[~lay.zone_ok(0, np.zeros(uu.shape, int), uu, vv)] -= 0.5
    iy, ix = np.unravel_index(int(np.argmax(score)), score.shape)
    return int(round(iy * step_m / farm.gsd_m)), int(round(ix * step_m / farm.gsd_m))


def farm_figures(farm, real: Field | None, out_overview: Path, out_zoom: Path, m_per_px: float = 0.2,
                 zoom_m: tuple[float, float] = (6.0, 4.0)) -> tuple[Path, Path]:
    """Two PNGs: the farm field beside `real` at one scale (image above class map, axes in metres,
    a 50 m scale bar on each), and a zoom at 1 cm/px of each (image above labels, 1 m bar)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sim.core.io import atomic_path

    src = "painted tiles" if (farm.is_generated and m_per_px >= 0.16) else "the layout's expected look (nothing painted)"
    f_rgb, f_sh = farm.overview(m_per_px)
    f_map = share_map(f_sh[..., 1], f_sh[..., 2], f_sh[..., 3])
    cols = [(farm.name, farm.width_m, farm.height_m, f_rgb, f_map,
             (f"{farm.width_m:.0f} x {farm.height_m:.0f} m raster, {_polygon_ha(farm.boundary_m):.2f} ha inside the boundary\n"
              f"overview from {src}"))]
    if real is not None:
        r_rgb, r_map = _field_overview(real, m_per_px)
        valid = real.labels != IGNORE
        cir = " (CIR: near infrared shown red)" if tuple(real.bands)[:1] == ("nir",) else ""
        cols.append((real.name, real.width_m, real.height_m, r_rgb, r_map,
                     f"{real.width_m:.0f} x {real.height_m:.0f} m raster, {valid.sum() * real.gsd_m ** 2 / 1e4:.2f} ha labelled{cir}"))
    # one canvas at one scale (pixel for pixel): the farm's image and class map side by side, the
    # real field's image above its class map to the right; shown in metres
    gap = int(round(8.0 / m_per_px))  # 8 m between panels
    boxes = []  # (title, x0 px, y0 px from the top, image)
    fw_px = f_rgb.shape[1]
    boxes += [(cols[0][0] + ": image", 0, 0, f_rgb), (cols[0][0] + f": class map (crop and weed shares x{SHARE_GAIN:g})", fw_px + gap, 0, f_map)]
    x_real = 2 * (fw_px + gap)
    if len(cols) > 1:
        r_rgb, r_map = cols[1][3], cols[1][4]
        vgap = int(round(16.0 / m_per_px))  # room for the image's scale bar and the map's title
        boxes += [(cols[1][0] + ": image", x_real, 0, r_rgb), (cols[1][0] + ": class map", x_real, r_rgb.shape[0] + vgap, r_map)]
    H = max(b[2] + b[3].shape[0] for b in boxes)
    W = max(b[1] + b[3].shape[1] for b in boxes)
    canvas = np.full((H, W, 3), 255, np.uint8)
    for _, x, y, img in boxes:
        canvas[y: y + img.shape[0], x: x + img.shape[1]] = img
    fig_w = 17.0
    fig = plt.figure(figsize=(fig_w, fig_w * H / W + 2.6), layout="constrained")
    ax = fig.add_subplot(1, 1, 1)
    ax.imshow(canvas, extent=(0, W * m_per_px, 0, H * m_per_px), interpolation="antialiased")
    ax.set_axis_off()
    Hm = H * m_per_px
    for title, x, y, img in boxes:
        x0_m, top_m = x * m_per_px, Hm - y * m_per_px
        w_m, h_m = img.shape[1] * m_per_px, img.shape[0] * m_per_px
        ax.text(x0_m, top_m + 1.5, title, fontsize=10, va="bottom", ha="left")
        bar = 50.0 if w_m >= 100 else 20.0
        y_bar = top_m - h_m - 4.0
        ax.plot([x0_m, x0_m + bar], [y_bar, y_bar], color="k", lw=3, solid_capstyle="butt")
        ax.text(x0_m + bar / 2, y_bar - 1.5, f"{bar:g} m", fontsize=9, ha="center", va="top")
    notes = [f"{cols[0][0]}: {cols[0][5]}".replace("\n", "; ")] + ([f"{cols[1][0]}: {cols[1][5]}"] if len(cols) > 1 else [])
    ax.set_ylim(-12.0, Hm + 10.0)
    fig.legend(handles=_legend_handles(), loc="outside lower center", ncol=4, fontsize=10)
    fig.suptitle(f"Farm field beside a WeedMap field at one scale ({100 * m_per_px:g} cm per image pixel, north up)\n"
                 + "\n".join(notes), fontsize=11)
    with atomic_path(out_overview) as tmp:
        fig.savefig(tmp, format="png", dpi=100)
    plt.close(fig)

    # zoom at 1 cm/px
    zw, zh = zoom_m
    r0, c0 = _farm_window(farm, zw, zh)
    rows = int(round(zh / farm.gsd_m))
    colsn = int(round(zw / farm.gsd_m))
    z_rgb, z_lab = farm.pixels(r0, r0 + rows, c0, c0 + colsn)
    x0, y0 = farm.pixel_to_world(c0, r0 + rows)
    zooms = [(farm.name, f"window from x {x0:.1f} m, y {y0:.1f} m (most crop and weed)", z_rgb, z_lab)]
    if real is not None:
        wx, wy = closeup_window(real, zw, zh)
        rr, rl = _crop_m(real, wx, wy, zw, zh, 0.01)
        cir = ", CIR: near infrared shown red" if tuple(real.bands)[:1] == ("nir",) else ""
        zooms.append((real.name, f"window from x {wx:.1f} m, y {real.height_m - wy - zh:.1f} m (most crop and weed{cir})", rr, rl))
    fig = plt.figure(figsize=(3.0 + len(zooms) * zw * 100 / 110.0, 2.4 + 2 * zh * 100 / 110.0), layout="constrained")
    gs = fig.add_gridspec(2, len(zooms))
    for j, (name, note, rgb, lab) in enumerate(zooms):
        for i, img in enumerate((rgb, colourise(lab))):
            ax = fig.add_subplot(gs[i, j])
            ax.imshow(img, extent=(0, img.shape[1] / 100.0, 0, img.shape[0] / 100.0), interpolation="nearest")
            ax.set_xlabel("m (from the window's west edge)", fontsize=9)
            ax.set_ylabel("m (from its south edge)", fontsize=9)
            ax.tick_params(labelsize=8)
            _scale_bar(ax, 1.0)
            ax.set_title(f"{name}: image\n{note}" if i == 0 else f"{name}: labels", fontsize=9)
    fig.legend(handles=_legend_handles(), loc="outside lower center", ncol=4, fontsize=9)
    fig.suptitle(f"Zoom: {zw:g} m x {zh:g} m at 1 cm/px (one image pixel = one field pixel); scale bars 1 m", fontsize=11)
    with atomic_path(out_zoom) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)
    return out_overview, out_zoom


def _polygon_ha(p: np.ndarray) -> float:
    x, y = p[:, 0], p[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))) / 1e4


def _size(text: str) -> tuple[float, float]:
    try:
        w, h = (float(s) for s in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WxH in metres, e.g. 3x1.5, got {text!r}") from None
    if not (w > 0 and h > 0):
        raise argparse.ArgumentTypeError(f"sizes must be > 0, got {text!r}")
    return w, h


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("/tmp/compare.png"))
    p.add_argument("--field", default=None, help="procedural (or any) field spec (default: the default field, synthetic:0)")
    p.add_argument("--seed", type=int, default=None, help="shorthand for --field synthetic:SEED")
    p.add_argument("--real", type=Path, nargs="*", default=None,
                   help=f"real field folders (default: {', '.join(DEFAULT_REAL)} in {reference_fields_dir()}; "
                        "missing ones are skipped)")
    p.add_argument("--scale", type=float, default=0.1, help="overview scale, metres per pixel (default 0.1)")
    p.add_argument("--closeup", type=_size, default=(3.0, 1.5), help="close-up window WxH in metres (default 3x1.5)")
    p.add_argument("--farm", default=None, metavar="SPEC",
                   help="a farm field spec (e.g. synthetic:7:300x300:farm): write OUT (the farm beside the first real field "
                        "at one scale, --scale default 0.2 m/px) and OUT-zoom.png (6 x 4 m at 1 cm/px beside a real crop)")
    args = p.parse_args(argv)
    from sim.world.field_io import DEFAULT_FIELD_SPEC, load_field_folder, resolve_farm_field, resolve_field

    if args.farm is not None:
        try:
            farm = resolve_farm_field(args.farm)
        except (OSError, ValueError) as exc:
            p.error(f"argument --farm: {exc}")
        folders = args.real if args.real is not None else [reference_fields_dir() / DEFAULT_REAL[0]]
        real = next((load_field_folder(f) for f in folders if (f / "field.json").is_file()), None)
        if real is None:
            print(f"no real field in {', '.join(map(str, folders))}: the farm alone")
        scale = args.scale if "--scale" in (argv or sys.argv) else 0.2
        zoom = args.out.with_name(args.out.stem + "-zoom" + args.out.suffix)
        farm_figures(farm, real, args.out, zoom, scale)
        print(f"wrote {args.out} and {zoom}")
        return

    spec = args.field or (f"synthetic:{args.seed}" if args.seed is not None else DEFAULT_FIELD_SPEC)
    synth = resolve_field(spec)
    folders = args.real if args.real is not None else [reference_fields_dir() / n for n in DEFAULT_REAL]
    real = []
    for folder in folders:
        if (folder / "field.json").is_file():
            real.append(load_field_folder(folder))
        else:
            print(f"skipping {folder}: not a field folder")
    cv2.imwrite(str(args.out), preview_image(synth, real, args.scale, args.closeup)[:, :, ::-1])
    print(f"{_describe(synth)}; beside {', '.join(f.name for f in real) or 'no real field'}")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
