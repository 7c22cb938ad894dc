"""The order in which a job works its cells, as the host sends it: row-major, or optimized.

The travel-time tour (core.tour: nearest neighbour, then 2-opt on the X/Y moves) is where an optimized
order starts; the host then times whole jobs with the PLC's own cycle (core.cycle_model: blended motion,
the supply choice, the discard box) and keeps whichever order is quickest on those real cycle times.
The saving reported in the notes is measured on the emulator, not taken from here.
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Sequence

from core.config import MachineConfig
from core.cycle_model import CycleModel, Working
from core.tour import Layout, Motion, Point, plan, row_major
from core.tray import TraySpec


def plan_job(config: MachineConfig, spec: TraySpec, cells: Iterable[int], order: str, *, supply_remaining: int,
             head_xy: Point, x_speed_mm_s: float | None = None, y_speed_mm_s: float | None = None,
             z_speed_mm_s: float | None = None, depth_mm: float | None = None) -> list[int]:
    """The order for a job as the PLC reports itself: the supply seedlings left (the supply tray is of the job's
    size, the PLC refuses another), where the head is, the working speeds in force.

    "optimized" then times whole jobs with the PLC's own cycle (core.cycle_model: blended motion, the supply
    choice, the discard box) and keeps whichever of row-major, the travel-time tour and its 2-opt refinement
    on those real cycle times is quickest."""
    supply_next = max(0, spec.cell_count - supply_remaining)
    layout = Layout.from_config(config, spec, supply_next=supply_next, start_xy=head_xy)
    motion = Motion.from_config(config, x_speed_mm_s=x_speed_mm_s, y_speed_mm_s=y_speed_mm_s)
    tour = plan(cells, order, layout, motion)
    if order != "optimized" or len(tour) < 3:
        return tour
    a = config.axes
    working = Working(x_speed_mm_s or a.x.working_speed_mm_s, z_speed_mm_s or a.z.working_speed_mm_s,
                      depth_mm or config.pick.picking_depth_mm, y_speed_mm_s or a.y.working_speed_mm_s)
    return refine_by_cycle(tour, CycleModel(config, spec, working), start=(head_xy[0], head_xy[1], 0.0),
                           taken=set(range(supply_next)))


def refine_by_cycle(tour: Sequence[int], model: CycleModel, *, start: tuple[float, float, float], taken: set[int],
                    budget_s: float = 0.5) -> list[int]:
    """2-opt on the cycle model's job time, never worse than row-major or the tour given; stops after budget_s."""

    def job_s(order: Sequence[int]) -> float:
        return sum(model.job_s(order, start=start, taken=set(taken)))  # a copy: job_s counts the supply used in place

    best = min((list(tour), row_major(tour)), key=job_s)
    best_s = job_s(best)
    deadline = time.monotonic() + budget_s
    improved = True
    while improved and time.monotonic() < deadline:
        improved = False
        for i in range(len(best) - 1):
            for j in range(i + 1, len(best)):
                candidate = best[:i] + best[i : j + 1][::-1] + best[j + 1 :]
                t = job_s(candidate)
                if t < best_s - 1e-9:
                    best, best_s, improved = candidate, t, True
                if time.monotonic() >= deadline:
                    return best
    return best
