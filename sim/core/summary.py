"""What an image says about its region, as the decision rules read it: predicted class shares and
how sure the network was. Computed by the conductor from the network's labels and confidences,
without ground truth, so the same summary exists in the offline initialisation and in flight."""
from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class RegionSummary:
    """Shares of the region's pixels predicted crop and weed, and the mean uncertainty
    (1 - the softmax margin of the best class over the second), each in [0, 1]."""

    crop: float
    weed: float
    uncertainty: float = 0.0

    def __post_init__(self) -> None:
        for name in ("crop", "weed", "uncertainty"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and -1e-9 <= v <= 1 + 1e-9):
                raise ValueError(f"RegionSummary.{name} must be a share in [0, 1], got {v!r}")
        if self.crop + self.weed > 1 + 1e-9:
            raise ValueError(f"RegionSummary: crop + weed must be <= 1, got {self.crop} + {self.weed}")

    @property
    def sigma(self) -> float:
        """The vegetation ratio of the paper: crop and weed together."""
        return self.crop + self.weed
