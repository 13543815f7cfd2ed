"""Where shipped files and reference data are: found through the installed package, not the repo.

`assets/` at the top of the repository is installed as the package `sim.assets` (pyproject.toml
maps it), so `importlib.resources` finds the weights and vehicle files in editable and
non-editable installs alike. A source checkout run without installing falls back to the
`assets/` folder beside the `sim` package.
"""
from __future__ import annotations

import importlib.resources
import os
from pathlib import Path

FIELDS_ENV = "UAVSIM_FIELDS"
"""Environment variable naming the folder of reference fields (default: ../shared/fields beside a checkout)."""


def assets_dir() -> Path:
    """The folder of shipped data files."""
    try:
        return Path(str(importlib.resources.files("sim.assets")))
    except ModuleNotFoundError:  # a source checkout that was never installed
        return Path(__file__).resolve().parents[2] / "assets"


def asset_path(name: str) -> Path:
    """A shipped file by name (e.g. "erfnet_weights.pt"); FileNotFoundError naming it when absent."""
    path = assets_dir() / name
    if not path.is_file():
        raise FileNotFoundError(f"shipped file {name!r} not found in {assets_dir()} (is the package installed completely?)")
    return path


def reference_fields_dir() -> Path:
    """Folder of the reference fields (WeedMap, potato-north): $UAVSIM_FIELDS, else ../shared/fields
    beside the source checkout. It may not exist: callers skip or refuse what is missing."""
    env = os.environ.get(FIELDS_ENV)
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[3] / "shared" / "fields"
