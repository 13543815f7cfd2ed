"""Farm fields (`python -m sim farm-bench`): painting a farm field cold, and reading it back from its tiles.

    python -m sim farm-bench [--field synthetic:7:300x300:farm] [--workers 2] [--cache DIR] [--keep]

Prints one line per step and, last, one JSON object: the layout's seconds, the cold painting of
every tile (wall and CPU seconds in all, per hectare of raster), the peak resident memory of
this process and of the largest painting process, the seconds to open the cached field again,
milliseconds per 4096 px tile read from the cache (memory-mapped, then every byte touched) and
per 1440 x 1080 px window (14.4 m x 10.8 m: the ground of one 3 cm/px image), and seconds for
the 16 cm/px overview from the tiles' thumbnails and from the layout alone.  Unless --cache
is given the tiles go to a temporary folder that is deleted afterwards (a 9 ha field is 3.6 GB).
"""
from __future__ import annotations

import os
import resource
import time

import numpy as np


def _rss_mb(who: int) -> float:
    return resource.getrusage(who).ru_maxrss / 1024.0


def _cpu_s() -> float:
    self_, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return self_.ru_utime + self_.ru_stime + children.ru_utime + children.ru_stime


def bench_farm(spec: str, workers: int, cache_dir: str) -> dict:
    from sim.core.machine import cpu_description
    from sim.world.field_io import resolve_farm_field

    out: dict[str, object] = {"field": spec, "workers": workers, "cpu": cpu_description(),
                              "cpu_count": os.cpu_count()}
    t0 = time.perf_counter()
    field = resolve_farm_field(spec, cache_dir=cache_dir)
    lay = field.layout
    out["layout_s"] = time.perf_counter() - t0
    ha = field.height_px * field.width_px * field.gsd_m ** 2 / 1e4
    ni, nj = field.tile_grid
    out.update(raster_ha=ha, tiles=ni * nj, tile_px=field.tile_px, boundary_ha=float(_polygon_area(field.boundary_m) / 1e4))
    print(f"{spec}: {field.width_px} x {field.height_px} px ({ha:.2f} ha of raster, {out['boundary_ha']:.2f} ha inside the "
          f"boundary), {ni * nj} tiles; layout {out['layout_s']:.2f} s", flush=True)

    def progress(done: int, total: int, elapsed: float) -> None:
        print(f"  tile {done}/{total}: {elapsed:.0f} s, ~{elapsed / done * (total - done):.0f} s left", flush=True)

    c0, t0 = _cpu_s(), time.perf_counter()
    field.generate(workers=workers, progress=progress)
    wall, cpu = time.perf_counter() - t0, _cpu_s() - c0
    out.update(generate_s=wall, generate_s_per_ha=wall / ha, generate_cpu_s=cpu, generate_cpu_s_per_ha=cpu / ha,
               peak_rss_mb_main=_rss_mb(resource.RUSAGE_SELF), peak_rss_mb_worker=_rss_mb(resource.RUSAGE_CHILDREN))
    print(f"painted in {wall:.1f} s ({wall / ha:.1f} s/ha; {cpu:.0f} CPU s, {cpu / ha:.1f} CPU s/ha); peak RSS "
          f"{out['peak_rss_mb_main']:.0f} MB here, {out['peak_rss_mb_worker']:.0f} MB in the largest painting process", flush=True)
    del field, lay

    t0 = time.perf_counter()
    again = resolve_farm_field(spec, cache_dir=cache_dir)
    ok = again.is_generated
    out["open_cached_s"] = time.perf_counter() - t0
    assert ok, "tiles missing after generate()"
    times = []
    for i, j in again.tiles.tiles():
        t0 = time.perf_counter()
        rgb, lab = again.tile(i, j)
        int(np.asarray(rgb).sum(dtype=np.uint64)) + int(np.asarray(lab).sum(dtype=np.uint64))  # touch every byte
        times.append((time.perf_counter() - t0) * 1e3 * (again.tile_px ** 2) / lab.size)
    out["tile_load_ms_per_4096"] = float(np.median(times))
    rng = np.random.default_rng(0)
    wins = []
    for _ in range(20):
        r0 = int(rng.integers(0, again.height_px - 1080))
        c0 = int(rng.integers(0, again.width_px - 1440))
        t0 = time.perf_counter()
        again.pixels(r0, r0 + 1080, c0, c0 + 1440)
        wins.append((time.perf_counter() - t0) * 1e3)
    out["window_1440x1080_ms"] = float(np.median(wins))
    t0 = time.perf_counter()
    again.overview(0.16, source="tiles")
    out["overview_tiles_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    again.overview(0.16, source="model")
    out["overview_model_s"] = time.perf_counter() - t0
    print(f"cached: opened in {out['open_cached_s']:.2f} s; {out['tile_load_ms_per_4096']:.0f} ms per 4096 px tile (median, "
          f"every byte read); {out['window_1440x1080_ms']:.0f} ms per 1440 x 1080 px window; 16 cm/px overview "
          f"{out['overview_tiles_s']:.2f} s from the tiles, {out['overview_model_s']:.2f} s from the layout alone", flush=True)
    return out


def _polygon_area(p: np.ndarray) -> float:
    x, y = p[:, 0], p[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))
