"""How likely a pick is to work: the IEEE Access paper's response surface and its whole-machine calibration.

Du, Gao & Si (IEEE Access 2023) fitted a quadratic response surface (their eq. 1) for the
success S of taking a seedling from a cell against four factors: the X speed A while the jaw
carries the plug, the Z speed B of the pick, the picking depth C and the substrate moisture D,
each coded -1 .. +1 over its tested range. Their Table 1 prints the levels with the slow end
coded +1, but eq. 1 only reproduces the 29 runs of Table 4 with the usual coding (low value
= -1): RMS residual 0.77 points, and 97.6 % at their optimum 0.23 m/s, 0.13 m/s, 40 mm, 61 %
(the paper: 97.63 %). Any flipped sign gives 2.2 .. 6.7 points RMS. `fit_report()` shows it.

The surface alone promises more than the whole machine delivered: in the paper's tray trials
(Tables 5-7) culling and replanting got worse as the cells got smaller. `PickPhysics` draws
the emulated pick outcomes for the bench world with a per-cell-size factor for culling and
one for replanting, calibrated so that the emulated machine at the paper's operating point
reproduces those tables (see CALIBRATION and docs/plc.md), interpolated over the cell
opening area for other trays.

Units: speeds in mm/s (the paper's table is in m/s: 0.23 m/s = 230 mm/s), depth in mm,
moisture in %.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from core.tray import TraySpec, parse_tray_spec


@dataclass(frozen=True)
class Factor:
    """One factor of the response surface with its tested range (the coded -1 and +1 levels)."""

    name: str
    unit: str
    low: float
    high: float

    @property
    def centre(self) -> float:
        return (self.low + self.high) / 2

    def coded(self, value: float) -> float:
        return (value - self.centre) / ((self.high - self.low) / 2)


# A, B, C, D of eq. 1, in that order.
FACTORS: tuple[Factor, ...] = (
    Factor("x_speed_mm_s", "mm/s", 120.0, 400.0),
    Factor("z_speed_mm_s", "mm/s", 100.0, 300.0),
    Factor("depth_mm", "mm", 38.0, 48.0),
    Factor("moisture_pct", "%", 44.0, 66.0),
)

# Eq. 1: S = b0 + sum(b_i x_i) + sum(b_ij x_i x_j) + sum(b_ii x_i^2), coded factors.
INTERCEPT = 96.00
LINEAR = (-3.70, -2.50, -1.67, -0.78)
INTERACTIONS = {(0, 1): 0.15, (0, 2): -0.47, (0, 3): 1.09, (1, 2): 4.06, (1, 3): -1.72, (2, 3): -1.41}
QUADRATIC = (-6.49, -4.38, -3.91, -1.02)

# The paper's Table 4: run, X speed m/s, Z speed m/s, depth mm, moisture %, measured S %.
TABLE_4: tuple[tuple[int, float, float, float, float, float], ...] = (
    (1, 0.26, 0.20, 43, 55, 95.00), (2, 0.40, 0.20, 43, 66, 83.75), (3, 0.12, 0.30, 43, 55, 85.62),
    (4, 0.40, 0.10, 43, 55, 85.00), (5, 0.12, 0.10, 43, 55, 91.87), (6, 0.26, 0.20, 43, 55, 95.00),
    (7, 0.26, 0.10, 43, 66, 95.00), (8, 0.26, 0.20, 43, 55, 96.25), (9, 0.26, 0.10, 38, 55, 95.00),
    (10, 0.26, 0.10, 43, 44, 92.50), (11, 0.40, 0.20, 38, 55, 84.37), (12, 0.12, 0.20, 38, 55, 90.62),
    (13, 0.26, 0.20, 43, 55, 96.87), (14, 0.26, 0.20, 48, 66, 88.12), (15, 0.40, 0.20, 48, 55, 80.00),
    (16, 0.26, 0.30, 43, 66, 85.62), (17, 0.12, 0.20, 48, 55, 88.12), (18, 0.26, 0.20, 38, 66, 93.13),
    (19, 0.26, 0.10, 48, 55, 82.50), (20, 0.26, 0.20, 48, 44, 92.50), (21, 0.26, 0.30, 43, 44, 90.00),
    (22, 0.12, 0.20, 43, 44, 94.37), (23, 0.26, 0.30, 48, 55, 87.50), (24, 0.26, 0.20, 43, 55, 96.87),
    (25, 0.26, 0.20, 38, 44, 91.87), (26, 0.40, 0.20, 43, 44, 83.75), (27, 0.12, 0.20, 43, 66, 90.00),
    (28, 0.40, 0.30, 43, 55, 79.37), (29, 0.26, 0.30, 38, 55, 83.75),
)

# The paper's operating point (its optimum) in our units.
OPERATING_POINT = {"x_speed_mm_s": 230.0, "z_speed_mm_s": 130.0, "depth_mm": 40.0, "moisture_pct": 61.0}


@dataclass(frozen=True)
class PickPrediction:
    success_pct: float
    clamped: tuple[str, ...]  # factors outside the fitted range, clamped to its edge before evaluating


def surface_pct(coded: tuple[float, float, float, float]) -> float:
    """Eq. 1 at coded factor levels."""
    s = INTERCEPT
    for i, x in enumerate(coded):
        s += LINEAR[i] * x + QUADRATIC[i] * x * x
    for (i, j), b in INTERACTIONS.items():
        s += b * coded[i] * coded[j]
    return s


def predicted_success_pct(x_speed_mm_s: float, z_speed_mm_s: float, depth_mm: float, moisture_pct: float) -> PickPrediction:
    """Success of one pick from eq. 1; a factor outside the tested range is clamped to it and named."""
    values = (x_speed_mm_s, z_speed_mm_s, depth_mm, moisture_pct)
    clamped = []
    coded = []
    for factor, value in zip(FACTORS, values, strict=True):
        if not math.isfinite(value):
            raise ValueError(f"{factor.name} must be a finite number, got {value!r}")
        if value < factor.low or value > factor.high:
            clamped.append(factor.name)
            value = min(max(value, factor.low), factor.high)
        coded.append(factor.coded(value))
    return PickPrediction(min(100.0, max(0.0, surface_pct(tuple(coded)))), tuple(clamped))


@dataclass(frozen=True)
class FitRow:
    run: int
    x_speed_mm_s: float
    z_speed_mm_s: float
    depth_mm: float
    moisture_pct: float
    measured_pct: float
    predicted_pct: float

    @property
    def residual_pct(self) -> float:
        return self.measured_pct - self.predicted_pct


def fit_report() -> tuple[list[FitRow], float]:
    """Eq. 1 against every run of Table 4: the rows and the RMS residual in points."""
    rows = []
    for run, x_m_s, z_m_s, depth, moisture, measured in TABLE_4:
        x, z = x_m_s * 1000.0, z_m_s * 1000.0
        rows.append(FitRow(run, x, z, depth, moisture, measured, predicted_success_pct(x, z, depth, moisture).success_pct))
    rms = math.sqrt(sum(r.residual_pct**2 for r in rows) / len(rows))
    return rows, rms


def operating_point_pct() -> float:
    return predicted_success_pct(**OPERATING_POINT).success_pct


# ---- whole-machine calibration (Tables 5-7) ------------------------------------------------


@dataclass(frozen=True)
class SizeCalibration:
    """One tray size of the paper's trials and the emulated machine's targets for it.

    The PLC culls each listed cell once; a cell whose plug stays put is a culling failure (S1)
    and is not replanted; a culled cell is replanted once and a replant that is dropped or
    falls over is a replanting failure (S2). So per cell Q1 = c, Q = c * r and
    Q2 = 1 - c * (1 - r) with c, r the cull and replant success probabilities, and
    Q = Q1 + Q2 - 100 holds exactly (Tables 6 and 7 obey it). Table 5 does not (its test 7
    reports Q 100 with Q2 66.67; its rows give Q 89.67, not 93.00), so the 21-hole targets sit
    between its columns, nearer Q1 whose sampling spread is smallest: every printed figure
    stays within 1.7 points."""

    holes: int
    paper_q1_pct: float
    paper_q2_pct: float
    paper_q_pct: float
    paper_h_pct: float  # substrate breakage H
    target_q1_pct: float
    target_q_pct: float

    @property
    def target_q2_pct(self) -> float:
        return 100.0 + self.target_q_pct - self.target_q1_pct

    @property
    def target_replant_pct(self) -> float:
        """r: replant success of a culled cell."""
        return 100.0 * self.target_q_pct / self.target_q1_pct

    @property
    def spec(self) -> TraySpec:
        return parse_tray_spec(str(self.holes))

    @property
    def cell_area_mm2(self) -> float:
        return cell_area_mm2(self.spec)


CALIBRATION: tuple[SizeCalibration, ...] = (
    SizeCalibration(21, 97.50, 92.17, 93.00, 6.70, target_q1_pct=99.2, target_q_pct=92.3),
    SizeCalibration(32, 92.25, 90.82, 83.07, 11.96, target_q1_pct=92.25, target_q_pct=83.07),
    SizeCalibration(50, 90.02, 86.93, 76.95, 13.17, target_q1_pct=90.02, target_q_pct=76.95),
)
FACTOR_FLOOR = 0.5  # extrapolation to much smaller cells never goes below half the surface's success


def cell_area_mm2(spec: TraySpec) -> float:
    """Area of a cell's top opening: what the jaw has to fit into and pull a plug out of."""
    return spec.cell_top_x_mm * spec.cell_top_y_mm


@dataclass(frozen=True)
class SizeFactors:
    """Multipliers on the response surface's success for one tray's cell size."""

    cull: float
    replant: float
    breakage_pct: float  # mean substrate breakage H of a replanted plug at the operating point
    extrapolated: bool  # cells smaller or larger than the calibrated 21-50 hole trays


def size_factors(spec: TraySpec) -> SizeFactors:
    """Piecewise linear in log(cell area) through the calibrated sizes; beyond the smallest
    calibrated cell the last slope continues (floored), beyond the largest the value holds."""
    s_opt = operating_point_pct()
    points = sorted(CALIBRATION, key=lambda c: c.cell_area_mm2)  # smallest cell (50 holes) first
    xs = [math.log(c.cell_area_mm2) for c in points]
    x = math.log(cell_area_mm2(spec))

    def interpolate(values: list[float]) -> float:
        if x >= xs[-1]:
            return values[-1]
        if x <= xs[0]:
            slope = (values[1] - values[0]) / (xs[1] - xs[0])
            return values[0] + slope * (x - xs[0])
        for k in range(len(xs) - 1):
            if xs[k] <= x <= xs[k + 1]:
                t = (x - xs[k]) / (xs[k + 1] - xs[k])
                return values[k] + t * (values[k + 1] - values[k])
        raise AssertionError("unreachable")

    cull = interpolate([c.target_q1_pct / s_opt for c in points])
    replant = interpolate([c.target_replant_pct / s_opt for c in points])
    breakage = interpolate([c.paper_h_pct for c in points])
    extrapolated = not xs[0] - 1e-9 <= x <= xs[-1] + 1e-9
    return SizeFactors(max(FACTOR_FLOOR, cull), max(FACTOR_FLOOR, replant), max(0.0, breakage), extrapolated)


REPLANT_OUTCOMES = ("ok", "dropped", "fell")


class PickPhysics:
    """Seeded draws of pick outcomes for the bench world (never for the controller, which
    only sees the jaw's gripping input).

    When to draw, so the controller's closed loop behaves as on a real machine:
    - `cull_succeeds` when the jaw closes on a work-tray plug at picking depth. On success the
      plug comes out with the jaw (jaw_gripping stays on through the lift); on failure the plug
      stays in its cell as it was and jaw_gripping is off once the jaw has lifted.
    - `replant_outcome` when the jaw closes on a supply seedling. "ok": planted upright.
      "dropped": the plug falls from the jaw during the carry, after the head has left the
      supply station (jaw_gripping goes off before the jaw reaches the emptied cell, which stays
      empty). "fell": planted, but the seedling falls over when the jaw opens (the controller
      cannot see this; the host's re-imaging does).
    - `substrate_breakage_pct` for each plug planted: share of its substrate mass lost (H).
    An empty supply cell simply gives no grip: that is not a replant failure."""

    def __init__(self, rng: np.random.Generator | int | None = None, *, dropped_share: float = 0.5,
                 breakage_shape: float = 6.0) -> None:
        self.rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        if not 0.0 <= dropped_share <= 1.0:
            raise ValueError("dropped_share must lie in 0 .. 1")
        self.dropped_share = dropped_share  # of the replant failures, the share the jaw loses in transit
        self.breakage_shape = breakage_shape  # gamma shape of H per plug (coefficient of variation 1/sqrt(shape))
        self._factors: dict[tuple, SizeFactors] = {}
        self._forced = {"cull": 0, "replant": 0, "any": 0}
        self._forced_p = {"cull": 0.0, "replant": 0.0, "any": 0.0}
        self._fault_rng = np.random.default_rng(0xFA17)  # its own stream: a fault never shifts the model's draws

    def force_failures(self, count: int, kind: str = "any") -> None:
        """Bench fault: the next `count` picks of `kind` fail whatever the odds ("cull": the plug stays;
        "replant": the seedling is dropped on the way, which the PLC can see; "any": whichever comes)."""
        if kind not in self._forced:
            raise ValueError(f"pick kind {kind!r}: use cull, replant or any")
        if count < 0:
            raise ValueError("count must be >= 0")
        self._forced[kind] = int(count)

    def force_failure_probability(self, probability: float, kind: str = "any") -> None:
        """Bench fault: each pick of `kind` also fails with this probability, whatever the model says (0 off)."""
        if kind not in self._forced_p:
            raise ValueError(f"pick kind {kind!r}: use cull, replant or any")
        if not 0.0 <= probability <= 1.0:
            raise ValueError("probability must lie in 0 .. 1")
        self._forced_p[kind] = float(probability)

    def forced(self) -> dict[str, dict[str, float]]:
        """The forced failures in hand: {"next": {kind: count}, "probability": {kind: p}}."""
        return {"next": dict(self._forced), "probability": dict(self._forced_p)}

    def _forced_failure(self, kind: str) -> bool:
        for key in (kind, "any"):
            if self._forced[key] > 0:
                self._forced[key] -= 1
                return True
        p = 1.0 - (1.0 - self._forced_p[kind]) * (1.0 - self._forced_p["any"])
        return bool(p) and bool(self._fault_rng.random() < p)

    def factors(self, spec: TraySpec) -> SizeFactors:
        key = (spec.rows, spec.cols, spec.cell_top_x_mm, spec.cell_top_y_mm)
        if key not in self._factors:
            self._factors[key] = size_factors(spec)
        return self._factors[key]

    def cull_probability(self, spec: TraySpec, x_speed_mm_s: float, z_speed_mm_s: float, depth_mm: float,
                         moisture_pct: float) -> float:
        s = predicted_success_pct(x_speed_mm_s, z_speed_mm_s, depth_mm, moisture_pct).success_pct
        return min(1.0, s / 100.0 * self.factors(spec).cull)

    def replant_probability(self, spec: TraySpec, x_speed_mm_s: float, z_speed_mm_s: float, depth_mm: float,
                            moisture_pct: float) -> float:
        s = predicted_success_pct(x_speed_mm_s, z_speed_mm_s, depth_mm, moisture_pct).success_pct
        return min(1.0, s / 100.0 * self.factors(spec).replant)

    def cull_succeeds(self, spec: TraySpec, x_speed_mm_s: float, z_speed_mm_s: float, depth_mm: float,
                      moisture_pct: float) -> bool:
        if self._forced_failure("cull"):
            return False
        return bool(self.rng.random() < self.cull_probability(spec, x_speed_mm_s, z_speed_mm_s, depth_mm, moisture_pct))

    def replant_outcome(self, spec: TraySpec, x_speed_mm_s: float, z_speed_mm_s: float, depth_mm: float,
                        moisture_pct: float) -> str:
        if self._forced_failure("replant"):
            return "dropped"
        p = self.replant_probability(spec, x_speed_mm_s, z_speed_mm_s, depth_mm, moisture_pct)
        u = self.rng.random()
        if u < p:
            return "ok"
        return "dropped" if self.rng.random() < self.dropped_share else "fell"

    def substrate_breakage_pct(self, spec: TraySpec, x_speed_mm_s: float, z_speed_mm_s: float, depth_mm: float,
                               moisture_pct: float) -> float:
        """H of one replanted plug: the calibrated mean for the cell size, scaled by how much
        worse the working point is than the optimum (more vibration sheds more substrate)."""
        s = predicted_success_pct(x_speed_mm_s, z_speed_mm_s, depth_mm, moisture_pct).success_pct
        worse = (100.0 - s) / max(1e-6, 100.0 - operating_point_pct())
        mean = self.factors(spec).breakage_pct * max(1.0, worse)
        return float(min(100.0, self.rng.gamma(self.breakage_shape, mean / self.breakage_shape)))
