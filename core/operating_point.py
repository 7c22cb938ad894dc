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
- the retry loop: every failed cell is worked again in each of `cull.verify_rounds` rounds, and each
  job is followed by a re-image (`reimage_s`); a plug that stayed put cost only its pulls, and a cavity
  left with no plug (its seedlings lost on the way) comes back as a replant-only cycle;
- the cycle is timed over trays whose bad cells lie where the bench world's do, every cell alike
  (`sampled_trays`), each tray's cells in the order `cull.path_order` works them (core.tour's travel-time tour
  for "optimized": the host's plan before it refines it on the PLC's cycle, which changes the mean cycle by
  well under 0.1 %).

Good replacements per hour = bad cells made good / (cycles + re-images) x 3600, for trays with
`conveyor.bench.unqualified_pct` of their cells bad. The search stays inside the ranges the paper
measured (eq. 1's factors; a moisture outside them is clamped and said so) and keeps first-pass
Q at or above a floor: by default the paper optimum's Q less 2 points, where the paper optimum's Q is
what the paper measured there (Tables 5-7): its machine at its point, one pick per plug and per
seedling. A floor taken from this machine at the paper's speeds instead (its own retries within the
job included) would forbid trading back for speed the Q that the PLC's retries add; `--q-floor` sets
any other. A point on the edge of the measured range is named: the true optimum may lie beyond what
was measured.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from core.config import MachineConfig
from core.cycle_model import CycleModel, Working
from core.pick_model import FACTORS, OPERATING_POINT, PickPhysics, predicted_success_pct
from core.tour import Layout, Motion, plan
from core.tray import TraySpec

DEFAULT_REIMAGE_S = 1.5  # a re-image at the work station: camera, transfer and analysis
Q_FLOOR_MARGIN_PCT = 2.0
X_STEP_MM_S, Z_STEP_MM_S, DEPTH_STEP_MM = 10.0, 10.0, 1.0
REFINE = 40  # candidates of the separable estimate timed exactly
PART_CELLS = 48  # cells the replant-only and failed-cull shares of a cycle are timed over (0.75 and 0.24 at every size)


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
    q_floor_basis: str  # where the floor comes from, in words
    at_range_edge: tuple[str, ...]  # factors of the best point on the edge of the measured range
    notes: tuple[str, ...] = field(default=())

    @property
    def gain(self) -> float:
        return self.best.good_per_hour / self.paper.good_per_hour if self.paper.good_per_hour else float("nan")

    def as_dict(self) -> dict:
        return {"tray": self.spec, "paper": self.paper.as_dict(), "best": self.best.as_dict(),
                "q_floor_pct": round(self.q_floor_pct, 2),
                "q_floor_basis": self.q_floor_basis, "gain": round(self.gain, 3),
                "at_range_edge": list(self.at_range_edge), "notes": list(self.notes)}


@dataclass(frozen=True)
class _JobOdds:
    """How one bad cell's turn in a job ends (per cell worked)."""

    plug_out: float  # the plug came out (within the PLC's own re-grips)
    planted: float  # of those: a seedling planted upright
    fell: float  # of those: planted, then fell over (seen by the re-image: cull and replant again)
    extra_culls: float  # re-grips of a plug that stayed
    extra_fetches: float  # seedlings fetched again for one lost on the way

    @property
    def first_pass_q(self) -> float:
        return self.plug_out * self.planted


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
        self.trays = sampled_trays(spec, config.conveyor.bench.unqualified_pct)
        self.cells = [cell for tray in self.trays for cell in tray]  # every sampled bad cell (the retry legs' mean)
        park = (config.axes.park_x_mm, config.axes.park_y_mm, 0.0)
        self.start = park
        self.orders = worked_orders(config, spec, self.trays, park[:2])
        self._part_shares: dict[str, float] | None = None

    # ---- pieces ----------------------------------------------------------------------------------
    def cycle_s(self, working: Working) -> float:
        """The mean cycle over a supply tray's life: the sampled trays one after another, each tray's job from the
        park, the supply tray's count carried over from tray to tray. The trays' bad cells are every cell of the tray
        once (sampled_trays), so each supply seedling is used once too, as in the long run whatever the order; a
        few trays would take the first (row-major) or the nearest seedlings of a full supply tray, and the cells
        they happen to hold would set the carry (a fixed 8 of 50, all in the front rows, timed the 50-hole cycle
        at 4.21 s where the bench world's random trays take 4.5 s)."""
        return self._mean_cycle_s(working, "full")

    def _cycle_model(self, working: Working) -> CycleModel:
        return CycleModel(self.config, self.spec, working, motion=self.motion, supply_order=self.supply_order)

    def _mean_cycle_s(self, working: Working, kind: str, trays: tuple[list[int], ...] | None = None) -> float:
        model = self._cycle_model(working)
        taken: set[int] = set()
        cycles = [s for tray in trays or self.orders for s in model.job_s(tray, start=self.start, taken=taken, kind=kind)]
        return sum(cycles) / len(cycles)

    def evaluate(self, x_speed_mm_s: float, z_speed_mm_s: float, depth_mm: float, *,
                 cycle_s: float | None = None) -> Evaluation:
        prediction = predicted_success_pct(x_speed_mm_s, z_speed_mm_s, depth_mm, self.moisture_pct)
        c, r = self._odds(x_speed_mm_s, z_speed_mm_s, depth_mm)
        working = Working(x_speed_mm_s, z_speed_mm_s, depth_mm)
        if cycle_s is None:
            cycle_s = self.cycle_s(working)
        job = self._in_job(c, r)
        extra_s = (0.0, 0.0)
        if job.extra_culls or job.extra_fetches:
            extra_s = self._cycle_model(working).retry_s(self.cells)
        q1, verified, good_per_hour = self._retry_loop(job, cycle_s, *extra_s)
        return Evaluation(x_speed_mm_s, z_speed_mm_s, depth_mm, self.moisture_pct, prediction.success_pct, 100 * c,
                          100 * r, cycle_s, 100 * q1, 100 * verified, good_per_hour, prediction.clamped)

    def first_pass_q_pct(self, x_speed_mm_s: float, z_speed_mm_s: float, depth_mm: float) -> float:
        """First-pass Q alone (no timing): what the search's Q floor needs to know of every point."""
        return 100 * self._in_job(*self._odds(x_speed_mm_s, z_speed_mm_s, depth_mm)).first_pass_q

    def paper_machine_first_pass_q_pct(self) -> float:
        """First-pass Q of the paper's machine at its optimum, as its Tables 5-7 measured it: one pick per plug and
        per seedling (no re-grip, no second seedling within the job), on this tray and moisture."""
        cull, replant = self._odds(*self._paper_point())
        return 100 * cull * replant

    def _paper_point(self) -> tuple[float, float, float]:
        """The paper's optimum on this tray: X and Z speeds, and its 40 mm depth no deeper than the cells."""
        p = OPERATING_POINT
        return p["x_speed_mm_s"], p["z_speed_mm_s"], min(p["depth_mm"], self.spec.depth_mm)

    def _odds(self, x_speed_mm_s: float, z_speed_mm_s: float, depth_mm: float) -> tuple[float, float]:
        args = (self.spec, x_speed_mm_s, z_speed_mm_s, depth_mm, self.moisture_pct)
        return self.physics.cull_probability(*args), self.physics.replant_probability(*args)

    def _in_job(self, c: float, r: float) -> _JobOdds:
        """How one bad cell's turn in a job ends, with the PLC's own retries: cull attempts until the plug comes out
        (at most 1 + cull_retries), then seedlings until one arrives in the jaw (at most 1 + replant_retries); one
        that falls over as it is planted is seen by the re-image only, and one lost on every try leaves the cavity
        without a plug."""
        pick = self.config.pick
        cull_fail = 1.0 - c
        plug_out = 1.0 - cull_fail ** (pick.cull_retries + 1)
        lost = (1.0 - r) * self.physics.dropped_share  # the jaw arrives empty: the PLC fetches another
        tries = sum(lost**k for k in range(pick.replant_retries + 1))
        return _JobOdds(plug_out=plug_out, planted=r * tries, fell=(1.0 - r - lost) * tries,
                        extra_culls=sum(cull_fail**k for k in range(1, pick.cull_retries + 1)),
                        extra_fetches=sum(lost**k for k in range(1, pick.replant_retries + 1)))

    def _parts(self) -> dict[str, float]:
        """A replant-only and a failed-cull cycle as shares of a full one, timed once at the configured working point
        (the shares hardly move with the speeds, and the search times thousands of points)."""
        if self._part_shares is None:
            working = Working.from_config(self.config)
            count = np.cumsum([len(tray) for tray in self.orders])
            trays = self.orders[: int(np.searchsorted(count, PART_CELLS)) + 1]  # a share needs fewer cells than a mean
            full = self._mean_cycle_s(working, "full", trays)
            self._part_shares = {kind: self._mean_cycle_s(working, kind, trays) / full for kind in ("replant", "cull_failed")}
        return self._part_shares

    def _retry_loop(self, job: _JobOdds, cycle_s: float, regrip_s: float, refetch_s: float) -> tuple[float, float, float]:
        """(first-pass Q, Q after the rounds, good per hour), over the sampled trays. Each bad cell is in one of two
        states before a round: a plug in its cavity (the first round's, one that stayed, one whose seedling fell over:
        cull and replant) or a cavity with no plug (every seedling lost on the way: replant only, a shorter cycle). A
        plug that stays for good costs only its pulls. A tray needs another job while any of its cells failed, so its
        count of bad cells matters, not only the mean; each job is followed by a re-image."""
        shares = self._parts()
        fetch_s = job.extra_fetches * refetch_s
        plug_s = (job.plug_out * (cycle_s + fetch_s) + (1.0 - job.plug_out) * shares["cull_failed"] * cycle_s
                  + job.extra_culls * regrip_s)
        empty_s = shares["replant"] * cycle_s + fetch_s
        dropped = 1.0 - job.planted - job.fell  # of the seedling phase: the cavity is left with no plug
        plug, empty, done = 1.0, 0.0, 0.0
        per_cell_s, still_bad = 0.0, []
        for _ in range(self.rounds + 1):
            per_cell_s += plug * plug_s + empty * empty_s
            done += (plug * job.plug_out + empty) * job.planted
            plug, empty = (plug * (1.0 - job.plug_out) + (plug * job.plug_out + empty) * job.fell,
                           (plug * job.plug_out + empty) * dropped)
            still_bad.append(plug + empty)
        cells = len(self.cells)
        images = 0.0
        if self.rounds > 0:
            images = sum(1.0 + sum(1.0 - (1.0 - b) ** len(tray) for b in still_bad[:-1]) for tray in self.trays)
        work_s = cells * per_cell_s + images * self.reimage_s
        return job.first_pass_q, done, 3600.0 * cells * done / work_s

    # ---- the search ------------------------------------------------------------------------------
    def paper(self) -> Evaluation:
        """The paper's optimum on this tray (its 40 mm depth no deeper than the cells)."""
        return self.evaluate(*self._paper_point())

    def best(self, q_floor_pct: float | None = None) -> Plan:
        paper = self.paper()
        if q_floor_pct is None:
            paper_q = self.paper_machine_first_pass_q_pct()
            floor = paper_q - Q_FLOOR_MARGIN_PCT
            basis = (f"the paper's machine at its optimum, {paper_q:.2f} % (one pick per plug and per seedling), "
                     f"less {Q_FLOOR_MARGIN_PCT:g} points")
        else:
            floor, basis = q_floor_pct, "given"
        xs, zs, depths = self._grid()
        a0, b0, d0 = self._paper_point()
        candidates = []
        # feasible by success alone first (cheap); time only the speeds and depths that some feasible point uses,
        # each factor alone about the paper's point (separable: the best candidates are refined exactly below)
        feasible = {depth: [(x, z) for x in xs for z in zs if self.first_pass_q_pct(x, z, depth) >= floor - 1e-9]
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
            return Plan(self.spec.name, paper, paper, floor, basis, (), ("no point of the measured range reaches the Q floor",))
        candidates.sort(key=lambda e: -e.good_per_hour)
        exact = [self.evaluate(e.x_speed_mm_s, e.z_speed_mm_s, e.depth_mm) for e in candidates[:REFINE]]
        best = max([*exact, paper] if paper.first_pass_q_pct >= floor else exact, key=lambda e: e.good_per_hour)
        return Plan(self.spec.name, paper, best, floor, basis, self._edges(best, xs, zs, depths), self._notes(best))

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


def sampled_trays(spec: TraySpec, unqualified_pct: float, seed: int = 0) -> tuple[list[int], ...]:
    """Trays of bad cells as the bench world sows them (scene.truth.random_truth: the expected count rounded up or
    down at random; at least one, so that each tray has a job) that between them hold every cell of the tray once:
    the carry to a cell depends on where it lies, and this weighs every cell alike, where a random sample of trays
    of the same size would move the mean cycle by several per cent from one seed to the next. Seeded: the same
    sample for every operating point, so the search compares like with like."""
    rng = np.random.default_rng(seed)
    expected = unqualified_pct / 100 * spec.cell_count
    cells = [int(i) for i in rng.permutation(spec.cell_count)]
    out = []
    while cells:
        count = max(1, int(np.floor(expected + rng.uniform())))
        out.append(sorted(cells[:count]))
        cells = cells[count:]
    return tuple(out)


def worked_orders(config: MachineConfig, spec: TraySpec, trays: tuple[list[int], ...],
                  start_xy: tuple[float, float]) -> tuple[list[int], ...]:
    """Each tray's bad cells in the order its job works them (`cull.path_order`), the trays one after another with
    the supply tray's count carried over, each job from the park. Planned once, at the configured working speeds:
    the search reuses the orders at every candidate point (a faster carry hardly changes which tour is shortest)."""
    motion = Motion.from_config(config)
    used, out = 0, []
    for tray in trays:
        layout = Layout.from_config(config, spec, supply_next=used % spec.cell_count, start_xy=start_xy)
        out.append(plan(tray, config.cull.path_order, layout, motion))
        used += len(tray)
    return tuple(out)


def plan_speeds(config: MachineConfig, spec: TraySpec, moisture_pct: float | None = None, **kwargs) -> Plan:
    return OperatingPointModel(config, spec, moisture_pct, **kwargs).best()
