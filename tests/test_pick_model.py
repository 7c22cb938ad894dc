"""The pick model: eq. 1 against the paper's Table 4, clamping, and the whole-machine calibration."""

import itertools
import json
import math

import numpy as np
import pytest

from core import pick_model
from core.metrics import CullCounts, mean_pct
from core.pick_model import (
    CALIBRATION,
    FACTORS,
    TABLE_4,
    PickPhysics,
    fit_report,
    operating_point_pct,
    predicted_success_pct,
    size_factors,
    surface_pct,
)
from core.tray import TraySpec, parse_tray_spec


def test_eq1_reproduces_table_4_within_one_point_rms():
    rows, rms = fit_report()
    assert len(rows) == 29
    assert rms < 1.0
    assert max(abs(r.residual_pct) for r in rows) < 2.5


def test_the_optimum_is_the_papers_97_6_pct():
    assert round(operating_point_pct(), 1) == 97.6
    assert predicted_success_pct(230, 130, 40, 61).clamped == ()


def test_only_the_usual_coding_fits_table_4():
    """Table 1 lists the slow level as +1; eq. 1 fits Table 4 only with low value = -1."""
    def rms_with(signs):
        residuals = []
        for _run, x, z, depth, moisture, measured in TABLE_4:
            values = (x * 1000, z * 1000, depth, moisture)
            coded = tuple(s * f.coded(v) for s, f, v in zip(signs, FACTORS, values, strict=True))
            residuals.append(measured - surface_pct(coded))
        return math.sqrt(sum(r * r for r in residuals) / len(residuals))

    scores = {signs: rms_with(signs) for signs in itertools.product((1, -1), repeat=4)}
    assert min(scores, key=scores.get) == (1, 1, 1, 1)
    assert min(v for k, v in scores.items() if k != (1, 1, 1, 1)) > 2.0
    assert scores[(-1, -1, -1, -1)] > 5.0  # Table 1's order taken literally


def test_outside_the_fitted_range_is_clamped_and_said():
    inside = predicted_success_pct(400, 130, 40, 61)
    outside = predicted_success_pct(900, 130, 40, 61)
    assert outside.clamped == ("x_speed_mm_s",)
    assert outside.success_pct == inside.success_pct
    both = predicted_success_pct(230, 50, 60, 61)
    assert both.clamped == ("z_speed_mm_s", "depth_mm")
    with pytest.raises(ValueError, match="moisture_pct"):
        predicted_success_pct(230, 130, 40, float("nan"))


def _expected(spec: TraySpec):
    physics = PickPhysics(0)
    c = physics.cull_probability(spec, 230, 130, 40, 61)
    r = physics.replant_probability(spec, 230, 130, 40, 61)
    return 100 * c, 100 * (1 - c * (1 - r)), 100 * c * r


@pytest.mark.parametrize("cal", CALIBRATION, ids=lambda c: f"{c.holes}holes")
def test_calibrated_expectations_match_tables_5_to_7(cal):
    q1, q2, q = _expected(cal.spec)
    assert abs(q1 - cal.paper_q1_pct) <= 3 and abs(q2 - cal.paper_q2_pct) <= 3 and abs(q - cal.paper_q_pct) <= 3
    assert q == pytest.approx(q1 + q2 - 100)


@pytest.mark.parametrize("cal", CALIBRATION, ids=lambda c: f"{c.holes}holes")
def test_drawn_trays_at_the_operating_point_match_tables_5_to_7(cal):
    """100 trays, ~15 % unqualified cells, each culled once and replanted once if culled (the PLC's policy)."""
    spec = cal.spec
    rng = np.random.default_rng(7)
    physics = PickPhysics(np.random.default_rng(11))
    trays = []
    for _ in range(100):
        failed = int((rng.random(spec.cell_count) < 0.15).sum())
        not_culled = replant_failed = 0
        for _cell in range(failed):
            if not physics.cull_succeeds(spec, 230, 130, 40, 61):
                not_culled += 1
            elif physics.replant_outcome(spec, 230, 130, 40, 61) != "ok":
                replant_failed += 1
        trays.append(CullCounts(failed, not_culled, replant_failed))
    assert abs(mean_pct(t.q1_pct for t in trays) - cal.paper_q1_pct) <= 3
    assert abs(mean_pct(t.q2_pct for t in trays) - cal.paper_q2_pct) <= 3
    assert abs(mean_pct(t.q_pct for t in trays) - cal.paper_q_pct) <= 3


def test_size_factors_interpolate_between_the_calibrated_trays():
    f21, f32, f50 = (size_factors(parse_tray_spec(h)) for h in ("21", "32", "50"))
    between = size_factors(TraySpec.grid(4, 7))  # cells between the 21- and 32-hole sizes
    assert not between.extrapolated
    assert min(f21.cull, f32.cull) < between.cull < max(f21.cull, f32.cull)
    assert min(f21.replant, f32.replant) < between.replant < max(f21.replant, f32.replant)
    small = size_factors(parse_tray_spec("288"))
    assert small.extrapolated and pick_model.FACTOR_FLOOR <= small.replant < f50.replant and small.cull < f50.cull
    big = size_factors(TraySpec.grid(2, 4))
    assert big.extrapolated and big.cull == f21.cull


def test_draws_are_seeded_and_outcomes_are_the_documented_words():
    spec = parse_tray_spec("50")
    first = PickPhysics(3)
    second = PickPhysics(3)
    draws_a = [first.replant_outcome(spec, 230, 130, 40, 61) for _ in range(300)]
    draws_b = [second.replant_outcome(spec, 230, 130, 40, 61) for _ in range(300)]
    assert draws_a == draws_b
    assert draws_a != [PickPhysics(4).replant_outcome(spec, 230, 130, 40, 61) for _ in range(300)]
    assert set(draws_a) == {"ok", "dropped", "fell"}
    breakage = [first.substrate_breakage_pct(spec, 230, 130, 40, 61) for _ in range(2000)]
    assert np.mean(breakage) == pytest.approx(13.17, rel=0.1)
    # a worse working point sheds more substrate
    rough = [first.substrate_breakage_pct(spec, 400, 300, 48, 44) for _ in range(2000)]
    assert np.mean(rough) > 2 * np.mean(breakage)


def test_cli_prints_the_optimum(cli):
    result = cli("pick-model", "--x-speed", "0.23", "--z-speed", "0.13", "--depth", "40", "--moisture", "61")
    assert result.returncode == 0, result.stderr
    assert "97.6%" in result.stdout


def test_cli_fit_and_json(cli):
    result = cli("pick-model", "--fit", "--json", "--tray", "32", "--x-speed", "0.5")
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    assert data["clamped"] == ["x_speed_mm_s"]
    assert len(data["fit"]["runs"]) == 29 and data["fit"]["rms_pct"] < 1
    run2 = data["fit"]["runs"][1]
    assert run2["measured_pct"] == 83.75 and run2["residual_pct"] == pytest.approx(83.75 - run2["predicted_pct"], abs=0.01)
    assert data["tray"]["tray"] == "32" and 0 < data["tray"]["cull_pct"] < 100
    text = cli("pick-model", "--fit")
    rms_line = [line for line in text.stdout.splitlines() if line.startswith("RMS residual:")]
    assert len(rms_line) == 1 and float(rms_line[0].split()[2]) < 1.0


def test_cli_refuses_nonsense_in_one_line(cli):
    result = cli("pick-model", "--moisture", "140")
    assert result.returncode == 2 and "--moisture must lie in 0 .. 100" in result.stderr


def test_forced_failures_for_the_bench():
    spec = parse_tray_spec("21")
    physics = PickPhysics(0)
    physics.force_failures(2, "cull")
    physics.force_failures(1, "replant")
    assert [physics.cull_succeeds(spec, 230, 130, 40, 61) for _ in range(2)] == [False, False]
    assert physics.replant_outcome(spec, 230, 130, 40, 61) == "dropped"
    assert sum(physics.cull_succeeds(spec, 230, 130, 40, 61) for _ in range(50)) > 45  # back to the odds
    physics.force_failures(1)
    assert physics.replant_outcome(spec, 230, 130, 40, 61) == "dropped" and physics.cull_succeeds(spec, 230, 130, 40, 61)
    with pytest.raises(ValueError, match="cull, replant or any"):
        physics.force_failures(1, "jaw")
