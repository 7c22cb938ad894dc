"""The supply table: a tray of healthy seedlings the jaw replants from, swapped when emptied.

The PLC takes supply cells row-major from row 1 and counts them itself; the world only knows
which cells still hold a seedling. When the last one is taken the emulated operator swaps the
tray after `replace_s` (the table is empty for a moment, which supply_present shows), or the
lab interface does it at once. The PLC still needs the host's 'supply tray replaced' command,
as on the real machine.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from conveyor.placement import Pose
from core.config import MachineConfig
from core.tray import TraySpec
from scene import CellTruth, random_truth

SWAP_S = 2.0  # the table stands empty this long while the operator swaps trays


@dataclass
class SupplyTray:
    serial: int
    spec: TraySpec
    pose: Pose
    cells: list[CellTruth | None]  # None: taken

    @property
    def remaining(self) -> int:
        return sum(c is not None for c in self.cells)


class SupplyTable:
    def __init__(self, config: MachineConfig, spec: TraySpec, rng: np.random.Generator, *, replace_s: float) -> None:
        self.config, self.spec, self.rng, self.replace_s = config, spec, rng, replace_s
        self.serial = 0
        self.tray: SupplyTray | None = None
        self.removed_by_fault = False
        self._empty_since_s: float | None = None
        self._swap_until_s: float | None = None
        self.trays_used = 0
        self.replace()

    @property
    def present(self) -> bool:
        return self.tray is not None and not self.removed_by_fault

    def replace(self) -> SupplyTray:
        """A fresh tray of healthy seedlings, placed against the table's stops."""
        self.serial += 1
        if self.tray is not None:
            self.trays_used += 1
        frame = self.config.supply.frame(self.spec, self.config.tray)
        truth = random_truth(self.spec, self.rng, unqualified_fraction=0.0, crossing_rate=0.0)
        self.tray = SupplyTray(self.serial, self.spec, Pose.of_frame(frame), list(truth))
        self._empty_since_s = self._swap_until_s = None
        return self.tray

    def step(self, now_s: float) -> None:
        """The emulated operator: swap an emptied tray after replace_s."""
        if self._swap_until_s is not None:
            if now_s >= self._swap_until_s:
                self.replace()
            return
        if self.tray is None or self.tray.remaining or not self.replace_s:
            self._empty_since_s = None
            return
        if self._empty_since_s is None:
            self._empty_since_s = now_s
        elif now_s - self._empty_since_s >= self.replace_s:
            self.tray = None
            self._swap_until_s = now_s + SWAP_S

    def summary(self) -> dict:
        tray = self.tray
        return {
            "present": self.present,
            "serial": tray.serial if tray else None,
            "spec": self.spec.name,
            "remaining": tray.remaining if tray else 0,
            "trays_used": self.trays_used,
        }
