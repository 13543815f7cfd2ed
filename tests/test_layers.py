"""The layers import one way: sim.core at the bottom, the conductor and the entry points on top.

Every import in every module (also those inside functions) is checked against the rules below,
and the package list in pyproject.toml against the package folders, so a new subpackage cannot
be left out of a non-editable install.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest
import tomllib

ROOT = Path(__file__).resolve().parents[1]
PROJECT = ("sim", "planner", "perception")

# layer -> project layers it may import (itself always allowed)
RULES: dict[str, set[str]] = {
    "sim.core": set(),
    "sim.world": {"sim.core"},
    "sim.flight": {"sim.core"},
    "planner": {"sim.core"},
    "perception": {"sim.core"},
    "perception.training": {"sim.core", "sim.world", "perception"},
    "sim.datasets": {"sim.core", "sim.world"},
    "sim.mission": {"sim.core", "sim.world", "sim.flight", "planner", "perception"},
    "sim.experiments": {"sim.core", "sim.world", "sim.flight", "planner", "perception", "sim.mission"},
    "sim.envs": {"sim.core", "sim.world", "sim.flight", "planner", "perception", "sim.mission"},
    "sim.rl": {"sim.core", "sim.world", "sim.flight", "planner", "perception", "sim.mission", "sim.envs",
               "sim.experiments"},
    "sim.bench": {"sim.core", "sim.world", "sim.flight", "planner", "perception", "perception.training",
                  "sim.mission", "sim.experiments", "sim.envs"},
    "sim.cli": {"sim.core", "sim.world", "sim.flight", "planner", "perception", "perception.training",
                "sim.mission", "sim.experiments", "sim.envs", "sim.rl", "sim.bench", "sim.datasets"},
}
# third-party packages a layer must not import
FORBIDDEN: dict[str, set[str]] = {
    "sim.core": {"pybullet", "torch", "cv2", "sklearn", "ruckig", "matplotlib"},
    "planner": {"pybullet", "torch", "cv2", "ruckig", "matplotlib"},
    "perception": {"pybullet", "ruckig", "sklearn"},
    "sim.flight": {"torch", "sklearn", "cv2"},
    "sim.world": {"torch", "sklearn", "ruckig"},
}
ENTRY_MODULES = {"sim", "sim.run", "sim.__main__"}
"""Beside sim.cli, the package itself and its two ways in: `python -m sim COMMAND` and `python -m sim.run`."""


def layer_of(module: str) -> str:
    """The layer a project module belongs to."""
    if module in ENTRY_MODULES:
        return "sim.cli"
    for layer in sorted(RULES, key=len, reverse=True):
        if module == layer or module.startswith(layer + "."):
            return layer
    raise AssertionError(f"module {module} belongs to no layer: add it to tests/test_layers.py")


def project_modules() -> dict[str, Path]:
    out = {}
    for top in PROJECT:
        for path in (ROOT / top).rglob("*.py"):
            parts = path.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            out[name] = path
    return out


def imports_of(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def violations(modules: dict[str, Path] | None = None) -> list[str]:
    found = []
    for module, path in sorted((modules if modules is not None else project_modules()).items()):
        layer = layer_of(module)
        allowed = RULES[layer] | {layer}
        for name in sorted(imports_of(path)):
            top = name.split(".")[0]
            if top in PROJECT:
                target = layer_of(name)
                if target not in allowed:
                    found.append(f"{module} ({layer}) imports {name} ({target})")
            elif top in FORBIDDEN.get(layer, set()):
                found.append(f"{module} ({layer}) imports {name}, which that layer must not use")
    return found


def test_layers_import_one_way():
    assert violations() == []


def test_layer_rules_catch_an_upward_import(tmp_path):
    """The check itself: a planner module importing the conductor is reported."""
    bad = tmp_path / "bad.py"
    bad.write_text("from sim.mission.conductor import Mission\n\n\ndef f():\n    import torch\n")
    assert violations({"planner.bad": bad}) == ["planner.bad (planner) imports sim.mission.conductor (sim.mission)",
                            "planner.bad (planner) imports torch, which that layer must not use"]


def test_pyproject_lists_every_package():
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(config["packages"])
    folders = {".".join(p.parent.relative_to(ROOT).parts) for top in PROJECT for p in (ROOT / top).rglob("__init__.py")}
    assert listed - {"sim.assets"} == folders
    assert config["package-dir"] == {"sim.assets": "assets"}


@pytest.mark.parametrize("name", ["erfnet_weights.pt", "erfnet_weights.json", "quadrotor.json", "quadrotor.urdf"])
def test_assets_are_found_through_the_package(name):
    from sim.core.resources import asset_path

    assert asset_path(name).is_file()


def parses_arguments(path: Path) -> bool:
    """A module that imports argparse or defines a top-level main(): a command."""
    tree = ast.parse(path.read_text(), filename=str(path))
    top_main = any(isinstance(n, ast.FunctionDef) and n.name == "main" for n in tree.body)
    return top_main or "argparse" in imports_of(path)


def test_only_the_commands_parse_arguments():
    """Every main() lives in sim.cli (and the two ways in); a library module never parses arguments."""
    commands = [m for m, path in project_modules().items() if parses_arguments(path) and layer_of(m) != "sim.cli"]
    assert commands == []
