"""The network's precision on this machine: measured once, cached, overridable.

Why measured: oneDNN reports bf16 support also on CPUs that only emulate it with AVX-512 (e.g.
Skylake-SP: no AVX512-BF16, no AMX), where bf16 ran 4x slower than fp32 with the same labels. A
flag cannot tell the two apart; a clock can.

Order, first that applies:
1. an explicit precision (fp32 / bf16, e.g. `--precision`);
2. $UAVSIM_PRECISION (auto, fp32 or bf16);
3. fp32 when it is the only candidate (no bf16 in oneDNN or on the GPU at all);
4. the cached measurement for this machine (cache folder, precision/<key>.json), keyed by CPU
   model and flags, device, torch version, weights digest, input shape and thread count;
5. a new measurement on the real input shape with the real traced graph, written to that cache
   when every candidate was measured (on a machine too busy to finish, the next run measures
   again).
The winner's graph is kept, so the warm-up pays nothing more for it; the measuring costs the
timed runs and the other candidates' graphs. That is budgeted: 3 s from fp32's graph being
built (fp32 always, the others while the budget lasts), and a candidate REJECT_RATIO times
slower than fp32 in a probe of the first layers is dropped before anything of it is built.

The measurement keeps the fastest candidate whose labels agree with fp32's on >= 99 % of the
pixels of a field-like image (the rule of tests/test_erfnet.py); a lower precision must also be
at least MIN_GAIN faster, so that timing noise does not trade labels for nothing.
"""
from __future__ import annotations

import datetime as _dt
import hashlib
import math
import os
import time
import warnings
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from sim.core.io import cache_dir, content_key, read_json_object, write_json_atomic
from sim.core.machine import cpu_flags, cpu_model, read_cpuinfo

PRECISION_ENV = "UAVSIM_PRECISION"
"""Environment variable that sets the precision where no explicit (non-auto) one is given."""
PRECISIONS = ("auto", "bf16", "fp32")
MIN_AGREEMENT = 0.99
"""Share of pixels whose labels must equal fp32's."""
MIN_GAIN = 0.05
"""A lower precision must be at least this much faster than fp32 to be chosen."""
MEASURE_BUDGET_S = 3.0
"""Timed runs stop, and later candidates are not started, once this much has passed since fp32's
graph was built."""
REJECT_RATIO = 2.0
"""A candidate this many times slower than fp32 in the probe (the network's first layers, eager,
at the real shape) or in its first (tracing) run is dropped without building its graph: emulated
bf16 is 4x slower, native bf16 faster, so 2 separates them and keeps an emulating CPU's
measurement short."""
TIMED_RUNS = 3
CACHE_FOLDER = "precision"
CACHE_VERSION = 1

Timer = Callable[[], float]


@dataclass(frozen=True)
class Choice:
    """The precision to use and why (the reason goes into results.json and the bench)."""

    precision: str
    reason: str
    source: str  # "argument", "env", "only candidate", "measured" or "cached"
    timings_ms: dict = field(default_factory=dict)
    agreement: dict = field(default_factory=dict)
    measure_s: float = 0.0  # the whole measurement (0 where none was made)
    overhead_s: float = 0.0  # of that, beyond the winner's graph, which the warm-up builds anyway


# ---------------------------------------------------------------------------------- machine


def weights_digest(weights_path: Path | None, state: dict | None) -> str:
    """SHA-256 of the weights file, else of the in-memory network's tensors."""
    if weights_path is not None:
        from sim.core.io import file_digest

        return file_digest(weights_path)
    h = hashlib.sha256()
    for name, tensor in (state or {}).items():
        h.update(name.encode())
        h.update(tensor.detach().cpu().float().contiguous().numpy().tobytes())
    return h.hexdigest()


def machine_key(*, device: str, device_name: str, weights: str, shape: tuple[int, ...], threads: int,
                jit: bool, onednn_fusion: bool, info: dict[str, str] | None = None) -> dict:
    """Everything a measured choice depends on."""
    import torch

    info = read_cpuinfo() if info is None else info
    return {"version": CACHE_VERSION, "cpu_model": cpu_model(info), "cpu_flags": cpu_flags(info),
            "device": device, "device_name": device_name, "torch": torch.__version__, "weights": weights,
            "shape": [int(s) for s in shape], "threads": int(threads), "jit": bool(jit),
            "onednn_fusion": bool(onednn_fusion)}


# ---------------------------------------------------------------------------------- choice


def check_precision(value: str, where: str) -> str:
    if value not in PRECISIONS:
        raise ValueError(f"{where}: expected one of {', '.join(PRECISIONS)}, got {value!r}")
    return value


def env_precision(environ: dict | None = None) -> str | None:
    """$UAVSIM_PRECISION, checked (None where unset or empty)."""
    env = (os.environ if environ is None else environ).get(PRECISION_ENV, "").strip()
    return check_precision(env, f"${PRECISION_ENV}") if env else None


def preselect(requested: str, candidates: Iterable[str], forced_by: str = "the precision argument",
              environ: dict | None = None) -> Choice | None:
    """The choice where no measurement is needed (steps 1-3 of the module docstring), else None."""
    check_precision(requested, "precision")
    candidates = tuple(candidates)
    if requested != "auto":
        return Choice(requested, f"forced by {forced_by}", "argument")
    env = env_precision(environ)
    if env is not None and env != "auto":
        return Choice(env, f"forced by ${PRECISION_ENV}={env}", "env")
    if candidates == ("fp32",):
        return Choice("fp32", "fp32 only: no bf16 on this device", "only candidate")
    return None


def choose(timings_ms: dict[str, float], agreement: dict[str, float], rejected: dict[str, str] | None = None,
           min_agreement: float = MIN_AGREEMENT, min_gain: float = MIN_GAIN) -> tuple[str, str]:
    """Measured timings (ms per image) and label agreement with fp32 -> (precision, reason).

    fp32 is the reference and always eligible; another candidate needs agreement >= min_agreement
    and a time at most (1 - min_gain) x fp32's. The fastest eligible one wins."""
    if "fp32" not in timings_ms:
        raise ValueError("choose: fp32 must be timed (it is the reference)")
    limit = timings_ms["fp32"] * (1.0 - min_gain)
    notes = []
    eligible = {"fp32": timings_ms["fp32"]}
    for p, t in timings_ms.items():
        if p == "fp32":
            continue
        a = agreement.get(p)
        if a is None or a < min_agreement:
            notes.append(f"{p} labels agree with fp32 on {100 * (a or 0):.1f} % < {100 * min_agreement:.0f} %")
        elif t > limit:
            notes.append(f"{p} not {100 * min_gain:.0f} % faster")
        else:
            eligible[p] = t
    best = min(eligible, key=lambda p: (eligible[p], p != "fp32"))
    reason = "measured: " + " vs ".join(f"{p} {t:.0f} ms" for p, t in timings_ms.items())
    notes += [f"{p} {why}" for p, why in (rejected or {}).items()]
    return best, reason + ("; " + "; ".join(notes) if notes else "")


# ---------------------------------------------------------------------------------- measurement


def field_like_image(height: int, width: int, seed: int = 0) -> np.ndarray:
    """A smooth, field-like RGB image: brownish soil with green blobs and sensor noise (the labels
    of random noise are near ties everywhere, which says nothing about a field's)."""
    rng = np.random.default_rng(seed)
    img = np.zeros((height, width, 3), np.float64)
    img[:] = (120, 95, 70)
    yy, xx = np.mgrid[:height, :width]
    scale = max(1.0, min(height, width) / 64.0)
    n = max(12, int(12 * height * width / (64 * 96) / scale ** 2))
    for cx, cy, r in rng.uniform((0, 0, 3 * scale), (width, height, 10 * scale), size=(n, 3)):
        img[(xx - cx) ** 2 + (yy - cy) ** 2 < r * r] = (60, 130, 50)
    return np.clip(img + rng.normal(0, 6, img.shape), 0, 255).astype(np.uint8)


@dataclass
class Measurement:
    timings_ms: dict[str, float]
    agreement: dict[str, float]
    rejected: dict[str, str]
    measure_s: float  # the whole measurement
    graphs: dict  # precision -> the built graph (the winner's is kept by the Segmenter)
    build_s: dict  # precision -> seconds to build its graph (trace, freeze, first two runs)
    complete: bool = True  # False where the budget ran out before a candidate: not worth caching

    def overhead_s(self, winner: str) -> float:
        """What the measuring cost beyond the winner's graph, which the warm-up builds anyway."""
        return max(0.0, self.measure_s - self.build_s.get(winner, 0.0))


def measure(trace: Callable[[str], object], finish: Callable[[str, object], object],
            run: Callable[[object], np.ndarray], candidates: Iterable[str],
            timer: Timer = time.perf_counter, budget_s: float = MEASURE_BUDGET_S,
            probe: Callable[[str], None] | None = None) -> Measurement:
    """Time each candidate (fp32 first) and compare its labels with fp32's.

    trace(precision) -> the graph, traced (its first run); finish(precision, graph) -> the graph
    made ready (frozen, first optimised run); run(graph) -> labels, computed to the end (a GPU
    synchronised); probe(precision): a small part of the network at the real shape, timed before
    anything is built (a candidate REJECT_RATIO times slower there than fp32 is dropped at once).
    The budget counts from fp32's graph being built (the warm-up's cost when fp32 wins): timed
    runs stop and candidates are skipped once it has passed."""
    candidates = ["fp32"] + [p for p in candidates if p != "fp32"]
    start = timer()
    deadline = math.inf
    timings: dict[str, float] = {}
    probe_s: dict[str, float] = {}
    first_s: dict[str, float] = {}
    build_s: dict[str, float] = {}
    labels: dict[str, np.ndarray] = {}
    rejected: dict[str, str] = {}
    graphs: dict = {}
    for p in candidates:
        if p != "fp32" and timer() > deadline:
            rejected[p] = f"not measured: the {budget_s:.0f} s budget was spent"
            continue
        if probe is not None:
            t0 = timer()
            probe(p)
            probe_s[p] = timer() - t0
            if p != "fp32" and probe_s[p] > REJECT_RATIO * probe_s["fp32"]:
                rejected[p] = (f"dropped after its probe (the first layers: {1000 * probe_s[p]:.0f} ms vs "
                               f"fp32's {1000 * probe_s['fp32']:.0f} ms)")
                continue
        t0 = timer()
        graph = trace(p)
        first_s[p] = timer() - t0
        if p != "fp32" and first_s[p] > REJECT_RATIO * first_s["fp32"]:
            rejected[p] = (f"dropped after its first run ({1000 * first_s[p]:.0f} ms vs fp32's "
                           f"{1000 * first_s['fp32']:.0f} ms)")
            continue
        graph = finish(p, graph)
        run(graph)  # the profiling executor optimises on the second run
        build_s[p] = timer() - t0
        if p == "fp32":
            deadline = timer() + budget_s
        times = []
        out = None
        for _ in range(TIMED_RUNS):
            t0 = timer()
            out = run(graph)
            t1 = timer()
            times.append(t1 - t0)
            if t1 > deadline:
                break
        timings[p] = 1000.0 * min(times)  # the least disturbed run: a choice is about relative speed
        labels[p] = out
        graphs[p] = graph
    agreement = {p: float(np.mean(labels[p] == labels["fp32"])) for p in labels}
    complete = not any(why.startswith("not measured") for why in rejected.values())
    return Measurement(timings, agreement, rejected, timer() - start, graphs, build_s, complete)


# ---------------------------------------------------------------------------------- cache


def cache_path(key: dict, folder: str | Path | None = None) -> Path:
    return cache_dir(folder) / CACHE_FOLDER / f"{content_key(key)}.json"


def read_cached(key: dict, candidates: Iterable[str], folder: str | Path | None = None) -> Choice | None:
    """The cached choice for this key, or None (absent, unreadable or for another key)."""
    path = cache_path(key, folder)
    try:
        data = read_json_object(path, "precision cache entry")
    except (FileNotFoundError, ValueError):
        return None
    if data.get("key") != key or data.get("precision") not in tuple(candidates):
        return None
    date = str(data.get("measured_at", ""))[:10]
    return Choice(data["precision"], f"cached {date}: {data.get('reason', '')}", "cached",
                  dict(data.get("timings_ms", {})), dict(data.get("agreement", {})))


def write_cached(key: dict, choice: Choice, folder: str | Path | None = None) -> Path | None:
    """Store a measured choice (atomically); None, with a warning, where the cache is not writable."""
    path = cache_path(key, folder)
    entry = {"key": key, **asdict(choice),
             "measured_at": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")}
    try:
        write_json_atomic(path, entry)
    except OSError as exc:
        warnings.warn(f"precision cache {path} not written ({exc}); the next run measures again", stacklevel=2)
        return None
    return path
