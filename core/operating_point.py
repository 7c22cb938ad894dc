"""The operating point that pays: the X/Z speeds and picking depth with the most good replacements per hour.

The paper chose its optimum (230 mm/s, 130 mm/s, 40 mm at 61 % moisture) to maximise the
success of one pick (eq. 1). What a nursery buys is bad cells made good per hour, and with the
host's re-image and retry loop a faster, slightly less sure cycle may pay more — or less.
This model puts the three pieces together for one tray size and moisture:

- pick success per attempt: eq. 1 times the per-cell-size factors for culling and replanting
  (core.pick_model, the same draws the bench world makes), so first-pass Q = cull x replant;
- the cycle's time: core.cycle_model (the PLC's step table with its real profiles and blends);
- the PLC's own retries within a job (`pick.cull_retries`, `pick.replant_retries`): a plug that
  stayed in its cell is gripped again at once (release, descend, close, lift), a seedling the jaw
  lost on the way (the PLC sees it: `PickPhysics.dropped_share` of the replant failures) is
  replaced by another from the supply; so first-pass Q is the first job's, retries included;
- the retry loop: every failed cell is worked again in each of `cull.verify_rounds` rounds, at
  one more cycle, and each job is followed by a re-image (`reimage_s`).

Good replacements per hour = bad cells made good / (cycles + re-images) x 3600, for trays with
`conveyor.bench.unqualified_pct` of their cells bad. The search stays inside the ranges the paper
measured (eq. 1's factors; a moisture outside them is clamped and said so) and keeps first-pass
Q at or above a floor: by default the paper optimum's Q less 2 points. A point on the edge of
the measured range is named: the true optimum may lie beyond what was measured.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from core.config import MachineConfig
from core.cycle_model import CycleModel, Working
from core.pick_model import FACTORS, OPERATING_POINT, PickPhysics, predicted_success_pct
from core.tray import TraySpec

DEFAULT_REIMAGE_S = 1.5  # a re-image at the work station: camera, transfer and analysis
Q_FLOOR_MARGIN_PCT = 2.0
X_STEP_MM_S, Z_STEP_MM_S, DEPTH_STEP_MM = 10.0, 10.0, 1.0
REFINE = 40  # candidates of the separable estimate timed exactly


@dataclass(frozen=True)
class Evaluation:
    """One operating point, predicted."""

    x_speed_mm_s: float
    z_speed_mm_s: float
    depth_mm: float
    moisture_pct: float
    success_pct: float  # eq. 1, one pick
    cull_pct: float  # per attempt, with the cell-size factor
    replant_pct: float
    cycle_s: float  # one cull-discard-replant cycle, every grip holding
    first_pass_q_pct: float
    verified_q_pct: float  # after the retry rounds
    good_per_hour: float
    clamped: tuple[str, ...] = ()  # factors outside the paper's measured range, clamped to it

    def as_dict(self) -> dict:
        return {k: (round(v, 3) if isinstance(v, float) else v) for k, v in self.__dict__.items()}


@dataclass(frozen=True)
class Plan:
    spec: str
    paper: Evaluation
    best: Evaluation
    q_floor_pct: float
    at_range_edge: tuple[str, ...]  # factors of the best point on the edge of the measured range
    notes: tuple[str, ...] = field(default=())

    @property
    def gain(self) -> float:
        return self.best.good_per_hour / self.paper.good_per_hour if self.paper.good_per_hour else float("nan")

    def as_dict(self) -> dict:
        return {"tray": self.spec, "paper": self.paper.as_dict(), "best": self.best.as_dict(),
                "q_floor_pct": round(self.q_floor_pct, 2), "gain": round(self.gain, 3),
                "at_range_edge": list(self.at_range_edge), "notes": list(self.notes)}


class OperatingPointModel:
    """Predictions for one machine, tray size and moisture."""

    def __init__(self, config: MachineConfig, spec: TraySpec, moisture_pct: float | None = None, *,
                 reimage_s: float = DEFAULT_REIMAGE_S, rounds: int | None = None, motion: str | None = None,
                 supply_order: str | None = None) -> None:
        self.config, self.spec = config, spec
        self.moisture_pct = config.pick.substrate_moisture_pct if moisture_pct is None else moisture_pct
        self.reimage_s = reimage_s
        self.rounds = config.cull.verify_rounds if rounds is None else rounds
        self.motion, self.supply_order = motion, supply_order
        self.physics = PickPhysics(0)
        n = max(1, round(spec.cell_count * config.conveyor.bench.unqualified_pct / 100))
        rng = np.random.default_rng(0)
        self.cells = sorted(int(i) for i in rng.choice(spec.cell_count, size=min(n, spec.cell_count), replace=False))
        park = (config.axes.park_x_mm, config.axes.park_y_mm, 0.0)
        self.start = park

    # ---- pieces ----------------------------------------------------------------------------------
    def cycle_s(self, working: Working) -> float:
        """The mean cycle over a whole supply tray's life: the same trays one after another, the supply tray's
        count carried over from tray to tray (a fresh supply tray once it is used up), each tray's job from the park.
        One tray alone would always take the first (row-major) or the nearest seedlings of a full supply tray,
        which is quicker than the long run: every supply cell is used once per supply tray, whatever the order."""
        model = CycleModel(self.config, self.spec, working, motion=self.motion, supply_order=self.supply_order)
        taken: set[int] = set()
        cycles: list[float] = []
        for _ in range(-(-self.spec.cell_count // len(self.cells))):
            cycles += model.job_s(self.cells, start=self.start, taken=taken)
        return sum(cycles) / len(cycles)

    def evaluate(self, x_speed_mm_s: float, z_speed_mm_s: float, depth_mm: float, *,
                 cycle_s: float | None = None) -> Evaluation:
        args = (self.spec, x_speed_mm_s, z_speed_mm_s, depth_mm, self.moisture_pct)
        prediction = predicted_success_pct(x_speed_mm_s, z_speed_mm_s, depth_mm, self.moisture_pct)
        c = self.physics.cull_probability(*args)
        r = self.physics.replant_probability(*args)
        if cycle_s is None:
            cycle_s = self.cycle_s(Working(x_speed_mm_s, z_speed_mm_s, depth_mm))
        q_job, attempt_s = self._in_job(c, r, cycle_s, Working(x_speed_mm_s, z_speed_mm_s, depth_mm))
        q1, verified, good_per_hour = self._retry_loop(q_job, attempt_s)
        return Evaluation(x_speed_mm_s, z_speed_mm_s, depth_mm, self.moisture_pct, prediction.success_pct, 100 * c,
                          100 * r, cycle_s, 100 * q1, 100 * verified, good_per_hour, prediction.clamped)

    def _in_job(self, c: float, r: float, cycle_s: float, working: Working) -> tuple[float, float]:
        """(success of one bad cell in one job, that job's seconds per bad cell) with the PLC's own retries:
        cull attempts until the plug comes out (at most 1 + cull_retries), then seedlings until one arrives
        in the jaw (at most 1 + replant_retries; one that falls over as it is planted is seen by the re-image only)."""
        pick = self.config.pick
        if pick.cull_retries == 0 and pick.replant_retries == 0:
            return c * r, cycle_s
        cull_fail = 1.0 - c
        c_job = 1.0 - cull_fail ** (pick.cull_retries + 1)
        extra_culls = sum(cull_fail**k for k in range(1, pick.cull_retries + 1))
        lost = (1.0 - r) * self.physics.dropped_share  # the jaw arrives empty: the PLC fetches another
        r_job = r * sum(lost**k for k in range(pick.replant_retries + 1))
        extra_fetches = c_job * sum(lost**k for k in range(1, pick.replant_retries + 1))
        model = CycleModel(self.config, self.spec, working, motion=self.motion, supply_order=self.supply_order)
        regrip_s, refetch_s = model.retry_s(self.cells)
        return c_job * r_job, cycle_s + extra_culls * regrip_s + extra_fetches * refetch_s

    def _retry_loop(self, q: float, cycle_s: float) -> tuple[float, float, float]:
        """(first-pass Q, Q after the rounds, good per hour) for success q per attempt."""
        n = len(self.cells)
        fail = 1.0 - q
        attempts = sum(fail**k for k in range(self.rounds + 1))  # per bad cell
        verified = 1.0 - fail ** (self.rounds + 1)
        jobs_after_first = sum(1.0 - (1.0 - fail**k) ** n for k in range(1, self.rounds + 1))
        images = (1.0 + jobs_after_first) if self.rounds > 0 else 0.0
        work_s = n * attempts * cycle_s + images * self.reimage_s
        return q, verified, 3600.0 * n * verified / work_s

    # ---- the search ------------------------------------------------------------------------------
    def paper(self) -> Evaluation:
        """The paper's optimum on this tray (its 40 mm depth no deeper than the cells)."""
        p = OPERATING_POINT
        return self.evaluate(p["x_speed_mm_s"], p["z_speed_mm_s"], min(p["depth_mm"], self.spec.depth_mm))

    def best(self, q_floor_pct: float | None = None) -> Plan:
        paper = self.paper()
        floor = paper.first_pass_q_pct - Q_FLOOR_MARGIN_PCT if q_floor_pct is None else q_floor_pct
        xs, zs, depths = self._grid()
        a0, b0 = OPERATING_POINT["x_speed_mm_s"], OPERATING_POINT["z_speed_mm_s"]
        candidates = []
        d0 = min(OPERATING_POINT["depth_mm"], self.spec.depth_mm)
        # feasible by success alone first (cheap); time only the speeds and depths that some feasible point uses,
        # each factor alone about the paper's point (separable: the best candidates are refined exactly below)
        feasible = {depth: [(x, z) for x in xs for z in zs if self.evaluate(x, z, depth, cycle_s=1.0).first_pass_q_pct >= floor - 1e-9]
                    for depth in depths}
        both = self.cycle_s(Working(a0, b0, d0))
        along_x = {x: self.cycle_s(Working(x, b0, d0)) for x in sorted({x for p in feasible.values() for x, _ in p})}
        along_z = {z: self.cycle_s(Working(a0, z, d0)) for z in sorted({z for p in feasible.values() for _, z in p})}
        along_d = {d: self.cycle_s(Working(a0, b0, d)) for d, p in feasible.items() if p}
        for depth, points in feasible.items():
            for x, z in points:
                estimate = along_x[x] + along_z[z] + along_d[depth] - 2 * both
                candidates.append(self.evaluate(x, z, depth, cycle_s=estimate))
        if not candidates:
            return Plan(self.spec.name, paper, paper, floor, (), ("no point of the measured range reaches the Q floor",))
        candidates.sort(key=lambda e: -e.good_per_hour)
        exact = [self.evaluate(e.x_speed_mm_s, e.z_speed_mm_s, e.depth_mm) for e in candidates[:REFINE]]
        best = max([*exact, paper] if paper.first_pass_q_pct >= floor else exact, key=lambda e: e.good_per_hour)
        return Plan(self.spec.name, paper, best, floor, self._edges(best, xs, zs, depths), self._notes(best))

    def _grid(self) -> tuple[list[float], list[float], list[float]]:
        fx, fz, fd = FACTORS[0], FACTORS[1], FACTORS[2]
        axes = self.config.axes
        x_high = min(fx.high, axes.x.max_speed_mm_s, axes.y.max_speed_mm_s)
        z_high = min(fz.high, axes.z.max_speed_mm_s)
        d_high = min(fd.high, self.spec.depth_mm)
        xs = list(np.arange(fx.low, x_high + 1e-9, X_STEP_MM_S))
        zs = list(np.arange(fz.low, z_high + 1e-9, Z_STEP_MM_S))
        depths = list(np.arange(fd.low, d_high + 1e-9, DEPTH_STEP_MM)) or [d_high]
        return [float(v) for v in xs], [float(v) for v in zs], [float(v) for v in depths]

    def _edges(self, best: Evaluation, xs, zs, depths) -> tuple[str, ...]:
        edges = []
        for name, value, grid in (("x_speed_mm_s", best.x_speed_mm_s, xs), ("z_speed_mm_s", best.z_speed_mm_s, zs),
                                  ("depth_mm", best.depth_mm, depths)):
            if value in (grid[0], grid[-1]):
                edges.append(name)
        return tuple(edges)

    def _notes(self, best: Evaluation) -> tuple[str, ...]:
        notes = []
        if self.spec.depth_mm < OPERATING_POINT["depth_mm"]:
            notes.append(f"the paper's 40 mm picking depth is deeper than these {self.spec.depth_mm:g} mm cells: "
                         f"both points use at most {self.spec.depth_mm:g} mm")
        if best.clamped:
            notes.append(f"clamped to the paper's measured range: {', '.join(best.clamped)} "
                         f"(moisture {self.moisture_pct:g} % lies outside 44 .. 66 %)" if "moisture_pct" in best.clamped
                         else f"clamped to the paper's measured range: {', '.join(best.clamped)}")
        return tuple(notes)


def plan_speeds(config: MachineConfig, spec: TraySpec, moisture_pct: float | None = None, **kwargs) -> Plan:
    return OperatingPointModel(config, spec, moisture_pct, **kwargs).best()
