"""CPU inference: ERFNet weights -> H x W uint8 labels (0 soil, 1 crop, 2 weed) per RGB image.

Speed on CPU comes from these, all checked to keep the labels of the fp32 network
(>= 99 % of pixels, see tests/test_erfnet.py):
- bf16 where the CPU has native bf16 matrix units (AMX-BF16 / AVX512-BF16 via oneDNN); the
  network is cast to bf16 as a whole, which is faster than autocast because no per-op casts remain;
- TorchScript trace + freeze per input shape (folds BatchNorm into the convolutions, fuses ReLUs);
- oneDNN Graph fusion of the traced graph (convolution + bias + ReLU + add chains run as fused
  oneDNN kernels): about 40 instead of 62 ms per image in bf16 here, 134 instead of 176 ms in
  fp32. TorchScript's switch is process-wide, so it is on only around this Segmenter's own calls;
- channels_last memory format;
- subnormal floats flushed to zero (perception.weights also zeroes subnormal weights).
Input normalisation comes from the weights metadata, never from here.
"""
from __future__ import annotations

import contextlib
import copy
import time
import warnings
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from perception.erfnet import ERFNet, pad_amounts
from perception.weights import DEFAULT_NORMALISATION, DEFAULT_WEIGHTS, load_weights, validate_normalisation, weights_bands
from sim.core.field import RGB_BANDS
from sim.core.threads import ThreadBudget

PRECISIONS = ("auto", "bf16", "fp32")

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
    """'auto' -> 'bf16' where the CPU supports it natively, else 'fp32'."""
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {PRECISIONS}, got {precision!r}")
    if precision == "auto":
        return "bf16" if cpu_supports_bf16() else "fp32"
    return precision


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
                 pad_h: int, pad_w: int, bias: Sequence[float] | None = None) -> None:
        super().__init__()
        self.core = core
        self.has_bias = bias is not None
        self.register_buffer("bias", torch.tensor(list(bias) if bias is not None else [], dtype=torch.float32).view(1, -1, 1, 1))
        self.register_buffer("mean", torch.tensor(mean, dtype=torch.float32).view(1, 3, 1, 1))
        self.register_buffer("std", torch.tensor(std, dtype=torch.float32).view(1, 3, 1, 1))
        self.dtype = dtype
        self.pad = (pad_h, pad_w)

    def forward(self, images: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:  # N x H x W x 3 uint8
        h, w = images.shape[1], images.shape[2]
        x = images.permute(0, 3, 1, 2).float().div(255.0)
        x = ((x - self.mean) / self.std).contiguous(memory_format=torch.channels_last)
        pad_h, pad_w = self.pad
        if pad_h or pad_w:
            mode = "reflect" if (pad_h < h and pad_w < w) else "replicate"
            x = F.pad(x, (0, pad_w, 0, pad_h), mode=mode).contiguous(memory_format=torch.channels_last)
        out = self.core(x.to(self.dtype))[:, :, :h, :w]
        if self.has_bias:  # per-GSD-bin offsets (perception.gsd_bias), added in fp32
            out = out.float() + self.bias
        labels = out.argmax(dim=1).to(torch.uint8)
        top2 = out.float().softmax(dim=1).topk(2, dim=1).values
        confidence = ((top2[:, 0] - top2[:, 1]) * 255.0).round().to(torch.uint8)
        return labels, confidence


def _check_image(img: Any, index: int) -> np.ndarray:
    arr = np.asarray(img)
    if arr.ndim != 3 or arr.shape[2] != 3 or arr.dtype != np.uint8:
        raise ValueError(f"image {index}: expected H x W x 3 uint8 RGB, got shape {arr.shape} dtype {arr.dtype}")
    if arr.shape[0] < 1 or arr.shape[1] < 1:
        raise ValueError(f"image {index}: empty image {arr.shape}")
    return arr


class Segmenter:
    """Segments 3-band images with ERFNet on the CPU.

    Segmenter(weights=None) loads DEFAULT_WEIGHTS; Segmenter(model=net, normalisation=...) wraps
    an in-memory network (e.g. a random init in tests or the net being trained). `bands` names
    the image channels the weights expect (from their metadata; red/green/blue for a model).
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
        gsd_calibration: bool = False,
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
        if threads is not None and int(threads) < 1:
            raise ValueError(f"threads must be >= 1, got {threads!r}")
        # fixed threads, or (None) as many as there are free cores at each call (sim.core.threads)
        self._budget = None if threads is not None else ThreadBudget()
        self.max_threads = int(threads) if threads is not None else self._budget.max_threads
        self.threads = self.max_threads
        torch.set_num_threads(self.threads)
        self.precision = resolve_precision(precision)
        self.jit = bool(jit)
        self.onednn_fusion = self.jit and bool(onednn_fusion) and onednn_fusion_available()
        self.num_classes = int(model.num_classes)
        core = _Core(copy.deepcopy(model)).eval()
        core = core.to(memory_format=torch.channels_last)
        self._dtype = torch.bfloat16 if self.precision == "bf16" else torch.float32
        self._core = core.to(self._dtype)
        self._labellers: dict[tuple, nn.Module] = {}
        self.gsd_bias: dict[float, tuple[float, ...]] | None = None
        if gsd_calibration:
            from perception.gsd_bias import METADATA_KEY, validate_gsd_bias

            where = f"weights metadata of {self.weights_path}" if self.weights_path else "Segmenter"
            if self.metadata.get(METADATA_KEY) is None:
                raise ValueError(f"gsd_calibration=True but the {where} has no {METADATA_KEY} "
                                 "(fit one with python -m perception.training.calibrate --per-gsd-bin)")
            self.gsd_bias = validate_gsd_bias(self.metadata[METADATA_KEY], self.num_classes, where)

    def _labeller_for(self, x: torch.Tensor, bias: tuple[float, ...] | None = None) -> nn.Module:
        """The image-to-labels graph for this input shape and thread count: traced and frozen on
        first use (jit).

        One graph per thread count: oneDNN Graph's fused partitions keep the thread count they
        were compiled with, so a graph built on 2 threads still ran on 2 after the budget dropped
        to 1 (with one busy sibling process: 244 ms an image instead of 41 ms, its threads spinning
        at every barrier for a core the sibling held)."""
        key = (int(x.shape[0]), int(x.shape[1]), int(x.shape[2]), self.threads) + (() if bias is None else (bias,))
        mod = self._labellers.get(key)
        if mod is None:
            pad_h, pad_w = pad_amounts(key[1], key[2])
            mod = _Labeller(self._core, self.normalisation["mean"], self.normalisation["std"], self._dtype, pad_h, pad_w,
                            bias)
            if self.jit:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    mod = torch.jit.freeze(torch.jit.trace(mod.eval(), x, check_trace=False))
                # the first run is the profiling executor's unfused one, whose labels differ from the
                # fused graph's in a few pixels: results must not depend on when a graph was built
                mod(x)
            self._labellers[key] = mod
        return mod

    def logits(self, images: np.ndarray) -> torch.Tensor:
        """N x H x W x 3 uint8 (one size) -> N x C x H x W float32 logits (eager, for calibration)."""
        n, h, w = images.shape[:3]
        x = normalise_batch(images, self.normalisation["mean"], self.normalisation["std"])
        pad_h, pad_w = pad_amounts(h, w)
        if pad_h or pad_w:
            mode = "reflect" if (pad_h < h and pad_w < w) else "replicate"
            x = F.pad(x, (0, pad_w, 0, pad_h), mode=mode).contiguous(memory_format=torch.channels_last)
        with torch.inference_mode():
            out = self._core(x.to(self._dtype))
        return out[:, :, :h, :w].float()

    def _set_threads(self) -> None:
        if self._budget is None:
            return
        n = self._budget.threads()
        if n != self.threads:
            torch.set_num_threads(n)
            self.threads = n

    def segment_array(self, images: np.ndarray, gsd_m: float | None = None) -> np.ndarray:
        """N x H x W x 3 uint8 -> N x H x W uint8 labels."""
        return self.segment_with_confidence(images, gsd_m)[0]

    def bias_for(self, gsd_m: float | None) -> tuple[float, ...] | None:
        """The per-GSD-bin offsets for images taken at gsd_m (None when gsd calibration is off)."""
        if self.gsd_bias is None:
            return None
        if gsd_m is None:
            raise ValueError("gsd_m: this Segmenter applies per-GSD calibration and needs the images' GSD (m/px)")
        from perception.gsd_bias import bias_for_gsd

        return bias_for_gsd(self.gsd_bias, gsd_m)[1]

    def segment_with_confidence(self, images: np.ndarray, gsd_m: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """N x H x W x 3 uint8 (or one H x W x 3 image) -> labels and confidences (uint8, the softmax
        margin of the best class over the second, 0..255), of the same shape. gsd_m (m/px): the
        images' GSD, used only with gsd_calibration."""
        single = images.ndim == 3
        if single:
            images = _check_image(images, 0)[None]
        bias = self.bias_for(gsd_m)
        self._set_threads()
        x = torch.from_numpy(np.ascontiguousarray(images))
        with torch.inference_mode(), onednn_fusion(self.onednn_fusion):
            labels, confidence = self._labeller_for(x, bias)(x)
        labels, confidence = labels.numpy(), confidence.numpy()
        return (labels[0], confidence[0]) if single else (labels, confidence)

    def segment(self, images: Sequence[np.ndarray] | np.ndarray, gsd_m: float | None = None) -> list[np.ndarray] | np.ndarray:
        """Segment a batch (all taken at gsd_m, needed only with gsd_calibration).

        images: an N x H x W x 3 uint8 array (returns N x H x W uint8), a list of H x W x 3 uint8
        arrays of any sizes (returns a list of H x W uint8, same order), or a single H x W x 3
        image (returns H x W uint8).
        """
        if isinstance(images, np.ndarray):
            if images.ndim == 3:
                return self.segment_array(_check_image(images, 0)[None], gsd_m)[0]
            if images.ndim != 4 or images.shape[3] != 3 or images.dtype != np.uint8:
                raise ValueError(f"images: expected N x H x W x 3 uint8, got shape {images.shape} dtype {images.dtype}")
            return self.segment_array(images, gsd_m)
        imgs = [_check_image(img, i) for i, img in enumerate(images)]
        out: list[np.ndarray | None] = [None] * len(imgs)
        by_size: dict[tuple[int, int], list[int]] = {}
        for i, img in enumerate(imgs):
            by_size.setdefault(img.shape[:2], []).append(i)
        for idx in by_size.values():
            labels = self.segment_array(np.stack([imgs[i] for i in idx]), gsd_m)
            for j, i in enumerate(idx):
                out[i] = labels[j]
        return out  # type: ignore[return-value]

    __call__ = segment

    def warmup(self, height: int = 360, width: int = 480, batch: int = 1) -> float:
        """Trace and optimise for one input shape ahead of time (seconds taken).

        The first call per shape traces and freezes the network (a few seconds on a busy 2-core
        machine); a mission calls this before take-off so no image pays for it.
        """
        t0 = time.perf_counter()
        img = np.zeros((batch, height, width, 3), np.uint8)
        # a new graph runs twice: the profiling executor optimises on the second run; with per-GSD
        # calibration each bin's offsets are their own graph
        for gsd_m in ([None] if self.gsd_bias is None else [c / 100.0 for c in sorted(self.gsd_bias)]):
            self.segment_array(img, gsd_m)
        return time.perf_counter() - t0
