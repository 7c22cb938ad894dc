"""The PLC's count of the supply tray, and which seedling it takes next (`cull.supply_order`).

"row-major" is the paper's: the tray's first cell not taken. "nearest" is the untaken cell that makes
the empty leg to it and the carry from it to the emptied cell quickest, by core.motion's move times with
X and Y moving together (ties to the lower index). A cell counts as taken once the jaw has lifted from
it, gripping or not: an empty supply cell is looked at once and skipped.
"""

from __future__ import annotations

from collections.abc import Callable

from core.tray import TraySpec

SUPPLY_ORDERS = ("row-major", "nearest")
Point = tuple[float, float]


class SupplyTray:
    """Which cells of the supply tray the PLC has taken, how many are left, of what size."""

    def __init__(self, spec: TraySpec) -> None:
        self.replace(spec)

    def replace(self, spec: TraySpec) -> None:
        self.spec = spec
        self.taken: set[int] = set()

    @property
    def remaining(self) -> int:
        return self.spec.cell_count - len(self.taken)

    @property
    def next_index(self) -> int:
        """The first cell not taken (the paper's row-major supply)."""
        return next((i for i in range(self.spec.cell_count) if i not in self.taken), self.spec.cell_count)

    @next_index.setter
    def next_index(self, index: int) -> None:
        """Count the cells before `index` as taken (an operator's count of a part-used tray)."""
        self.taken = set(range(min(index, self.spec.cell_count)))

    def untaken(self) -> list[int]:
        return [i for i in range(self.spec.cell_count) if i not in self.taken]

    def fits(self, spec: TraySpec) -> bool:
        return (self.spec.rows, self.spec.cols) == (spec.rows, spec.cols)

    def choose(self, order: str, cell_xy: Callable[[int], Point], fetch_s: Callable[[Point], float]) -> int:
        """The cell to take: row-major, or the one with the least fetch_s(its machine X/Y) (fetch and carry)."""
        if order not in SUPPLY_ORDERS:
            raise ValueError(f"supply order {order!r}: use one of {', '.join(SUPPLY_ORDERS)}")
        cells = self.untaken()
        if order == "row-major" or len(cells) == 1:
            return cells[0]
        return min(cells, key=lambda i: (fetch_s(cell_xy(i)), i))
