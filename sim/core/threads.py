"""OpenMP threads that wait without spinning, set before torch is imported.

PyTorch's default lets a thread that finished its share of a layer spin while it waits for its
partner. When another process holds one of the cores, the partner is descheduled and the
spinner burns the other core meanwhile: on 2 cores with one busy sibling process, segmenting one
480 x 360 image took 1.26 s instead of 80 ms (measured here). OMP_WAIT_POLICY=PASSIVE makes
waiting threads sleep. libgomp reads the policy once, when torch loads it, so the project's
packages set it on import (sim/__init__.py, perception/__init__.py), unless the user chose one.
"""
from __future__ import annotations

import os
import sys
import warnings

POLICY = "PASSIVE"


def prefer_passive_openmp() -> None:
    """Set OMP_WAIT_POLICY=PASSIVE unless set; warn if torch is already loaded without it."""
    if "OMP_WAIT_POLICY" in os.environ:
        return
    if "torch" in sys.modules:
        warnings.warn("torch was imported before the simulator: OpenMP threads keep spinning while they wait, which is "
                      "slow on a loaded machine (set OMP_WAIT_POLICY=PASSIVE before importing torch)",
                      RuntimeWarning, stacklevel=3)
    os.environ["OMP_WAIT_POLICY"] = POLICY
