"""Inference: ERFNet weights -> H x W uint8 labels (0 soil, 1 crop, 2 weed) per RGB image.

Speed on CPU comes from these, all checked to keep the labels of the fp32 network
(>= 99 % of pixels, see tests/test_erfnet.py):
- bf16 where it is faster here: precision="auto" measures fp32 against bf16 on the first input
  shape and caches the choice per machine (perception.precision); oneDNN's own claim of bf16
  support is not enough, as CPUs without AVX512-BF16 / AMX emulate it 4x slower than fp32. The
  network is cast to bf16 as a whole, which is faster than autocast because no per-op casts remain;
- TorchScript trace + freeze per input shape (folds BatchNorm into the convolutions, fuses ReLUs);
- oneDNN Graph fusion of the traced graph (convolution + bias + ReLU + add chains run as fused
  oneDNN kernels): about 40 instead of 62 ms per image in bf16 here, 134 instead of 176 ms in
  fp32. TorchScript's switch is process-wide, so it is on only around this Segmenter's own calls;
- channels_last memory format;
- subnormal floats flushed to zero (perception.weights also zeroes subnormal weights).
device="cuda" (or "auto" where torch sees a GPU) runs the same graph on the GPU.
Input normalisation comes from the weights metadata, never from here, and so does the context
pass (perception.context_pass): given an image's GSD, weights that record one segment images
finer than its GSD a second time, shrunk, and average the two passes' class probabilities.
"""
from __future__ import annotations

import contextlib
import copy
import dataclasses
import time
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from perception import precision as _precision
from perception.context_pass import ContextPass, fuse, margin_confidence, shrink
from perception.context_pass import resolve as resolve_context_pass
from perception.erfnet import ERFNet, pad_amounts
from perception.weights import DEFAULT_NORMALISATION, DEFAULT_WEIGHTS, load_weights, validate_normalisation, weights_bands
from sim.core.field import RGB_BANDS
from sim.core.io import file_digest
from sim.core.threads import ThreadBudget

PRECISIONS = _precision.PRECISIONS
DEVICES = ("auto", "cpu", "cuda")
DTYPES = {"fp32": torch.float32, "bf16": torch.bfloat16}

# Subnormal floats flushed to zero (FTZ/DAZ) for this process. Trained weights leave some
# activations subnormal, which the CPU computes in microcode (fp32 inference took 0.30 s per image
# here instead of 0.12 s). The flag is per thread and inherited by threads when they start, so it
# is set on import, before PyTorch's thread pool exists; a process that ran parallel PyTorch work
# before importing this module keeps subnormals in its older worker threads (slower, same labels).
torch.set_flush_denormal(True)


def cpu_supports_bf16() -> bool:
    """True when oneDNN reports native bf16 support on this CPU (AVX512-BF16 or AMX-BF16)."""
    try:
        return bool(torch.backends.mkldnn.is_available() and torch.ops.mkldnn._is_mkldnn_bf16_supported())
    except (AttributeError, RuntimeError):
        return False


def resolve_precision(precision: str) -> str:
    """'auto' -> 'bf16' where oneDNN claims bf16 support, else 'fp32': the training's guess
    (bf16 autocast, perception.training.train). Inference measures instead (perception.precision)."""
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {PRECISIONS}, got {precision!r}")
    if precision == "auto":
        return "bf16" if cpu_supports_bf16() else "fp32"
    return precision


class DeviceUnavailable(ValueError):
    """device "cuda" asked for where torch sees no GPU."""


def resolve_device(device: str, cuda_available: bool | None = None) -> str:
    """'auto' -> 'cuda' where torch sees a GPU, else 'cpu'; 'cuda' without one is an error."""
    if device not in DEVICES:
        raise ValueError(f"device: expected one of {', '.join(DEVICES)}, got {device!r}")
    available = torch.cuda.is_available() if cuda_available is None else bool(cuda_available)
    if device == "cuda" and not available:
        why = "this torch is built without CUDA" if torch.version.cuda is None else "no GPU is visible"
        raise DeviceUnavailable(f"cuda asked for, but torch {torch.__version__} sees no CUDA GPU ({why}); "
                                f"use cpu or auto")
    return "cuda" if device == "cuda" or (device == "auto" and available) else "cpu"


def precision_candidates(device: str) -> tuple[str, ...]:
    """The precisions worth measuring on this device: bf16 only where it runs at all."""
    if device == "cuda":
        return ("fp32", "bf16") if torch.cuda.is_bf16_supported() else ("fp32",)
    return ("fp32", "bf16") if cpu_supports_bf16() else ("fp32",)


def onednn_fusion_available() -> bool:
    """True where this PyTorch has TorchScript's oneDNN Graph fuser."""
    return hasattr(torch.jit, "enable_onednn_fusion") and torch.backends.mkldnn.is_available()


@contextlib.contextmanager
def onednn_fusion(enabled: bool):
    """TorchScript's oneDNN Graph fuser on or off for the duration (it is a process-wide switch)."""
    if not onednn_fusion_available():
        yield
        return
    before = torch.jit.onednn_fusion_enabled()
    torch.jit.enable_onednn_fusion(enabled)
    try:
        yield
    finally:
        torch.jit.enable_onednn_fusion(before)


def normalise_batch(images: np.ndarray, mean: Sequence[float], std: Sequence[float]) -> torch.Tensor:
    """N x H x W x 3 uint8 -> N x 3 x H x W float32 (channels_last), (x/255 - mean) / std."""
    x = torch.from_numpy(np.ascontiguousarray(images)).permute(0, 3, 1, 2).float().div_(255.0)
    m = torch.tensor(mean, dtype=torch.float32).view(1, 3, 1, 1)
    s = torch.tensor(std, dtype=torch.float32).view(1, 3, 1, 1)
    return ((x - m) / s).contiguous(memory_format=torch.channels_last)


def network_input(images: np.ndarray, mean: Sequence[float], std: Sequence[float]) -> torch.Tensor:
    """N x H x W x 3 uint8 -> the network's eager input: normalised (normalise_batch) and padded to
    a multiple of 8 (reflect, or replicate for images smaller than the padding), channels_last."""
    h, w = int(images.shape[1]), int(images.shape[2])
    x = normalise_batch(images, mean, std)
    pad_h, pad_w = pad_amounts(h, w)
    if pad_h or pad_w:
        mode = "reflect" if (pad_h < h and pad_w < w) else "replicate"
        x = F.pad(x, (0, pad_w, 0, pad_h), mode=mode).contiguous(memory_format=torch.channels_last)
    return x


class _Core(nn.Module):
    """Encoder + decoder on an input already padded to a multiple of 8."""

    def __init__(self, net: ERFNet) -> None:
        super().__init__()
        self.encoder = net.encoder
        self.decoder = net.decoder

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.decoder(self.encoder(x))


class _Labeller(nn.Module):
    """uint8 images in, uint8 labels and confidences out, in one graph (what gets traced): the
    normalisation, padding, precision cast, argmax and softmax run inside it instead of as separate
    eager calls.

    The same operations in the same precisions as logits() + argmax, so the labels are the same.
    The confidence is the softmax margin between the best and the second-best class, 0..255 for
    0..1: how sure the network is of each pixel (the planner's uncertainty).
    """

    def __init__(self, core: _Core, mean: Sequence[float], std: Sequence[float], dtype: torch.dtype,
                 pad_h: int, pad_w: int) -> None:
        super().__init__()
        self.core = core
        self.register_buffer("mean", torch.tensor(mean, dtype=torch.float32).view(1, 3, 1, 1))
        self.register_buffer("std", torch.tensor(std, dtype=torch.float32).view(1, 3, 1, 1))
        self.dtype = dtype
        self.pad = (pad_h, pad_w)

    def scores(self, images: torch.Tensor) -> torch.Tensor:  # N x H x W x 3 uint8 -> N x C x H x W logits
        h, w = images.shape[1], images.shape[2]
        x = images.permute(0, 3, 1, 2).float().div(255.0)
        x = ((x - self.mean) / self.std).contiguous(memory_format=torch.channels_last)
        pad_h, pad_w = self.pad
        if pad_h or pad_w:
            mode = "reflect" if (pad_h < h and pad_w < w) else "replicate"
            x = F.pad(x, (0, pad_w, 0, pad_h), mode=mode).contiguous(memory_format=torch.channels_last)
        return self.core(x.to(self.dtype))[:, :, :h, :w]

    def forward(self, images: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:  # N x H x W x 3 uint8
        out = self.scores(images)
        labels = out.argmax(dim=1).to(torch.uint8)
        return labels, margin_confidence(out.float().softmax(dim=1), 1)


class _Probabilities(_Labeller):
    """uint8 images in, float32 class probabilities (softmax) out: the graph of the context pass,
    whose two passes are averaged before the argmax (perception.context_pass)."""

    def forward(self, images: torch.Tensor) -> torch.Tensor:  # type: ignore[override]
        return self.scores(images).float().softmax(dim=1)


def _check_image(img: Any, index: int) -> np.ndarray:
    arr = np.asarray(img)
    if arr.ndim != 3 or arr.shape[2] != 3 or arr.dtype != np.uint8:
        raise ValueError(f"image {index}: expected H x W x 3 uint8 RGB, got shape {arr.shape} dtype {arr.dtype}")
    if arr.shape[0] < 1 or arr.shape[1] < 1:
        raise ValueError(f"image {index}: empty image {arr.shape}")
    return arr


class Segmenter:
    """Segments 3-band images with ERFNet on the CPU (or a CUDA GPU).

    Segmenter(weights=None) loads DEFAULT_WEIGHTS; Segmenter(model=net, normalisation=...) wraps
    an in-memory network (e.g. a random init in tests or the net being trained). `bands` names
    the image channels the weights expect (from their metadata; red/green/blue for a model).

    precision "auto" is settled by perception.precision: at once where no measurement is needed
    (an explicit value, $UAVSIM_PRECISION, a device without bf16), else on the first input shape
    (warmup() or the first call), from the cache or a measurement (about 3 s at most beyond the
    warm-up's own graph). Until
    then `precision` reads "auto". `precision_reason` says why (results.json records it);
    `forced_by` words where an explicit precision came from. `cache_dir` holds the measured
    choices (default: sim.core.io.cache_dir()); `candidates` and `timer` replace the device's
    candidates and the measurement's clock (tests).
    """

    def __init__(
        self,
        weights: str | Path | None = None,
        *,
        model: ERFNet | None = None,
        normalisation: dict | None = None,
        bands: tuple[str, ...] = RGB_BANDS,
        threads: int | None = None,
        precision: str = "auto",
        jit: bool = True,
        onednn_fusion: bool = True,
        device: str = "cpu",
        forced_by: str = "the precision argument",
        cache_dir: str | Path | None = None,
        candidates: Sequence[str] | None = None,
        timer: Callable[[], float] = time.perf_counter,
        context_pass: str | ContextPass = "weights",
    ) -> None:
        if model is not None and weights is not None:
            raise ValueError("give either weights (a file) or model (in memory), not both")
        if model is None:
            model, meta = load_weights(weights if weights is not None else DEFAULT_WEIGHTS)
            self.weights_path: Path | None = Path(weights) if weights is not None else DEFAULT_WEIGHTS
            self.metadata: dict = meta
            norm = meta["input_normalisation"]
            self.bands = weights_bands(meta)
        else:
            self.weights_path = None
            self.metadata = {}
            norm = normalisation if normalisation is not None else DEFAULT_NORMALISATION
            self.bands = tuple(bands)
        self.normalisation = validate_normalisation(norm, "Segmenter normalisation")
        self.context = resolve_context_pass(context_pass, self.metadata, f"weights metadata of {self.weights_path}")
        if threads is not None and int(threads) < 1:
            raise ValueError(f"threads must be >= 1, got {threads!r}")
        self.device = resolve_device(device)
        # fixed threads, or (None) as many as there are free cores at each call (sim.core.threads)
        self._budget = None if threads is not None else ThreadBudget()
        self.max_threads = int(threads) if threads is not None else self._budget.max_threads
        self.threads = self.max_threads
        torch.set_num_threads(self.threads)
        self.jit = bool(jit)
        self.onednn_fusion = self.jit and bool(onednn_fusion) and onednn_fusion_available() and self.device == "cpu"
        self.num_classes = int(model.num_classes)
        core = _Core(copy.deepcopy(model)).eval()
        self._cores: dict[str, nn.Module] = {"fp32": core.to(memory_format=torch.channels_last).to(self.device)}
        self._labellers: dict[tuple, nn.Module] = {}
        self.cache_dir = cache_dir
        self._candidates = tuple(candidates) if candidates is not None else precision_candidates(self.device)
        for p in self._candidates:
            if p not in DTYPES:
                raise ValueError(f"candidates: expected precisions of {', '.join(DTYPES)}, got {p!r}")
        self._timer = timer
        self.precision = "auto"
        self.precision_reason = ""
        self.precision_choice: _precision.Choice | None = None
        choice = _precision.preselect(precision, self._candidates, forced_by)
        if choice is not None:
            self._apply(choice)

    @property
    def identity(self) -> str:
        """What the labels depend on beyond the image: the weights file and the context pass (cache keys)."""
        weights = file_digest(self.weights_path) if self.weights_path else "in-memory"
        return weights if self.context is None else f"{weights}+context:{self.context.gsd_m:g}:{self.context.weight:g}"

    # ------------------------------------------------------------------ precision
    def _apply(self, choice: _precision.Choice) -> None:
        self.precision_choice = choice
        self.precision = choice.precision
        self.precision_reason = choice.reason
        self._dtype = DTYPES[choice.precision]
        self._cores = {choice.precision: self._core_for(choice.precision)}  # the other copy is freed

    def _core_for(self, precision: str) -> nn.Module:
        core = self._cores.get(precision)
        if core is None:
            core = copy.deepcopy(self._cores["fp32"]).to(DTYPES[precision])
            self._cores[precision] = core
        return core

    @property
    def _core(self) -> nn.Module:
        return self._cores[self.precision]

    def _settle_precision(self, x: torch.Tensor) -> None:
        """Settle precision "auto" at this input's shape (N x H x W x 3 uint8 on the device): the
        cached choice for this machine, else measured (the winner's graph is kept). The labels are
        compared on field-like images of that shape, not on the input itself: the first input is
        often the warm-up's black image, on which every precision agrees."""
        if self.precision_choice is not None:
            return
        shape = tuple(int(s) for s in x.shape[:3])
        key = _precision.machine_key(
            device=self.device, device_name=torch.cuda.get_device_name() if self.device == "cuda" else "",
            weights=_precision.weights_digest(self.weights_path, self._cores["fp32"].state_dict()),
            shape=shape, threads=self.max_threads, jit=self.jit, onednn_fusion=self.onednn_fusion)
        choice = _precision.read_cached(key, self._candidates, self.cache_dir)
        if choice is not None:
            self._apply(choice)
            return
        sample = torch.from_numpy(np.stack([_precision.field_like_image(shape[1], shape[2], seed=i)
                                            for i in range(shape[0])])).to(self.device)
        with torch.inference_mode(), onednn_fusion(self.onednn_fusion):
            m = _precision.measure(lambda p: self._trace(p, sample), lambda p, graph: self._finish(graph, sample),
                                   lambda graph: graph(sample)[0].cpu().numpy(), self._candidates, self._timer,
                                   probe=self._prober(sample))
        best, reason = _precision.choose(m.timings_ms, m.agreement, m.rejected)
        choice = _precision.Choice(best, reason, "measured", {p: round(t, 2) for p, t in m.timings_ms.items()},
                                   {p: round(a, 5) for p, a in m.agreement.items()}, round(m.measure_s, 3),
                                   round(m.overhead_s(best), 3))
        if m.complete:
            _precision.write_cached(key, choice, self.cache_dir)
        else:
            choice = dataclasses.replace(choice, reason=choice.reason + " (not cached)")
        self._apply(choice)
        self._labellers[(*shape, self.threads)] = m.graphs[best]

    def _prober(self, x: torch.Tensor) -> Callable[[str], None]:
        """probe(precision): the encoder's first three blocks (about a seventh of the network's work,
        at full and half resolution), eager on an input of x's padded shape, run twice so the
        second run's time is the kernels' and not their creation's."""
        n, h, w = int(x.shape[0]), int(x.shape[1]), int(x.shape[2])
        pad_h, pad_w = pad_amounts(h, w)
        inp = torch.randn(n, 3, h + pad_h, w + pad_w, generator=torch.Generator().manual_seed(0))
        inp = inp.contiguous(memory_format=torch.channels_last).to(self.device)

        def probe(precision: str) -> None:
            enc = self._core_for(precision).encoder
            xp = inp.to(DTYPES[precision])
            for _ in range(2):
                out = enc.layers[1](enc.layers[0](enc.initial_block(xp)))
                out.float().sum().item()  # computed to the end (a GPU synchronised)

        return probe

    # ------------------------------------------------------------------ graphs
    def _trace(self, precision: str, x: torch.Tensor, probabilities: bool = False) -> nn.Module:
        """The image-to-labels module (image-to-probabilities where `probabilities`) for this input's
        shape in `precision`, traced where jit (a first run either way)."""
        pad_h, pad_w = pad_amounts(int(x.shape[1]), int(x.shape[2]))
        graph = _Probabilities if probabilities else _Labeller
        mod = graph(self._core_for(precision), self.normalisation["mean"], self.normalisation["std"],
                        DTYPES[precision], pad_h, pad_w).to(self.device).eval()
        if not self.jit:
            mod(x)
            return mod
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return torch.jit.trace(mod, x, check_trace=False)

    def _finish(self, mod: nn.Module, x: torch.Tensor) -> nn.Module:
        """A traced module frozen and run once; the first run is the profiling executor's unfused
        one, whose labels differ from the fused graph's in a few pixels: results must not depend
        on when a graph was built."""
        if self.jit:
            mod = torch.jit.freeze(mod)
            mod(x)
        return mod

    def _labeller_for(self, x: torch.Tensor, probabilities: bool = False) -> nn.Module:
        """The image-to-labels graph for this input shape and thread count: traced and frozen on
        first use (jit).

        One graph per thread count: oneDNN Graph's fused partitions keep the thread count they
        were compiled with, so a graph built on 2 threads still ran on 2 after the budget dropped
        to 1 (with one busy sibling process: 244 ms an image instead of 41 ms, its threads spinning
        at every barrier for a core the sibling held)."""
        key = (int(x.shape[0]), int(x.shape[1]), int(x.shape[2]), self.threads) + (("p",) if probabilities else ())
        mod = self._labellers.get(key)
        if mod is None:
            mod = self._finish(self._trace(self.precision, x, probabilities), x)
            self._labellers[key] = mod
        return mod

    def logits(self, images: np.ndarray) -> torch.Tensor:
        """N x H x W x 3 uint8 (one size) -> N x C x H x W float32 logits (eager, for calibration)."""
        h, w = images.shape[1:3]
        self._settle_precision(torch.from_numpy(np.ascontiguousarray(images)).to(self.device))
        x = network_input(images, self.normalisation["mean"], self.normalisation["std"]).to(self.device)
        with torch.inference_mode():
            out = self._core(x.to(self._dtype))
        return out[:, :, :h, :w].float().cpu()

    def _set_threads(self) -> None:
        if self._budget is None:
            return
        n = self._budget.threads()
        if n != self.threads:
            torch.set_num_threads(n)
            self.threads = n

    def segment_array(self, images: np.ndarray, gsd_m: float | Sequence[float] | None = None) -> np.ndarray:
        """N x H x W x 3 uint8 -> N x H x W uint8 labels (gsd_m: as segment_with_confidence)."""
        return self.segment_with_confidence(images, gsd_m)[0]

    def segment_with_confidence(self, images: np.ndarray, gsd_m: float | Sequence[float] | None = None
                                ) -> tuple[np.ndarray, np.ndarray]:
        """N x H x W x 3 uint8 (or one H x W x 3 image) -> labels and confidences (uint8, the softmax
        margin of the best class over the second, 0..255), of the same shape.

        gsd_m: the images' GSD in metres (one for all, or one per image); where given, images finer
        than the context pass's GSD also get the context pass (perception.context_pass)."""
        single = images.ndim == 3
        if single:
            images = _check_image(images, 0)[None]
        scales = self._context_scales(gsd_m, len(images))
        self._set_threads()
        x = torch.from_numpy(np.ascontiguousarray(images)).to(self.device)
        self._settle_precision(x)
        with torch.inference_mode(), onednn_fusion(self.onednn_fusion):
            if all(s is None for s in scales):
                labels, confidence = self._labeller_for(x)(x)
                labels, confidence = labels.cpu().numpy(), confidence.cpu().numpy()
            else:
                pairs = [self._with_context(images[i], s) for i, s in enumerate(scales)]
                labels, confidence = np.stack([p[0] for p in pairs]), np.stack([p[1] for p in pairs])
        return (labels[0], confidence[0]) if single else (labels, confidence)

    def probabilities(self, image: np.ndarray) -> torch.Tensor:
        """One H x W x 3 uint8 image -> C x H x W float32 class probabilities (softmax), single pass:
        what the context pass averages (perception.training.context_choice scores candidates with it)."""
        x = torch.from_numpy(np.ascontiguousarray(_check_image(image, 0)[None])).to(self.device)
        self._set_threads()
        self._settle_precision(x)
        with torch.inference_mode(), onednn_fusion(self.onednn_fusion):
            return self._labeller_for(x, True)(x)[0].cpu()

    def _context_scales(self, gsd_m: float | Sequence[float] | None, n: int) -> list[float | None]:
        """Per image, the context pass's shrink factor, or None where it gets none."""
        if self.context is None or gsd_m is None:
            return [None] * n
        gsds = [float(gsd_m)] * n if np.isscalar(gsd_m) else [float(g) for g in gsd_m]  # type: ignore[union-attr]
        if len(gsds) != n:
            raise ValueError(f"gsd_m: expected one GSD or {n} (one per image), got {len(gsds)}")
        return [self.context.scale(g) for g in gsds]

    def _with_context(self, image: np.ndarray, scale: float | None) -> tuple[np.ndarray, np.ndarray]:
        """One H x W x 3 image's labels and confidences: single pass where scale is None, else its
        full pass and its context pass (shrunk by `scale`) averaged."""
        x = torch.from_numpy(np.ascontiguousarray(image[None])).to(self.device)
        if scale is None:
            labels, confidence = self._labeller_for(x)(x)
            return labels[0].cpu().numpy(), confidence[0].cpu().numpy()
        xs = torch.from_numpy(shrink(image, scale)[None]).to(self.device)
        assert self.context is not None
        return fuse(self._labeller_for(x, True)(x)[0], self._labeller_for(xs, True)(xs)[0], self.context.weight)

    def segment(self, images: Sequence[np.ndarray] | np.ndarray,
                gsd_m: float | Sequence[float] | None = None) -> list[np.ndarray] | np.ndarray:
        """Segment a batch.

        images: an N x H x W x 3 uint8 array (returns N x H x W uint8), a list of H x W x 3 uint8
        arrays of any sizes (returns a list of H x W uint8, same order), or a single H x W x 3
        image (returns H x W uint8). gsd_m: the images' GSD, one for all or one per image (the
        context pass needs it; see segment_with_confidence).
        """
        if isinstance(images, np.ndarray):
            if images.ndim == 3:
                return self.segment_array(_check_image(images, 0)[None], gsd_m)[0]
            if images.ndim != 4 or images.shape[3] != 3 or images.dtype != np.uint8:
                raise ValueError(f"images: expected N x H x W x 3 uint8, got shape {images.shape} dtype {images.dtype}")
            return self.segment_array(images, gsd_m)
        imgs = [_check_image(img, i) for i, img in enumerate(images)]
        gsds = None if gsd_m is None or np.isscalar(gsd_m) else list(gsd_m)  # type: ignore[arg-type]
        if gsds is not None and len(gsds) != len(imgs):
            raise ValueError(f"gsd_m: expected one GSD or {len(imgs)} (one per image), got {len(gsds)}")
        out: list[np.ndarray | None] = [None] * len(imgs)
        by_size: dict[tuple[int, int], list[int]] = {}
        for i, img in enumerate(imgs):
            by_size.setdefault(img.shape[:2], []).append(i)
        for idx in by_size.values():
            labels = self.segment_array(np.stack([imgs[i] for i in idx]),
                                        gsd_m if gsds is None else [gsds[i] for i in idx])
            for j, i in enumerate(idx):
                out[i] = labels[j]
        return out  # type: ignore[return-value]

    __call__ = segment

    def warmup(self, height: int = 360, width: int = 480, batch: int = 1,
               gsds_m: Sequence[float] = ()) -> float:
        """Trace and optimise for one input shape ahead of time (seconds taken); with `gsds_m`, also
        the context pass's graphs of images at those GSDs.

        The first call per shape traces and freezes the network (a few seconds on a busy 2-core
        machine); a mission calls this before take-off so no image pays for it.
        """
        t0 = time.perf_counter()
        img = np.zeros((batch, height, width, 3), np.uint8)
        self.segment_array(img)  # a new graph runs twice: the profiling executor optimises on the second run
        for gsd in gsds_m:
            if self._context_scales(gsd, 1)[0] is not None:
                self.segment_with_confidence(img[0], gsd_m=gsd)
        return time.perf_counter() - t0
