"""The IEEE Access paper's performance indicators (eqs. 2-6), written once.

The bench world scores trays against their truth, the host keeps them in its records and
the dashboard plots them: all three must compute exactly the same numbers, so the formulas
live here.

  Q1 = (S - S1) / S        culling success        S  failed (unqualified) cells to work
  Q2 = (S - S2) / S        replanting success     S1 culling failures, S2 replanting failures
  Q  = (S - S1 - S2) / S   overall success
  H  = (m - m1) / m        substrate breakage     m mass of the replanted plugs, m1 after replanting
  M  = N / P               survival after 3 days  N live replanted seedlings, P seedlings in the tray
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass


@dataclass(frozen=True)
class CullCounts:
    """What happened to the unqualified cells of one tray (or of many, summed)."""

    failed_cells: int  # S
    not_culled: int  # S1
    replant_failed: int  # S2

    def __post_init__(self) -> None:
        for name in ("failed_cells", "not_culled", "replant_failed"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0")
        if self.not_culled + self.replant_failed > self.failed_cells:
            raise ValueError("not_culled + replant_failed cannot exceed failed_cells")

    def __add__(self, other: CullCounts) -> CullCounts:
        return CullCounts(
            self.failed_cells + other.failed_cells,
            self.not_culled + other.not_culled,
            self.replant_failed + other.replant_failed,
        )

    @property
    def q1_pct(self) -> float | None:
        return _pct(self.failed_cells - self.not_culled, self.failed_cells)

    @property
    def q2_pct(self) -> float | None:
        return _pct(self.failed_cells - self.replant_failed, self.failed_cells)

    @property
    def q_pct(self) -> float | None:
        return _pct(self.failed_cells - self.not_culled - self.replant_failed, self.failed_cells)


def total(counts: Iterable[CullCounts]) -> CullCounts:
    result = CullCounts(0, 0, 0)
    for c in counts:
        result = result + c
    return result


def mean_pct(values: Iterable[float | None]) -> float | None:
    """The paper's 'Average' row: the mean of per-tray percentages (trays with nothing to do are left out)."""
    present = [v for v in values if v is not None]
    return sum(present) / len(present) if present else None


def breakage_pct(mass_before_g: float, mass_after_g: float) -> float | None:
    """H: share of the replanted plugs' substrate mass lost in handling."""
    if mass_before_g < 0 or mass_after_g < 0:
        raise ValueError("masses must be >= 0")
    return _pct(mass_before_g - mass_after_g, mass_before_g)


def survival_pct(alive: int, seedlings_in_tray: int) -> float | None:
    """M: live seedlings after three days over the seedlings in the tray."""
    if alive < 0 or seedlings_in_tray < 0 or alive > seedlings_in_tray:
        raise ValueError("need 0 <= alive <= seedlings_in_tray")
    return _pct(alive, seedlings_in_tray)


def accuracy_pct(correct: int, total_cells: int) -> float | None:
    return _pct(correct, total_cells)


def _pct(numerator: float, denominator: float) -> float | None:
    """None when there is nothing to measure (no failed cells): not 100 %, not 0 %."""
    if denominator == 0:
        return None
    return 100.0 * numerator / denominator
