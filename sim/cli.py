"""Argument types shared by the command lines (sim.run, sim.experiments, sim.field_stats): each
turns text into a checked value or an argparse error that says what was expected."""
from __future__ import annotations

import argparse
import math

from planner.altitudes import parse_gsd_levels
from sim.world.field_io import MAX_SEED


def parse_compute_time(text: str) -> float | None:
    """'measured' -> None (hover for the measured compute time), else fixed seconds >= 0."""
    if text == "measured":
        return None
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected 'measured' or a number of seconds, got {text!r}") from None
    if not (math.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(f"expected seconds >= 0, got {text!r}")
    return value


def parse_seed(text: str) -> int:
    """An integer 0 .. 2**32 - 1: every generator the seed reaches (numpy, scikit-learn) accepts those."""
    try:
        value = int(text, 10)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer 0 .. {MAX_SEED}, got {text!r}") from None
    if not 0 <= value <= MAX_SEED:
        raise argparse.ArgumentTypeError(f"expected an integer 0 .. {MAX_SEED}, got {text!r}")
    return value


def parse_gsd(text: str) -> float:
    """A finite GSD > 0 in cm/px (whether the vehicle can fly it is MissionConfig's check)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a GSD in cm/px, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected a finite GSD > 0 cm/px, got {text!r}")
    return value


def gsd_levels(text: str) -> tuple[float, ...]:
    try:
        return parse_gsd_levels(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def parse_region(text: str) -> tuple[float, float, float, float]:
    """'X0,Y0,X1,Y1' in metres (world frame: x east, y north, field from (0, 0))."""
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X0,Y0,X1,Y1 in metres, got {text!r}") from None
    if len(values) != 4:
        raise argparse.ArgumentTypeError(f"expected four numbers X0,Y0,X1,Y1, got {text!r}")
    if not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"expected four finite numbers X0,Y0,X1,Y1 (metres), got {text!r}")
    return values  # type: ignore[return-value]


def wind(text: str) -> tuple[float, float]:
    """'SPEED[:FROM_DEG]': W20 mean wind in m/s (Dryden gusts) and where it comes from (default 270, west)."""
    speed, _, direction = text.partition(":")
    try:
        values = (float(speed), float(direction) if direction else 270.0)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected SPEED[:FROM_DEG] (m/s, degrees), got {text!r}") from None
    if not all(math.isfinite(v) for v in values) or values[0] < 0:
        raise argparse.ArgumentTypeError(f"expected a speed >= 0 m/s and a finite direction, got {text!r}")
    return values
