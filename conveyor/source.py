"""Where the bench world's trays come from: a seeded nursery, or a scripted list.

A tray plan is everything the world needs to put a tray on the belt: its spec, substrate
moisture, material and per-cell truth (scene.CellTruth, row-major). The seeded source draws
the truth as a nursery sows it (scene.random_truth: about 15 % empty or weak cells by default,
as the paper's trays had); a scripted source replays exact trays for tests and scenarios,
written as one letter per cell (H healthy, W weak, E empty, F a fallen seedling).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from core.config import BenchWorldConfig
from core.errors import UserError
from core.tray import TraySpec
from scene import CellTruth, random_truth
from scene.truth import healthy_size_frac

CELL_LETTERS = {"H": "healthy", "W": "weak", "E": "empty", "F": "fallen"}


class SourceError(UserError):
    """A tray description that cannot be fed; the message names the tray and the field."""


@dataclass(frozen=True)
class TrayPlan:
    spec: TraySpec
    truth: tuple[CellTruth, ...]
    moisture_pct: float = 61.0
    material: str = "black_plastic"
    feed_at_s: float = 0.0  # earliest emulated time at the infeed
    label: str = ""

    def __post_init__(self) -> None:
        if len(self.truth) != self.spec.cell_count:
            raise SourceError(f"tray {self.label or self.spec.name}: {len(self.truth)} cell truths for {self.spec.cell_count} cells")
        if not 0 <= self.moisture_pct <= 100:
            raise SourceError(f"tray {self.label or self.spec.name}: moisture_pct {self.moisture_pct:g} outside 0..100")


class TraySource(Protocol):
    def next_tray(self, now_s: float) -> TrayPlan | None:
        """The next tray once it may be fed at now_s; None while there is none (yet)."""
        ...

    @property
    def exhausted(self) -> bool: ...


class SeededTraySource:
    """Trays drawn from a seeded distribution, `count` of them (0 = no end), at most one per interval_s."""

    def __init__(self, spec: TraySpec, rng: np.random.Generator, bench: BenchWorldConfig | None = None, *,
                 count: int | None = None) -> None:
        self.spec, self.rng = spec, rng
        self.bench = bench or BenchWorldConfig()
        self.count = self.bench.trays if count is None else count
        self.fed = 0
        self._next_at_s = 0.0

    @property
    def exhausted(self) -> bool:
        return bool(self.count) and self.fed >= self.count

    def next_tray(self, now_s: float) -> TrayPlan | None:
        if self.exhausted or now_s < self._next_at_s:
            return None
        b = self.bench
        truth = random_truth(self.spec, self.rng, unqualified_fraction=b.unqualified_pct / 100,
                             stage_days=(b.stage_days_min, b.stage_days_max), crossing_rate=b.crossing_rate)
        moisture = float(np.clip(self.rng.normal(b.moisture_pct, b.moisture_sd_pct), 0, 100))
        self.fed += 1
        self._next_at_s = now_s + b.feed_interval_s
        return TrayPlan(self.spec, tuple(truth), moisture, b.material, label=f"seeded-{self.fed}")


class ScriptedTraySource:
    """Exactly these trays, in order, each not before its feed_at_s."""

    def __init__(self, plans: Iterable[TrayPlan]) -> None:
        self.plans = list(plans)
        self._next = 0

    @property
    def exhausted(self) -> bool:
        return self._next >= len(self.plans)

    def next_tray(self, now_s: float) -> TrayPlan | None:
        if self.exhausted or now_s < self.plans[self._next].feed_at_s:
            return None
        self._next += 1
        return self.plans[self._next - 1]


def truth_from_letters(spec: TraySpec, letters: str, rng: np.random.Generator, *, what: str = "tray") -> tuple[CellTruth, ...]:
    """Row-major cell letters (spaces, '/' and newlines between rows are ignored) -> cell truths.

    The seedlings themselves (size, pose, colour) are drawn from rng, so a scripted tray still
    looks like a real one; only the class of each cell is fixed."""
    compact = "".join(ch for ch in letters.upper() if not ch.isspace() and ch != "/")
    if len(compact) != spec.cell_count:
        raise SourceError(f"{what}: cells gives {len(compact)} letters for a {spec.rows}x{spec.cols} tray ({spec.cell_count} cells)")
    bad = sorted({ch for ch in compact if ch not in CELL_LETTERS})
    if bad:
        raise SourceError(f"{what}: cells has unknown letter(s) {''.join(bad)}; use H healthy, W weak, E empty, F fallen")
    # Start from a sown tray with nothing unqualified, then set the scripted classes.
    grown = random_truth(spec, rng, unqualified_fraction=0.0, crossing_rate=0.0)
    reference = random_truth(spec, rng, unqualified_fraction=1.0, weak_share=1.0, crossing_rate=0.0, species=grown[0].species)
    cells = []
    for letter, healthy, weak in zip(compact, grown, reference, strict=True):
        kind = CELL_LETTERS[letter]
        if kind == "healthy":
            cells.append(healthy)
        elif kind == "empty":
            cells.append(CellTruth.empty(species=healthy.species))
        elif kind == "weak":
            cells.append(weak.replace(fallen=False))
        else:
            cells.append(healthy.replace(cls="weak", fallen=True, size_frac=healthy_size_frac(healthy.stage_days)))
    return tuple(cells)
