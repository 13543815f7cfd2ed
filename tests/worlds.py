"""Opening a World in a test: EGL may not load on every machine, and a test that needs it skips."""
from __future__ import annotations

from pathlib import Path

import pytest

from sim.core.field import Field
from sim.world.world import World

_EGL_ERROR: list[str] = []  # the first failure to load EGL, so later tests skip without retrying


def make_world(field: Field, renderer: str, cache: Path, **kw) -> World:
    """A World, skipping the test cleanly where EGL cannot load here."""
    if renderer == "egl" and _EGL_ERROR:
        pytest.skip(_EGL_ERROR[0])
    try:
        return World(field, renderer, cache, **kw)
    except RuntimeError as exc:
        if renderer != "egl":
            raise
        _EGL_ERROR.append(f"EGL unavailable: {exc}")
        pytest.skip(_EGL_ERROR[0])
