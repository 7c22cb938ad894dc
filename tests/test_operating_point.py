"""The operating point that pays (core.operating_point) and `cullreplant plan-speeds`."""

import json
import math

import numpy as np
import pytest

from core.config import PAPER_PROFILE_TOML, load_config
from core.cycle_model import CycleModel, Working
from core.operating_point import OPERATING_POINT, OperatingPointModel, sampled_trays
from core.pick_model import FACTORS


@pytest.fixture(scope="module")
def plan50():
    config = load_config()
    return OperatingPointModel(config, config.tray.tray_spec("50"), 61.0).best()


def test_the_best_point_pays_more_than_the_papers_within_the_floor_and_the_measured_range(plan50):
    best, paper = plan50.best, plan50.paper
    assert (paper.x_speed_mm_s, paper.z_speed_mm_s, paper.depth_mm) == (230, 130, 40)
    assert best.first_pass_q_pct >= plan50.q_floor_pct and best.good_per_hour > paper.good_per_hour
    assert best.cycle_s < paper.cycle_s  # faster cycles are what pays here, at a slightly lower success
    for factor, value in zip(FACTORS, (best.x_speed_mm_s, best.z_speed_mm_s, best.depth_mm), strict=False):
        assert factor.low <= value <= factor.high
    assert not best.clamped and not plan50.notes


def test_the_default_floor_is_the_papers_machine_at_its_optimum_one_pick_each(plan50):
    """The paper optimum's Q is the paper's machine's (Tables 5-7), not this machine's at the paper's speeds: the
    paper profile (no retries within the job) predicts the same first-pass Q, and this machine's retries add to it."""
    spec = load_config().tray.tray_spec("50")
    ours = OperatingPointModel(load_config(), spec, 61.0)
    papers = OperatingPointModel(load_config(PAPER_PROFILE_TOML), spec, 61.0)
    q = ours.paper_machine_first_pass_q_pct()
    assert q == pytest.approx(papers.paper().first_pass_q_pct)
    assert q == pytest.approx(76.95, abs=1.0)  # Table 7's 50-hole trials
    assert ours.paper().first_pass_q_pct > q + 5  # the PLC's own re-grips and refetches
    assert plan50.q_floor_pct == pytest.approx(q - 2) and "paper's machine" in plan50.q_floor_basis


def test_the_product_defaults_are_plan_speeds_best_for_the_default_tray(plan50):
    config = load_config()
    assert config.tray.spec == "50"
    best = plan50.best
    assert (best.x_speed_mm_s, best.z_speed_mm_s, best.depth_mm) == (
        config.axes.x.working_speed_mm_s, config.axes.z.working_speed_mm_s, config.pick.picking_depth_mm)
    assert config.axes.y.working_speed_mm_s == config.axes.x.working_speed_mm_s


def test_a_floor_at_the_papers_q_keeps_its_q_and_an_impossible_one_keeps_the_paper():
    config = load_config()
    model = OperatingPointModel(config, config.tray.tray_spec("50"), 61.0)
    paper = model.paper()
    strict = model.best(q_floor_pct=paper.first_pass_q_pct)
    assert strict.best.first_pass_q_pct >= paper.first_pass_q_pct - 1e-9
    assert strict.best.good_per_hour >= paper.good_per_hour
    impossible = model.best(q_floor_pct=99.9)
    assert impossible.best == paper and "no point" in impossible.notes[0]


def test_the_retry_loop_recovers_failed_cells_and_costs_time():
    config = load_config(overrides={"pick": {"cull_retries": 0, "replant_retries": 0}})  # the host's loop alone
    spec = config.tray.tray_spec("50")
    p = OPERATING_POINT
    open_loop = OperatingPointModel(config, spec, 61.0, rounds=0).evaluate(p["x_speed_mm_s"], p["z_speed_mm_s"], 40)
    two = OperatingPointModel(config, spec, 61.0, rounds=2).evaluate(p["x_speed_mm_s"], p["z_speed_mm_s"], 40)
    assert open_loop.verified_q_pct == pytest.approx(open_loop.first_pass_q_pct)
    assert two.first_pass_q_pct == pytest.approx(two.cull_pct * two.replant_pct / 100)
    # a cell is a plug in its cavity (cull and replant) or a cavity with no plug (a seedling lost on the way: replant
    # only); one round moves (plug, empty, good) by this matrix
    c, r, lost = two.cull_pct / 100, two.replant_pct / 100, OperatingPointModel(config, spec).physics.dropped_share
    step = np.array([[(1 - c) + c * (1 - r) * (1 - lost), c * (1 - r) * lost, c * r],
                     [(1 - r) * (1 - lost), (1 - r) * lost, r],
                     [0.0, 0.0, 1.0]])
    after = np.array([1.0, 0.0, 0.0]) @ np.linalg.matrix_power(step, 3)
    assert two.verified_q_pct == pytest.approx(100 * after[2])
    q = two.first_pass_q_pct / 100
    assert two.verified_q_pct > 100 * (1 - (1 - q) ** 3)  # an emptied cavity needs only a seedling


def test_moisture_outside_the_measured_range_is_clamped_and_said():
    config = load_config()
    plan = OperatingPointModel(config, config.tray.tray_spec("50"), 75.0).best()
    assert "moisture_pct" in plan.best.clamped and "75" in plan.notes[0]


def test_a_tray_shallower_than_the_papers_depth_is_planned_within_its_cells():
    config = load_config()
    plan = OperatingPointModel(config, config.tray.tray_spec("200"), 61.0).best()
    assert plan.paper.depth_mm == plan.best.depth_mm == 35 and "depth_mm" in plan.best.clamped


def test_plan_speeds_prints_the_best_beside_the_paper_and_refuses_bad_input(cli):
    result = cli("plan-speeds", "--tray", "50", "--moisture", "61", "--json")
    assert result.returncode == 0, result.stderr
    plan = json.loads(result.stdout)
    assert plan["tray"] == "50" and plan["best"]["good_per_hour"] > plan["paper"]["good_per_hour"]
    assert set(plan["best"]) >= {"x_speed_mm_s", "z_speed_mm_s", "depth_mm", "success_pct", "cycle_s", "first_pass_q_pct",
                                 "verified_q_pct", "good_per_hour"}
    text = cli("plan-speeds", "--tray", "32")
    assert text.returncode == 0 and "paper optimum" in text.stdout and "good replacements / h" in text.stdout
    for args, message in ((["--tray", "51"], "--tray 51"), (["--tray", "50", "--moisture", "120"], "--moisture")):
        bad = cli("plan-speeds", *args)
        assert bad.returncode == 2 and message in bad.stderr and len(bad.stderr.strip().splitlines()) == 1


def test_the_plcs_own_retries_raise_the_first_jobs_q_at_the_cost_of_a_regrip_or_a_refetch():
    spec = load_config().tray.tray_spec("50")
    p = OPERATING_POINT
    point = (p["x_speed_mm_s"], p["z_speed_mm_s"], 40)
    single = OperatingPointModel(load_config(overrides={"pick": {"cull_retries": 0, "replant_retries": 0}}), spec, 61.0)
    again = OperatingPointModel(load_config(overrides={"pick": {"cull_retries": 1, "replant_retries": 1}}), spec, 61.0)
    a, b = single.evaluate(*point), again.evaluate(*point)
    c, r = a.cull_pct / 100, a.replant_pct / 100
    lost = (1 - r) * single.physics.dropped_share  # the PLC sees these: the jaw arrives empty
    assert b.first_pass_q_pct == pytest.approx(100 * (1 - (1 - c) ** 2) * r * (1 + lost))
    assert b.cycle_s == a.cycle_s and b.good_per_hour > a.good_per_hour  # the same cycle; fewer cells for the host's rounds
    regrip_s, refetch_s = CycleModel(load_config(), spec, Working(*point)).retry_s(single.cells)
    assert 0 < regrip_s < refetch_s < a.cycle_s  # a regrip is two Z strokes, a refetch the supply legs too


def test_the_cycle_is_timed_over_a_whole_supply_trays_life():
    """One tray alone would always take a fresh supply tray's nearest seedlings; the long run uses every one."""
    config = load_config()
    spec = config.tray.tray_spec("50")
    model = OperatingPointModel(config, spec, 61.0)
    cycle = CycleModel(config, spec, Working(260, 180, 41))
    first_tray = cycle.job_s(model.trays[0], start=model.start)
    assert model.cycle_s(Working(260, 180, 41)) > sum(first_tray) / len(first_tray)
    taken: set[int] = set()
    cycle.job_s(model.trays[0], start=model.start, taken=taken)
    assert len(taken) == len(model.trays[0])  # the count a next job starts from


def test_the_sampled_trays_hold_every_cell_once_in_trays_of_the_bench_worlds_count():
    """Where the bad cells lie sets the carry: a sample of every cell, in trays of 7 or 8 of 50 (15 %)."""
    for holes in ("21", "50", "200"):
        spec = load_config().tray.tray_spec(holes)
        trays = sampled_trays(spec, 15.0)
        assert sorted(c for t in trays for c in t) == list(range(spec.cell_count))
        expected = 0.15 * spec.cell_count
        assert all(len(t) in (math.floor(expected), math.ceil(expected)) for t in trays[:-1])
    assert sampled_trays(spec, 15.0) == sampled_trays(spec, 15.0) != sampled_trays(spec, 15.0, seed=1)
    assert all(len(t) == 1 for t in sampled_trays(spec, 0.0))  # every tray has a job


def test_a_cavity_without_a_plug_and_a_plug_that_stayed_cost_less_than_a_full_cycle():
    config = load_config()
    spec = config.tray.tray_spec("50")
    model = CycleModel(config, spec, Working.from_config(config))
    cells = sampled_trays(spec, 15.0)[0]
    full, replant, stayed = (sum(model.job_s(cells, kind=kind)) for kind in ("full", "replant", "cull_failed"))
    assert 0 < stayed < replant < full
    with pytest.raises(ValueError, match="'half'"):
        model.job_s(cells, kind="half")


def test_each_sampled_tray_is_timed_in_the_order_the_host_would_work_it():
    """The PLC works the host's tour; a model that worked every job row-major would be slower than the machine."""
    spec = load_config().tray.tray_spec("50")
    optimized = OperatingPointModel(load_config(), spec, 61.0)
    paper_order = OperatingPointModel(load_config(overrides={"cull": {"path_order": "row-major"}}), spec, 61.0)
    assert [sorted(t) for t in optimized.orders] == [list(t) for t in optimized.trays]  # the same cells, reordered
    assert [list(t) for t in paper_order.orders] == [list(t) for t in paper_order.trays]  # row-major as sampled
    assert optimized.orders != paper_order.orders
    working = Working(300, 180, 41)
    assert optimized.cycle_s(working) < paper_order.cycle_s(working)
