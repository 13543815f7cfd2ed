"""Generating the default procedural field cold, and loading it back from the disk cache."""
from __future__ import annotations

import tempfile
import time

from sim.world.procedural import class_fractions, load_or_generate


def bench_fields(seed: int = 0) -> dict:
    """Seconds to get the default field cold (generate it and write its cache entry, what a first run
    pays) and to load it back from that cache."""
    with tempfile.TemporaryDirectory(prefix="uavsim-bench-") as tmp:
        t0 = time.perf_counter()
        load_or_generate(seed, cache_dir=tmp)  # generates and writes the cache entry
        t_gen = time.perf_counter() - t0
        t0 = time.perf_counter()
        loaded = load_or_generate(seed, cache_dir=tmp)
        t_load = time.perf_counter() - t0
        fractions = class_fractions(loaded.labels)
    return {"field_generate_s": t_gen, "field_load_s": t_load,
            "field_crop_fraction": fractions["crop"], "field_weed_fraction": fractions["weed"]}
