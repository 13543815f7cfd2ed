"""Files: atomic writes (a reader never sees a half-written result that looks complete), checked
reads (a clear error naming the file), the cache folder and content keys for cache entries.

Atomic files and folders are made under a temporary name beside their target and renamed into
place. The temporary file or folder gets the permissions an ordinary open() or mkdir() would
give under the process umask (tempfile alone would leave them private, 0600 / 0700).
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

import numpy as np

CACHE_ENV = "UAVSIM_CACHE"
"""Environment variable that moves the cache folder (generated fields, textures, initialisations)."""


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside `path`; on success rename it over `path`, else delete it.

    The temporary name keeps the suffix (".hidden.XXXX.tmp.png"), so writers that infer the
    format from the name (OpenCV, matplotlib) still do.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=".tmp" + path.suffix, dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    os.chmod(tmp_path, 0o666 & ~_umask())
    try:
        yield tmp_path
        os.replace(tmp_path, path)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


@contextmanager
def atomic_dir(path: str | Path, replace: bool = True) -> Iterator[Path]:
    """Yield an empty temporary folder beside `path`; on success it becomes `path` as a whole.

    An existing `path` is replaced (replace=True) or left alone (replace=False: another process
    that finished the same entry first wins, which suits caches). On an exception the
    temporary folder is removed and `path` is untouched.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent))
    os.chmod(tmp, 0o777 & ~_umask())
    old: Path | None = None
    try:
        yield tmp
        if path.exists():
            if not replace:
                return
            old = path.with_name(f".{path.name}.old-{os.getpid()}")
            os.replace(path, old)
        try:
            os.replace(tmp, path)
        except OSError:
            if replace or not path.exists():
                raise  # with replace=False a concurrent writer may have won the race: fine
    finally:
        if old is not None and old.exists() and not path.exists():
            os.replace(old, path)  # interrupted between the two renames: the old set comes back whole
        for leftover in (tmp, old):
            if leftover is not None and leftover.exists():
                shutil.rmtree(leftover, ignore_errors=True)


def write_json_atomic(path: str | Path, data: object) -> None:
    """Strict JSON (NaN and infinities become null, e.g. the IoU of a class absent from an image)."""
    with atomic_path(path) as tmp:
        tmp.write_text(to_json(data))


def to_json(data: object) -> str:
    """Indented strict JSON text with a final newline (see write_json_atomic)."""
    return json.dumps(finite_or_none(data), indent=2, allow_nan=False, default=json_default) + "\n"


def finite_or_none(value: object) -> object:
    """Replace non-finite floats by None, recursively through dicts, lists and tuples (numpy
    scalars and arrays become plain numbers and lists first, so a float32 NaN is caught too)."""
    if isinstance(value, (np.generic, np.ndarray)):
        value = value.tolist()
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: finite_or_none(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite_or_none(v) for v in value]
    return value


def json_default(value: object) -> object:
    """json.dumps default: numpy scalars and arrays, paths."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def read_json_object(path: str | Path, what: str) -> dict:
    """The JSON object in `path`; `what` names the file in errors (e.g. "weights metadata").

    Missing file: FileNotFoundError. Unreadable, not JSON, or not an object: ValueError.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{what} {path} not found")
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{what} {path}: not valid JSON ({exc})") from exc
    if not isinstance(data, dict):
        raise ValueError(f"{what} {path}: expected a JSON object, got {type(data).__name__}")
    return data


# ---------------------------------------------------------------------------------- caches


def cache_dir(override: str | Path | None = None) -> Path:
    """The cache folder: `override` if given, else $UAVSIM_CACHE, else the user's cache folder
    ($XDG_CACHE_HOME/uavsim, default ~/.cache/uavsim). Never inside the installed package."""
    if override is not None:
        return Path(override)
    env = os.environ.get(CACHE_ENV)
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "uavsim"


def content_key(payload: dict, length: int = 24) -> str:
    """Stable hex key of a JSON-able description of everything a cache entry depends on."""
    text = json.dumps(payload, sort_keys=True, default=json_default)
    return hashlib.sha256(text.encode()).hexdigest()[:length]


def array_digest(array, length: int = 20) -> str:
    """Content hash of a numpy array, shape and dtype included."""
    h = hashlib.sha1(f"{array.shape}|{array.dtype}".encode())
    h.update(np.ascontiguousarray(array))
    return h.hexdigest()[:length]


def file_digest(path: str | Path) -> str:
    """SHA-256 of a file's bytes (identifies weights in cache keys and metadata)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()
