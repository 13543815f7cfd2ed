"""`python -m sim parity`: does TinyRenderer get the same science as EGL? (the measurements are
sim.bench.parity's; this command prints them and, with --mission, flies the CI mission with each
renderer in a child process of its own)."""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from sim.bench.parity import LEVELS_CM, MISSION_ARGS, _mission_cache, compare_missions, default_fields, measure_field
from sim.cli.run import argument_type
from sim.mission.output_set import OutputSet


def print_field(res: dict) -> None:
    names = [n for n in ("tiny_before", "tiny") if any(f"miou_{n}" in r for r in res["rows"])]
    allr = ["egl", *names]
    print(f"\n{res['field']}  ({res['field_px'][0]} x {res['field_px'][1]} px at {res['field_gsd_cm']:.2f} cm/px); "
          f"textures loaded (MB): " + ", ".join(f"{n} {mb:.0f}" for n, mb in res["texture_mb"].items()))
    print("  images: MAD grey levels vs EGL and vs the area-averaged reference; median capture ms")
    print("  gsd  n  " + " ".join(f"{'vsEGL ' + n:>17}" for n in names) + "  " + " ".join(f"{'vsRef ' + n:>17}" for n in allr)
          + "  " + " ".join(f"{'ms ' + n:>14}" for n in allr))
    for r in res["rows"]:
        print(f"  {r['gsd_cm']:.1f} {r['images']:2d}  " + " ".join(f"{r[f'mad_egl_{n}']:17.2f}" for n in names) + "  "
              + " ".join(f"{r[f'mad_ref_{n}']:17.2f}" for n in allr) + "  " + " ".join(f"{r[f'capture_ms_{n}']:14.1f}" for n in allr))
    print("  network: image mIoU (as results.json) per renderer; minus EGL's: mean, mean|.|, max|.| per image;"
          " the same over each image's ground-truth classes; pooled mIoU difference; prediction agreement with EGL")
    print("  gsd  " + " ".join(f"{'mIoU ' + n:>16}" for n in allr) + "  "
          + "  ".join(f"{'d ' + n:>22}" for n in names) + "  " + "  ".join(f"{'dGT ' + n:>22}" for n in names)
          + "  " + " ".join(f"{'dPool ' + n:>17}" for n in names) + "  " + " ".join(f"{'agree ' + n:>17}" for n in names))
    for r in res["rows"]:
        line = f"  {r['gsd_cm']:.1f}  " + " ".join(f"{r[f'miou_{n}']:16.4f}" for n in allr) + "  "
        for metric in ("miou", "gtmiou"):
            line += "  ".join(f"{r[f'd{metric}_{n}']:+.4f} {r[f'absd{metric}_{n}']:.4f} {r[f'maxabsd{metric}_{n}']:.3f}".rjust(22)
                              for n in names) + "  "
        line += " ".join(f"{r[f'dpooled_{n}']:+17.4f}" for n in names) + "  " + " ".join(f"{r[f'agree_{n}']:17.4f}" for n in names)
        print(line)


def fly(variant: str, out: Path, cache: Path, price_scale: float = 1.0):
    """(summary, wall seconds) of the CI mission flown with `variant` (egl, tiny or tiny_before)."""
    renderer = "tiny" if variant.startswith("tiny") else "egl"
    argv = [*MISSION_ARGS, "--price-scale", repr(price_scale), "--renderer", renderer, "--out", str(out)]
    cmd = [sys.executable, "-m", "sim", "parity", "--mission-child", variant, "--", *argv]
    env = {**os.environ, "UAVSIM_CACHE": str(cache)}
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise RuntimeError(f"mission with {variant} failed ({proc.returncode}):\n{proc.stderr[-3000:]}")
    return OutputSet(out).read(), time.perf_counter() - t0


def _mission_child(variant: str, argv: list[str]) -> int:
    """Fly sim.run in this process; 'tiny_before' binds the plain LOD levels for TinyRenderer."""
    if variant == "tiny_before":
        import sim.world.world as world_mod

        original = world_mod.World.__init__

        def init(self, *a, **kw):
            kw.setdefault("match_egl", False)
            original(self, *a, **kw)

        world_mod.World.__init__ = init
    from sim.cli.run import main as run_main

    return run_main(argv)


def print_missions(cmp: dict, price_scale: float) -> None:
    print("\nCI mission: python -m sim.run " + " ".join(MISSION_ARGS) + f" --price-scale {price_scale:g} --renderer egl|tiny")
    for name, c in cmp.items():
        line = (f"{name:>11}: {c['images']} images, descents {c['descents']}, mission {c['mission_s']:.1f} s, "
                f"map mIoU {c['map_miou']:.4f}, mean image mIoU {c['mean_image_miou']:.4f}, init field mean mIoU per level "
                + " ".join(f"{k}:{v:.4f}" for k, v in c["init_miou_per_level"].items()))
        if "same_decisions" in c:
            line += (f" | same decisions as EGL: {c['same_decisions']}, per image max|dsigma| {c['max_abs_dsigma']:.4f}, "
                     f"max|dmIoU| {c['max_abs_dmiou']:.4f}, mean|dmIoU| {c['mean_abs_dmiou']:.4f}")
        print(line)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["--mission-child"]:
        sep = argv.index("--")
        return _mission_child(argv[1], argv[sep + 1:])
    ap = argparse.ArgumentParser(prog="python -m sim parity", description=__doc__.split("\n\n")[0])
    ap.add_argument("--fields", default=None, help="comma-separated field specs (default: " + ", ".join(default_fields()) + ")")
    ap.add_argument("--poses", type=int, default=10, help="poses per GSD level and field (default 10)")
    ap.add_argument("--gsd-levels", dest="gsd_levels_cm", type=argument_type("gsd_levels_cm"),
                    default=LEVELS_CM, help="GSD levels in cm/px, comma separated (default 1,1.5,2,2.5,3)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--before", action="store_true", help="also TinyRenderer with the plain LOD levels (before the fix)")
    ap.add_argument("--ground", default="auto", choices=("auto", "tiles", "stream"),
                    help="the worlds' ground: whole-field tiles, streamed windows, or auto (streamed above 100 Mpx)")
    ap.add_argument("--mission", action="store_true", help="also fly the CI mission with each renderer and compare decisions")
    ap.add_argument("--price-scales", default="1,0",
                    help="price scales of the CI missions (default 1,0: as CI, and one that descends)")
    ap.add_argument("--no-images", action="store_true", help="skip the per-image table (with --mission)")
    ap.add_argument("--json", type=Path, default=None, help="write all numbers to this file")
    args = ap.parse_args(argv)
    out: dict = {"fields": [], "mission": None}
    if not args.no_images:
        from perception.inference import Segmenter

        segmenter = Segmenter()
        segmenter.warmup()
        levels = args.gsd_levels_cm
        for spec in (args.fields.split(",") if args.fields else default_fields()):
            res = measure_field(spec, segmenter, gsd_levels_cm=levels, poses=args.poses, before=args.before, seed=args.seed,
                                ground=args.ground)
            print_field(res)
            out["fields"].append(res)
            sys.stdout.flush()
    if args.mission:
        out["mission"] = {}
        variants = ["egl", "tiny"] + (["tiny_before"] if args.before else [])
        with tempfile.TemporaryDirectory(prefix="uavsim-parity-") as tmp:
            # one init cache per variant: it is keyed by the renderer's name, which tiny and tiny_before share
            caches = {v: _mission_cache(Path(tmp) / f"cache-{v}") for v in variants}
            for ps in (float(x) for x in args.price_scales.split(",")):
                results = {v: fly(v, Path(tmp) / f"{v}-p{ps:g}", caches[v], ps) for v in variants}
                out["mission"][f"price_scale_{ps:g}"] = cmp = compare_missions(results)
                print_missions(cmp, ps)
                sys.stdout.flush()
    if args.json is not None:
        args.json.write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
