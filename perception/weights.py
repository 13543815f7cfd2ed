"""Saving and loading ERFNet weights with a small metadata JSON beside them.

The weights file holds only a state dict (loaded with ``torch.load(weights_only=True)``, so no
code from the file ever runs).  The metadata ``<stem>.json`` beside it records what a user needs
to trust and use the weights: input normalisation, classes, training fields, data size, epochs,
validation mIoU per GSD bin and the parameter count.  Nothing git-specific is stored.

Loading checks everything a mission would otherwise find out in flight: the file is a state dict
whose keys and shapes match ERFNet, every value is finite (a diverged training run saves NaN
weights of the right shape, which predict one class everywhere), and the metadata is readable
with a valid normalisation, class count and bands; each error names the file.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import torch

from perception.context_pass import from_metadata as context_from_metadata
from perception.erfnet import NUM_CLASSES, ERFNet, count_parameters
from sim.core.field import CIR_BANDS, RGB_BANDS
from sim.core.io import atomic_path, read_json_object, to_json
from sim.core.resources import assets_dir

DEFAULT_WEIGHTS = assets_dir() / "erfnet_weights.pt"
CIR_WEIGHTS = assets_dir() / "erfnet_cir_weights.pt"
WEIGHTS_FOR_BANDS: dict[tuple[str, ...], Path] = {RGB_BANDS: DEFAULT_WEIGHTS, CIR_BANDS: CIR_WEIGHTS}
"""The shipped weights for each band layout of the input images."""
FORMAT = "erfnet-state-dict-v1"

# Per-channel mean / std of RGB in [0, 1].  Used when training does not measure its own; the
# value actually used by a set of weights is always the one in its metadata.
DEFAULT_NORMALISATION: dict[str, list[float]] = {"mean": [0.5, 0.5, 0.5], "std": [0.25, 0.25, 0.25]}


def flush_subnormals(state: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Float tensors with subnormal values (|x| < 1.18e-38, numerically zero) set to exactly zero.

    Weight decay drives the weights of unused channels towards zero until they become subnormal;
    the CPU handles those in microcode, which made fp32 inference some 13 times slower here
    (1.6 s instead of 0.12 s per image with 15 % of the weights subnormal).
    """
    out = {}
    for name, value in state.items():
        if value.is_floating_point():
            tiny = torch.finfo(value.dtype).tiny
            value = torch.where(value.abs() < tiny, torch.zeros_like(value), value)
        out[name] = value
    return out


def weights_for_bands(bands: tuple[str, ...]) -> Path:
    """The shipped weights for images with these bands; ValueError naming them when none ship."""
    key = tuple(bands)
    if key not in WEIGHTS_FOR_BANDS:
        known = ", ".join("/".join(b) for b in WEIGHTS_FOR_BANDS)
        raise ValueError(f"no shipped weights for bands {'/'.join(key)} (shipped: {known}); pass --weights")
    return WEIGHTS_FOR_BANDS[key]


def weights_bands(meta: dict[str, Any]) -> tuple[str, ...]:
    """The bands a set of weights expects, from its metadata (red/green/blue when not recorded)."""
    bands = meta.get("bands")
    return tuple(bands) if bands else RGB_BANDS


def validate_bands(bands: Any, where: str) -> None:
    """Metadata "bands": absent, or the three channel names the network expects, in order."""
    if bands is None:
        return
    if not (isinstance(bands, list) and len(bands) == 3 and all(isinstance(b, str) and b for b in bands)):
        raise ValueError(f"{where}: bands must be a list of 3 channel names like [\"red\", \"green\", \"blue\"], got {bands!r}")


def validate_num_classes(value: Any, where: str) -> int:
    """Metadata "num_classes": an integer of at least 2 (default NUM_CLASSES when absent)."""
    if value is None:
        return NUM_CLASSES
    if isinstance(value, bool) or not isinstance(value, int) or value < 2:
        raise ValueError(f"{where}: num_classes must be an integer >= 2, got {value!r}")
    return value


def metadata_path(weights_path: str | Path) -> Path:
    """The metadata JSON that belongs to a weights file: same folder and stem, suffix .json."""
    return Path(weights_path).with_suffix(".json")


def validate_normalisation(norm: Any, where: str) -> dict[str, list[float]]:
    """Check an input normalisation dict {'mean': [3 floats], 'std': [3 floats > 0]}."""
    if not isinstance(norm, dict) or "mean" not in norm or "std" not in norm:
        raise ValueError(f"{where}: input_normalisation must be a dict with 'mean' and 'std', got {norm!r}")
    mean = [float(v) for v in norm["mean"]]
    std = [float(v) for v in norm["std"]]
    if len(mean) != 3 or len(std) != 3 or not all(s > 0 and math.isfinite(s) for s in std):
        raise ValueError(f"{where}: input_normalisation needs 3 means and 3 positive stds, got {norm!r}")
    return {"mean": mean, "std": std}


def save_weights(model: ERFNet, path: str | Path, metadata: dict[str, Any]) -> Path:
    """Write the state dict and its metadata atomically (a reader never sees half a file).

    `metadata` must contain 'input_normalisation'; 'format', 'num_classes' and
    'parameter_count' are filled in here.
    """
    path = Path(path)
    meta = dict(metadata)
    meta["input_normalisation"] = validate_normalisation(meta.get("input_normalisation"), f"metadata for {path}")
    meta["format"] = FORMAT
    meta["num_classes"] = int(model.num_classes)
    meta["parameter_count"] = count_parameters(model)
    state = flush_subnormals({k: v.detach().to("cpu").contiguous().clone() for k, v in model.state_dict().items()})
    with atomic_path(path) as tmp:
        torch.save(state, tmp)
    with atomic_path(metadata_path(path)) as tmp:
        tmp.write_text(to_json(meta))
    return path


def load_metadata(path: str | Path) -> dict[str, Any]:
    """Read and check the metadata JSON beside weights file `path`."""
    mpath = metadata_path(path)
    if not mpath.is_file():
        raise FileNotFoundError(f"weights metadata {mpath} not found (expected beside {Path(path).name})")
    meta = read_json_object(mpath, "weights metadata")
    meta["input_normalisation"] = validate_normalisation(meta.get("input_normalisation"), str(mpath))
    validate_bands(meta.get("bands"), str(mpath))
    meta["num_classes"] = validate_num_classes(meta.get("num_classes"), str(mpath))
    context_from_metadata(meta, str(mpath))  # a malformed context pass fails here, naming the file
    return meta


def load_state_dict(path: str | Path) -> dict[str, torch.Tensor]:
    """Load a state dict safely (weights_only) with clear errors for missing / corrupt files."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"ERFNet weights file {path} not found")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for garbage input
        raise ValueError(f"ERFNet weights file {path} is corrupt or not a torch state dict: {exc}") from exc
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise ValueError(f"ERFNet weights file {path}: expected a dict of tensors (a state dict)")
    return state


def check_state_dict(state: dict[str, torch.Tensor], model: torch.nn.Module, where: str) -> None:
    """Raise ValueError naming `where` if keys or tensor shapes differ from `model`'s."""
    expected = model.state_dict()
    missing = sorted(set(expected) - set(state))
    unexpected = sorted(set(state) - set(expected))
    if missing or unexpected:
        raise ValueError(
            f"{where} does not match ERFNet: {len(missing)} missing keys (e.g. {missing[:3]}), "
            f"{len(unexpected)} unexpected keys (e.g. {unexpected[:3]})"
        )
    wrong = [(k, tuple(state[k].shape), tuple(v.shape)) for k, v in expected.items() if state[k].shape != v.shape]
    if wrong:
        k, got, want = wrong[0]
        raise ValueError(f"{where} does not match ERFNet: {len(wrong)} tensors of wrong shape, e.g. {k} {got} != {want}")


def check_finite(state: dict[str, torch.Tensor], where: str) -> None:
    """Raise ValueError naming `where` and the first tensor holding NaN or infinite values."""
    bad = [(k, v) for k, v in state.items() if v.is_floating_point() and not bool(torch.isfinite(v).all())]
    if bad:
        name, tensor = bad[0]
        count = int((~torch.isfinite(tensor)).sum())
        raise ValueError(f"{where}: tensor {name} holds {count} of {tensor.numel()} values that are NaN or infinite "
                         f"({len(bad)} such tensors in all); the weights are unusable (a diverged training run?)")


def load_weights(path: str | Path | None = None) -> tuple[ERFNet, dict[str, Any]]:
    """Build an ERFNet, load weights from `path` (default DEFAULT_WEIGHTS), return (model in eval mode, metadata)."""
    path = Path(path) if path is not None else DEFAULT_WEIGHTS
    state = load_state_dict(path)
    meta = load_metadata(path)
    num_classes = int(meta.get("num_classes", NUM_CLASSES))
    model = ERFNet(num_classes=num_classes)
    check_state_dict(state, model, f"ERFNet weights file {path}")
    check_finite(state, f"ERFNet weights file {path}")
    model.load_state_dict(flush_subnormals(state))
    model.eval()
    return model, meta
