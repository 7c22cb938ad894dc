"""The travel-time tour of a job's cells: the paper's row-major order, or an optimized one.

Each culled cell costs one tour: head over the cell (empty jaw) -> pull the plug -> over the
discard box (carrying) -> next supply cell (empty) -> back to the emptied cell (carrying). The
supply tray is taken row-major here whatever the order, so the k-th cell worked gets the k-th supply
seedling; the Z moves and the discard leg are the same in any order. What an order changes is
the empty move from one worked cell to the next and the carrying move from the k-th supply
cell to the k-th cell, so those are what the optimizer minimises: a nearest-neighbour start,
then 2-opt (segment reversal) with the exact change in cost, until no reversal helps.

Move times use the axes' trapezoidal profile (core.motion.trapezoid_s, the PLC's own model)
with X and Y moving together, as the sequencer moves them: an estimate for choosing an order.
It lives in core because two users need it: the host plans each job with it (host.path, which then
refines the tour on the PLC's whole cycle), and the operating-point model (core.operating_point)
works its sampled trays in the order the host would, so that its prediction times the tours the PLC works.
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from core.config import MachineConfig
from core.motion import xy_move_s
from core.teach import TrayFrame
from core.tray import TraySpec

ORDERS = ("row-major", "optimized")
Point = tuple[float, float]


@dataclass(frozen=True)
class AxisMotion:
    accel_mm_s2: float
    travel_speed_mm_s: float  # empty jaw
    carry_speed_mm_s: float  # jaw holding a plug


@dataclass(frozen=True)
class Motion:
    x: AxisMotion
    y: AxisMotion

    @classmethod
    def from_config(cls, config: MachineConfig, *, x_speed_mm_s: float | None = None,
                    y_speed_mm_s: float | None = None) -> Motion:
        """Carry speeds default to the configured working speeds; give the applied ones when the PLC reports them."""
        ax, ay = config.axes.x, config.axes.y
        return cls(
            AxisMotion(ax.accel_mm_s2, ax.travel_speed_mm_s, x_speed_mm_s or ax.working_speed_mm_s),
            AxisMotion(ay.accel_mm_s2, ay.travel_speed_mm_s, y_speed_mm_s or ay.working_speed_mm_s),
        )

    def move_s(self, a: Point, b: Point, *, carrying: bool) -> float:
        speeds = (self.x.carry_speed_mm_s, self.y.carry_speed_mm_s) if carrying else \
            (self.x.travel_speed_mm_s, self.y.travel_speed_mm_s)
        return xy_move_s(a, b, speeds, (self.x.accel_mm_s2, self.y.accel_mm_s2))


@dataclass(frozen=True)
class Layout:
    """Where the cells, the supply seedlings and the discard box are in machine X/Y."""

    work: TrayFrame
    supply: TrayFrame
    discard_xy: Point
    supply_next: int = 0  # row-major index of the next supply seedling (cells - supply_remaining)
    start_xy: Point | None = None  # where the head is when the job starts (None: over the first cell)

    @classmethod
    def from_config(cls, config: MachineConfig, spec: TraySpec, *, supply_spec: TraySpec | None = None,
                    supply_next: int = 0, start_xy: Point | None = None) -> Layout:
        supply_spec = supply_spec or spec
        return cls(
            work=config.work_station.frame(spec, config.tray),
            supply=config.supply.frame(supply_spec, config.tray),
            discard_xy=(config.discard.x_mm, config.discard.y_mm),
            supply_next=supply_next,
            start_xy=start_xy,
        )

    def cell_xy(self, index: int) -> Point:
        cell = self.work.spec.cell_at(index)
        return self.work.machine_xy(cell.row, cell.col)

    def supply_xy(self, k: int) -> Point:
        """The k-th seedling taken in this job (a fresh supply tray starts again at its first cell)."""
        spec = self.supply.spec
        cell = spec.cell_at((self.supply_next + k) % spec.cell_count)
        return self.supply.machine_xy(cell.row, cell.col)


def row_major(cells: Iterable[int]) -> list[int]:
    return sorted(set(cells))


def plan(cells: Iterable[int], order: str, layout: Layout, motion: Motion) -> list[int]:
    """The cells in the order the job should work them."""
    if order not in ORDERS:
        raise ValueError(f"unknown path order {order!r}; choose one of {', '.join(ORDERS)}")
    base = row_major(cells)
    if order == "row-major" or len(base) < 3:
        return base
    cost = _Costs(base, layout, motion)
    tour = _two_opt(cost, _nearest_neighbour(cost))
    candidate = [base[i] for i in tour]
    # never worse than the paper's order
    return candidate if tour_s(candidate, layout, motion) < tour_s(base, layout, motion) else base


def tour_s(order: Sequence[int], layout: Layout, motion: Motion) -> float:
    """Estimated X/Y travel time of the whole job in this order (Z moves and jaw times excluded)."""
    total = 0.0
    here = layout.start_xy
    for k, index in enumerate(order):
        cell = layout.cell_xy(index)
        supply = layout.supply_xy(k)
        if here is not None:
            total += motion.move_s(here, cell, carrying=False)
        total += motion.move_s(cell, layout.discard_xy, carrying=True)
        total += motion.move_s(layout.discard_xy, supply, carrying=False)
        total += motion.move_s(supply, cell, carrying=True)
        here = cell
    return total


class _Costs:
    """The order-dependent costs as matrices over the n cells (node n is the start position)."""

    def __init__(self, cells: list[int], layout: Layout, motion: Motion):
        n = len(cells)
        xy = [layout.cell_xy(i) for i in cells]
        self.n = n
        self.travel = np.zeros((n + 1, n + 1))
        for a in range(n):
            for b in range(a + 1, n):
                self.travel[a, b] = self.travel[b, a] = motion.move_s(xy[a], xy[b], carrying=False)
        if layout.start_xy is not None:
            for b in range(n):
                self.travel[n, b] = self.travel[b, n] = motion.move_s(layout.start_xy, xy[b], carrying=False)
        # supply[k, c]: carrying the k-th supply seedling to cell c
        supply = [layout.supply_xy(k) for k in range(n)]
        self.supply = np.array([[motion.move_s(s, p, carrying=True) for p in xy] for s in supply])

    def total(self, tour: Sequence[int]) -> float:
        prev = [self.n, *tour[:-1]]
        return float(self.travel[prev, list(tour)].sum() + self.supply[np.arange(len(tour)), list(tour)].sum())


def _nearest_neighbour(cost: _Costs) -> list[int]:
    left = set(range(cost.n))
    tour: list[int] = []
    here = cost.n
    while left:
        k = len(tour)
        best = min(left, key=lambda c: (cost.travel[here, c] + cost.supply[k, c], c))
        tour.append(best)
        left.remove(best)
        here = best
    return tour


def _two_opt(cost: _Costs, tour: list[int], budget_s: float = 1.0) -> list[int]:
    """Best-improvement 2-opt: reversing positions i..j changes two travel edges and the supply
    assignment of every position in between (an anti-diagonal sum), all evaluated in numpy.
    A huge job (hundreds of culls) stops improving after `budget_s`: the host must not hold the
    tray waiting for the planner."""
    n = len(tour)
    order = np.array(tour)
    deadline = time.monotonic() + budget_s
    while time.monotonic() < deadline:
        a = cost.supply[:, order]  # a[p, q]: supply seedling p to the cell at position q
        diag_cum = np.concatenate(([0.0], np.cumsum(np.diagonal(a))))
        best = (-1e-9, -1, -1)
        for i in range(n - 1):
            sub = a[i:, i:]
            m = sub.shape[0]
            anti = np.bincount(_anti_index(m).ravel(), weights=sub.ravel(), minlength=2 * m - 1)[:m]
            js = np.arange(i + 1, n)
            supply_delta = anti[1:] - (diag_cum[js + 1] - diag_cum[i])
            prev = order[i - 1] if i > 0 else cost.n
            nxt = np.append(order[js[:-1] + 1], -1)
            first = order[i]
            travel_delta = cost.travel[prev, order[js]] - cost.travel[prev, first]
            has_next = nxt >= 0
            travel_delta[has_next] += cost.travel[first, nxt[has_next]] - cost.travel[order[js[has_next]], nxt[has_next]]
            delta = supply_delta + travel_delta
            k = int(np.argmin(delta))
            if delta[k] < best[0]:
                best = (float(delta[k]), i, int(js[k]))
        if best[1] < 0:
            break
        _, i, j = best
        order[i : j + 1] = order[i : j + 1][::-1].copy()
    return order.tolist()


_ANTI_CACHE: dict[int, np.ndarray] = {}


def _anti_index(m: int) -> np.ndarray:
    """Index of each element's anti-diagonal (t + u) in an m x m block."""
    grid = _ANTI_CACHE.get(m)
    if grid is None:
        t = np.arange(m)
        grid = _ANTI_CACHE[m] = t[:, None] + t[None, :]
    return grid
