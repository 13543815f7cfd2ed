"""Post-training int8 quantisation of ERFNet: a measured trial (python -m sim int8-trial), not a
precision the Segmenter picks.

Why this flow: PyTorch's PT2E flow (prepare_pt2e / convert_pt2e with the X86InductorQuantizer)
has left torch 2.13 for torchao, which the project does not install. The FX graph-mode flow that
ships with torch (torch.ao.quantization.quantize_fx, backend "x86": fbgemm + oneDNN int8 kernels)
quantises the same network without a new dependency and without an inductor compile: static
per-channel int8 weights, per-tensor uint8 activations observed on calibration images.

Only the encoder + decoder is quantised; normalisation, padding and argmax stay in fp32 exactly as
in perception.inference, so int8 and fp32 see the same input.
"""
from __future__ import annotations

import copy
import warnings
from collections.abc import Iterable, Sequence

import numpy as np
import torch
from torch import nn

from perception.erfnet import ERFNet
from perception.inference import _Core, network_input
from perception.weights import validate_normalisation

BACKEND = "x86"
BACKENDS = ("x86", "onednn", "fbgemm")
"""Quantised engines tried: x86 (fbgemm or oneDNN per op; 7-bit activations, reduce_range, as
CPUs without VNNI saturate 8-bit products), onednn (full 8-bit activations; the transposed
convolutions stay fp32), fbgemm."""


def backend_available(backend: str = BACKEND) -> bool:
    """True where this torch has this quantised engine and the FX quantisation flow."""
    try:
        from torch.ao.quantization.quantize_fx import convert_fx, prepare_fx  # noqa: F401
    except ImportError:
        return False
    return backend in torch.backends.quantized.supported_engines


def core_input(images: np.ndarray, normalisation: dict) -> torch.Tensor:
    """N x H x W x 3 uint8 -> the network's input: normalised and padded to a multiple of 8, as
    perception.inference.Segmenter does it (reflect, or replicate for tiny images)."""
    if images.ndim != 4 or images.shape[3] != 3 or images.dtype != np.uint8:
        raise ValueError(f"images: expected N x H x W x 3 uint8, got shape {images.shape} dtype {images.dtype}")
    return network_input(images, normalisation["mean"], normalisation["std"])


def quantise_core(net: ERFNet, calibration: Iterable[torch.Tensor], keep_float: Sequence[str] = (),
                  backend: str = BACKEND) -> nn.Module:
    """An int8 copy of net's encoder + decoder, its activation ranges observed on `calibration`
    (core inputs, see core_input); the modules named in keep_float (e.g. "decoder.output_conv",
    the layer whose rounding moves the argmax most) stay fp32. ValueError when no calibration
    input is given or a name is not a module of the network."""
    from torch.ao.quantization import get_default_qconfig_mapping
    from torch.ao.quantization.quantize_fx import convert_fx, prepare_fx

    if backend not in BACKENDS:
        raise ValueError(f"backend: expected one of {', '.join(BACKENDS)}, got {backend!r}")
    if not backend_available(backend):
        raise RuntimeError(f"torch {torch.__version__} has no {backend!r} quantised engine or FX quantisation")
    torch.backends.quantized.engine = backend  # process-wide: the int8 kernels run on this engine
    core = _Core(copy.deepcopy(net)).eval()
    names = dict(core.named_modules())
    missing = [n for n in keep_float if n not in names or not n]
    if missing:
        raise ValueError(f"keep_float: not modules of ERFNet: {', '.join(map(repr, missing))} "
                         f"(e.g. 'decoder.output_conv', 'encoder.initial_block')")
    qconfig = get_default_qconfig_mapping(backend)
    if backend == "onednn":  # oneDNN's int8 deconvolution takes no output_padding: the upsamplers stay fp32
        qconfig = qconfig.set_object_type(nn.ConvTranspose2d, None)
    for name in keep_float:
        qconfig = qconfig.set_module_name(name, None)
    batches = iter(calibration)
    first = next(batches, None)
    if first is None:
        raise ValueError("calibration: expected at least one input, got none")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # FX's deprecation notice in favour of torchao
        prepared = prepare_fx(core, qconfig, (first,))
        with torch.inference_mode():
            prepared(first)
            for x in batches:
                prepared(x)
        return convert_fx(prepared).eval()


class Int8Segmenter:
    """uint8 RGB images -> uint8 labels through an int8 ERFNet (the trial's counterpart of
    perception.inference.Segmenter.segment)."""

    def __init__(self, net: ERFNet, normalisation: dict, calibration_images: Sequence[np.ndarray],
                 keep_float: Sequence[str] = (), backend: str = BACKEND) -> None:
        if len(calibration_images) == 0:
            raise ValueError("calibration_images: expected at least one image, got none")
        self.normalisation = validate_normalisation(normalisation, "Int8Segmenter normalisation")
        self.keep_float = tuple(keep_float)
        self.backend = backend
        self.core = quantise_core(net, (core_input(np.asarray(img)[None], self.normalisation)
                                        for img in calibration_images), self.keep_float, backend)

    def segment_array(self, images: np.ndarray) -> np.ndarray:
        """N x H x W x 3 uint8 -> N x H x W uint8 labels."""
        h, w = int(images.shape[1]), int(images.shape[2])
        x = core_input(images, self.normalisation)
        with torch.inference_mode(), warnings.catch_warnings():
            # the downsamplers' cat of conv and pool outputs of different scales: quantised cat then
            # dequantises, concatenates and requantises (slower, and measured by the trial)
            warnings.filterwarnings("ignore", message="All inputs of this cat operator")
            out = self.core(x)[:, :, :h, :w]
            return out.argmax(dim=1).to(torch.uint8).numpy()

    def segment(self, images: Sequence[np.ndarray]) -> list[np.ndarray]:
        """A list of H x W x 3 uint8 images (any sizes) -> their labels, same order."""
        return [self.segment_array(np.asarray(img)[None])[0] for img in images]
