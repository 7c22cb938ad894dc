"""The threshold classifier: empty / weak / healthy from the leaf area, against the operator's standard.

Fu et al. (Agronomy 2022) set the qualified-seedling standard per crop and age in pixels of
leaf area (2500, 4500, 4800 px at 0.36 mm/px for lettuce at 17, 20, 22 days, i.e. about
324, 583, 622 mm^2). Here the standard is in mm^2 so it holds at any camera resolution; left at
0 it defaults to fractions of the cell opening, which hold for any tray size. Below the weak
standard a cell is empty (no seedling worth the name), below the healthy standard weak.

The confidence is the probability of the chosen class under a logistic on log area around
each standard: a cell at a standard is 50/50, one a factor e^(2*softness) away about 88 %.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from core.config import ClassifierConfig


@dataclass(frozen=True)
class ThresholdStandard:
    weak_mm2: float  # below: empty
    healthy_mm2: float  # at or above: healthy
    softness: float  # width of the uncertain band, in natural-log units of area

    @classmethod
    def from_config(cls, config: ClassifierConfig, cell_area_mm2: float) -> ThresholdStandard:
        weak = config.weak_area_mm2 or config.weak_area_fraction * cell_area_mm2
        healthy = config.healthy_area_mm2 or config.healthy_area_fraction * cell_area_mm2
        return cls(weak, max(weak, healthy), config.confidence_softness)

    def classify(self, leaf_area_mm2: float) -> tuple[str, float, dict[str, float]]:
        """(class, confidence, probabilities of every class)."""
        at_least_weak = self._above(leaf_area_mm2, self.weak_mm2)
        at_least_healthy = self._above(leaf_area_mm2, self.healthy_mm2)
        probabilities = {
            "empty": 1.0 - at_least_weak,
            "weak": max(0.0, at_least_weak - at_least_healthy),
            "healthy": at_least_healthy,
        }
        if leaf_area_mm2 < self.weak_mm2:
            cls = "empty"
        elif leaf_area_mm2 < self.healthy_mm2:
            cls = "weak"
        else:
            cls = "healthy"
        return cls, probabilities[cls], probabilities

    def _above(self, area_mm2: float, standard_mm2: float) -> float:
        if standard_mm2 <= 0:
            return 1.0
        # areas far below a standard (0 included) sit at a floor of 1 % of it
        ratio = math.log(max(area_mm2, 0.01 * standard_mm2) / standard_mm2)
        return 1.0 / (1.0 + math.exp(-ratio / max(self.softness, 1e-6)))

