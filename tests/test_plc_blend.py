"""The PLC's blended motion and its supply choice, against the paper's sequential cycle.

- "sequential" + "row-major" is today's cycle step for step: the timings below were recorded on
  main (ea3c469, before blending existed) for the same job, seed and physics;
- "blended" works the same cells to the same results, faster, and the cycle-time model
  (core.cycle_model) predicts what the emulator measures;
- an e-stop while Z and XY move together stops everything in the scan that reads it;
- "nearest" takes the supply seedling quickest to fetch and carry, says which one each cell got,
  skips empty supply cells and still stops at an exhausted tray.
"""

import pytest

from core.contract.vocabulary import CellResult, Command, State
from core.cycle_model import CycleModel, Working
from core.motion import trapezoid_s
from core.pick_model import PickPhysics
from plc_emulator.virtual import VirtualPlc, fast_config, paper_config

PAPER = {"plc": {"motion": "sequential"}, "cull": {"supply_order": "row-major"}}  # over the defaults' speeds
BLENDED = {"plc": {"motion": "blended"}, "cull": {"supply_order": "row-major"}}
MAIN_CYCLES_S = {3: 5.66, 8: 6.39, 12: 4.79, 27: 1.32, 41: 4.47, 49: 6.64}  # main ea3c469, seed 5, cells below
MAIN_JOB_S = 29.27


class Perfect(PickPhysics):
    def cull_succeeds(self, *args) -> bool:
        return True

    def replant_outcome(self, *args) -> str:
        return "ok"


def run(cells, overrides, *, physics=None, holes="50", empty_supply=(), paper=False):
    cfg = (paper_config if paper else fast_config)(**overrides, tray={"spec": holes})
    rig = VirtualPlc(cfg.tray.tray_spec(holes), cells, config=cfg, physics=physics or Perfect(0))
    rig.plant.load_supply(rig.spec, empty_cells=empty_supply)
    rig.home()
    rig.to_wait_job()
    rig.start_job(cells)
    assert rig.finish_job(), rig.rt.status().alarm_name
    return rig


def test_sequential_row_major_is_mains_cycle_step_for_step():
    rig = run((3, 8, 12, 27, 41, 49), {}, physics=PickPhysics(5), paper=True)
    job = rig.rt.last_job
    assert {c: round(v, 3) for c, v in job.cycle_s.items()} == MAIN_CYCLES_S
    assert round(job.elapsed_s(0), 3) == MAIN_JOB_S and len(job.timings) == 85
    assert job.supply_cells == {3: 0, 8: 1, 12: 2, 41: 3, 49: 4}  # cell 27's plug stayed: no seedling fetched


@pytest.mark.parametrize("holes", ["21", "32", "50", "72"])
def test_blending_works_the_same_cells_faster_as_the_model_predicts(holes):
    cfg = fast_config(tray={"spec": holes})
    cells = list(range(0, cfg.tray.tray_spec(holes).cell_count, 5))
    measured = {}
    for name, overrides in (("sequential", PAPER), ("blended", BLENDED)):
        rig = run(cells, overrides, holes=holes)
        job = rig.rt.last_job
        assert all(job.results[c] == CellResult.OK for c in cells)
        assert rig.plant.tally.discarded == len(cells) and rig.plant.tally.debris == 0
        measured[name] = [job.cycle_s[c] for c in cells]
        model = CycleModel(rig.config, rig.spec, Working.from_config(rig.config))
        predicted = model.job_s(cells, start=(*model.cell_xy(cells[0]), model.travel_z))
        # the first cycle starts from wherever the head was parked; the rest must agree within 1 %
        assert sum(predicted[1:]) == pytest.approx(sum(measured[name][1:]), rel=0.01)
    assert sum(measured["blended"]) < 0.95 * sum(measured["sequential"])


def test_estop_while_z_and_xy_move_together_stops_all_within_one_scan():
    cfg = fast_config(**BLENDED)
    rig = VirtualPlc(cfg.tray.tray_spec(), (12,), config=cfg, physics=Perfect(0))
    rig.home()
    rig.to_wait_job()
    rig.start_job([12])
    g = rig.rt.gantry
    assert rig.rt.run_until(lambda r: g.z.busy and g.xy_busy, 30), "no blend happened"
    rig.press_estop("command")
    frozen = g.true_position_mm()
    for _ in range(5):
        rig.rt.scan()
        assert g.true_position_mm() == frozen
    assert rig.rt.state == State.ESTOP and not (g.z.busy or g.xy_busy)


def leg_s(rig, a, b, speeds):
    ax = rig.config.axes
    return max(trapezoid_s(b[0] - a[0], speeds[0], ax.x.accel_mm_s2), trapezoid_s(b[1] - a[1], speeds[1], ax.y.accel_mm_s2))


def test_nearest_supply_takes_the_quickest_seedling_and_says_which():
    cells = (0, 9, 40, 49)  # the four corners of the 50-hole tray
    rig = run(cells, {"cull": {"supply_order": "nearest"}})
    job = rig.rt.last_job
    got = job.supply_cells
    assert set(got) == set(cells) and len(set(got.values())) == 4
    layout = job.layout
    travel = tuple(getattr(rig.config.axes, a).travel_speed_mm_s for a in "xy")
    working = tuple(getattr(rig.config.axes, a).working_speed_mm_s for a in "xy")
    taken = set()
    for cell in cells:  # each choice was the quickest of the cells still there, from the discard box
        target = layout.work.machine_xy(rig.spec.cell_at(cell).row, rig.spec.cell_at(cell).col)

        def cost(i, target=target):
            c = rig.spec.cell_at(i)
            xy = layout.supply.machine_xy(c.row, c.col)
            return leg_s(rig, layout.discard_xy_mm, xy, travel) + leg_s(rig, xy, target, working)

        free = [i for i in range(rig.spec.cell_count) if i not in taken]
        assert cost(got[cell]) == pytest.approx(min(cost(i) for i in free))
        taken.add(got[cell])
    assert [rig.plant.supply[i] for i in got.values()] == [False] * 4
    assert rig.rt.status().supply_remaining == rig.spec.cell_count - 4
    # a row-major job of the same cells takes supply cells 0..3 and carries longer
    paper = run(cells, {"cull": {"supply_order": "row-major"}})
    assert sorted(paper.rt.last_job.supply_cells.values()) == [0, 1, 2, 3]


def test_nearest_supply_skips_empty_cells_and_stops_when_the_tray_is_exhausted():
    first = run((20,), {"cull": {"supply_order": "nearest"}})
    favourite = first.rt.last_job.supply_cells[20]
    rig = run((20,), {"cull": {"supply_order": "nearest"}}, empty_supply=(favourite,))
    job = rig.rt.last_job
    assert job.results[20] == CellResult.OK and job.counts["supply_empty_cells"] == 1
    assert job.supply_cells[20] != favourite
    # every cell but one taken: the second cell of the job finds the tray exhausted
    cfg = fast_config(cull={"supply_order": "nearest"})
    rig = VirtualPlc(cfg.tray.tray_spec(), (1, 2), config=cfg, physics=Perfect(0))
    rig.home()
    rig.to_wait_job()
    rig.rt.supply.next_index = rig.spec.cell_count - 1
    rig.start_job([1, 2])
    assert rig.rt.run_until(lambda r: r.state == State.ALARM, 100)
    assert rig.rt.status().alarm_name == "SUPPLY_EXHAUSTED"
    rig.plant.load_supply(rig.spec)
    assert rig.send(Command.SUPPLY_REPLACED).name == "ACCEPTED"
    assert rig.finish_job()
    assert rig.rt.last_job.results[1] == rig.rt.last_job.results[2] == CellResult.OK


def test_a_controlled_stop_mid_blend_lets_a_rising_z_finish_its_lift():
    cfg = fast_config(**BLENDED)
    rig = VirtualPlc(cfg.tray.tray_spec(), (12,), config=cfg, physics=Perfect(0))
    rig.home()
    rig.to_wait_job()
    rig.start_job([12])
    g, rt = rig.rt.gantry, rig.rt
    rising = lambda r: g.z.busy and g.xy_busy and g.z.velocity(r.now_s) < 0  # noqa: E731
    assert rt.run_until(rising, 30), "no blend out of a cell happened"
    target = g.z.underway(rt.now_s).end_mm
    g.controlled_stop(rt.now_s)
    assert g.z.busy and "stopping" in (g.x.mode, g.y.mode)
    for _ in range(200):
        rt.gantry.update(rt.now_s)
        rt.clock.begin_scan()
        rt.clock.end_scan()
    assert not g.busy and g.z.mm == pytest.approx(target, abs=0.05)  # Z went on to the travel plane


def test_an_empty_supply_cell_is_not_named_as_the_cells_supply():
    rig = run((20,), {"cull": {"supply_order": "row-major"}}, empty_supply=(0,))
    job = rig.rt.last_job
    assert job.supply_cells == {20: 1} and job.counts["supply_empty_cells"] == 1 and 0 in rig.rt.supply.taken
