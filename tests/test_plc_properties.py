"""Properties of the PLC over any job on any tray (hypothesis), at speed factor 0.

- every culled cell ends replanted or reported failed, and what is reported matches the truth
  where the jaw can know it;
- no axis ever leaves its stroke once homed;
- X and Y never move while the jaw or what it carries is below the clearance envelope, except over
  the cell it leaves or goes to with the load above that cell's top (blended motion), and with
  plc.motion = "sequential" never while Z is below the travel plane;
- an e-stop at any step stops all motion within one scan.
"""

import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from core.contract.vocabulary import CellResult, Command, CommandResult, State
from core.pick_model import PickPhysics
from core.tray import TraySpec
from plc_emulator.sequencer import CYCLE
from plc_emulator.virtual import BAD, EMPTY, FALLEN, REPLANTED, ScriptedPlant, VirtualPlc, fast_config

pytestmark = pytest.mark.slow  # about 15 s: hypothesis drives ~90 jobs
CONFIG = fast_config()
SETTINGS = settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
NEAR_HOME = {"x": 30.0, "y": 20.0, "z": 10.0}


class WatchedPlant(ScriptedPlant):
    """Checks every scan's outputs: strokes and the Z-before-XY rule, on the real carriage positions."""

    runtime = None
    worked: list = [None, None]  # the last two cells the job was at

    def exchange(self, outputs, dt_s):
        prev = self.outputs
        rt = self.runtime
        if rt is not None and rt.gantry.homed and rt.state != State.HOMING:
            for axis, value in zip(("x", "y", "z"), (outputs.x_mm, outputs.y_mm, outputs.z_mm), strict=True):
                stroke = getattr(CONFIG.axes, axis).stroke_mm
                assert -0.1 <= value <= stroke + 0.1, f"{axis} at {value} outside its stroke"
            counted = rt.gantry.position_mm()
            assert all(0.0 <= v <= getattr(CONFIG.axes, a).stroke_mm for a, v in zip("xyz", counted, strict=True))
        if (outputs.x_mm, outputs.y_mm) != (prev.x_mm, prev.y_mm) and rt is not None and rt.gantry.z.homed:
            self.check_clearance(rt, prev)  # where the head was while XY moved (it may have stopped by now)
        return super().exchange(outputs, dt_s)

    def check_clearance(self, rt, o) -> None:
        """The envelope from the configuration and the plant's own geometry (not the PLC's planner)."""
        params = rt.status().parameters
        top = min(CONFIG.work_station.z_top_mm, CONFIG.supply.z_top_mm)
        carrying = o.jaw_closed
        hang = self.spec.depth_mm - params["picking_depth_mm"] if carrying else 0.0
        lift = max(params["safe_height_mm"], hang + CONFIG.pick.plug_clearance_mm) if carrying else params["safe_height_mm"]
        if o.z_mm <= top - lift + 0.1:
            return
        job = rt.sequencer
        over = []
        if job is not None and job.cell_index is not None:
            if job.cell_index != self.worked[-1]:
                self.worked = [self.worked[-1], job.cell_index]
            for index in {i for i in self.worked if i is not None}:  # the cell it goes to, and the one it just left
                over.append((self.work_frame, self.spec, index, CONFIG.work_station.z_top_mm))
        for index in range(self.supply_spec.cell_count):
            over.append((self.supply_frame, self.supply_spec, index, CONFIG.supply.z_top_mm))
        for frame, spec, index, cell_top in over:
            cell = spec.cell_at(index)
            cx, cy = frame.machine_xy(cell.row, cell.col)
            half = min(spec.cell_top_x_mm, spec.cell_top_y_mm) / 2 + 0.1
            if abs(o.x_mm - cx) <= half and abs(o.y_mm - cy) <= half and o.z_mm + hang <= cell_top + 0.1:
                return
        raise AssertionError(f"XY moved with the jaw at Z {o.z_mm:.2f} (load {hang:.1f} mm below) under the clearance "
                             f"{top - lift:.2f} outside the cell it works, at ({o.x_mm:.1f}, {o.y_mm:.1f})")


@st.composite
def jobs(draw):
    rows = draw(st.integers(1, 8))
    cols = draw(st.integers(1, 12))
    spec = CONFIG.tray.tray_spec(f"{rows}x{cols}")
    cells = draw(st.sets(st.integers(0, spec.cell_count - 1), max_size=min(10, spec.cell_count)))
    depth = draw(st.floats(5.0, 45.0))
    return spec, sorted(cells), depth, draw(st.integers(0, 10_000))


def make_rig(spec, cells, seed):
    plant = WatchedPlant(CONFIG, spec, cells, physics=PickPhysics(seed), supply_spec=spec)
    rig = VirtualPlc(spec, config=CONFIG, plant=plant, start_mm=NEAR_HOME, seed=seed)
    plant.runtime = rig.rt
    rig.home()
    rig.to_wait_job()
    rig.rt.stage_job(tray_rows=spec.rows, tray_cols=spec.cols)
    rig.send(Command.SUPPLY_REPLACED)  # a supply tray of the staged job's size
    return rig


def run_job(rig, timeout_s=2000.0):
    rt = rig.rt
    end = rt.now_s + timeout_s
    while rt.now_s < end:
        rt.run_until(lambda r: r.state != State.AUTO_WORKING, end - rt.now_s)
        if rt.state == State.ALARM and rt.status().alarm_name == "SUPPLY_EXHAUSTED":
            rig.plant.load_supply(rig.spec)
            assert rig.send(Command.SUPPLY_REPLACED) == CommandResult.ACCEPTED
            continue
        return
    raise AssertionError("job did not end")


# found by this test: in a 4x1 tray at a 6 mm picking depth an XY step ended at once (nothing to move) while Z
# still rose, and the blend started the next Z move over the moving Z axis (program fault)
SHALLOW_4X1 = TraySpec(rows=4, cols=1, outer_x_mm=540.0, outer_y_mm=280.0, pitch_x_mm=520.0, pitch_y_mm=65.0,
                       cell_top_x_mm=457.6, cell_top_y_mm=57.2, depth_mm=68.2, name="4x1")
# found by this test in a fresh-clone run: the supply tray (a 1x2, as the job's) ran out after the first cell; the jaw's
# rise from the discard box ended by blend into the fetch, the fetch had to wait for a new supply tray, the alarm's
# controlled stop halted the rise below the travel plane, and the fetch resumed after the swap over the lowered jaw
WIDE_1X2 = TraySpec(rows=1, cols=2, outer_x_mm=540.0, outer_y_mm=280.0, pitch_x_mm=260.0, pitch_y_mm=260.0,
                    cell_top_x_mm=228.8, cell_top_y_mm=228.8, depth_mm=70.0, name="1x2")


@SETTINGS
@given(jobs())
@example(job=(SHALLOW_4X1, [0, 1], 6.0, 0))
@example(job=(WIDE_1X2, [0, 1], 6.0, 1))
def test_any_job_ends_with_every_culled_cell_replanted_or_reported_failed(job):
    spec, cells, depth, seed = job
    rig = make_rig(spec, cells, seed)
    rig.rt.set_parameter("picking_depth_mm", depth)
    result = rig.start_job(cells)
    if depth > spec.depth_mm:
        assert result == CommandResult.REFUSED_TRAY_DOES_NOT_FIT and "exceeds" in rig.rt.status().command_message
        return
    assert result == CommandResult.ACCEPTED, rig.rt.status().command_message
    run_job(rig)
    s = rig.rt.status()
    assert s.state in (State.AUTO_RELEASE, State.AUTO_WAIT_TRAY) and s.alarm_code == 0
    truth = rig.plant.work
    for index, result in enumerate(s.cell_results):
        if index not in cells:
            assert result == CellResult.NOT_IN_JOB and truth[index] != EMPTY
        elif result == CellResult.OK:
            assert truth[index] in (REPLANTED, FALLEN)
        elif result == CellResult.CULL_FAILED:
            assert truth[index] == BAD
        else:
            assert result == CellResult.REPLANT_FAILED and truth[index] == EMPTY
    assert s.replanted_ok + s.replant_failed + s.cull_failed == len(cells) == s.cells_done
    assert rig.plant.tally.discarded == s.culled_ok
    assert rig.xy_moves  # every one of them was checked against the envelope, scan by scan, by the plant


STEP_NAMES = [s.name for s in CYCLE]


def job_at_step(job, step, extra_scans, fallback_cells):
    """A rig whose job has reached `step` (or ended), then `extra_scans` more."""
    spec, cells, _depth, seed = job
    if not cells or spec.depth_mm < 40:
        cells, spec = fallback_cells, CONFIG.tray.tray_spec("50")
    rig = make_rig(spec, cells, seed)
    assert rig.start_job(cells) == CommandResult.ACCEPTED
    rig.rt.run_until(lambda r: r.sequencer is None or r.sequencer.step_name == step, 200)
    for _ in range(extra_scans):
        rig.rt.scan()
    return rig, cells


@SETTINGS
@given(jobs(), st.sampled_from(STEP_NAMES), st.integers(0, 40), st.sampled_from(["command", "coil", "input"]))
def test_estop_at_any_step_stops_all_motion_within_one_scan(job, step, extra_scans, how):
    rig, _cells = job_at_step(job, step, extra_scans, [0])
    rt = rig.rt
    rig.press_estop(how)
    frozen = rt.gantry.true_position_mm()
    jaw = rig.plant.outputs.jaw_closed
    for _ in range(10):  # the first of these is the scan that reads it: nothing moves in it any more
        rt.scan()
        assert rt.gantry.true_position_mm() == frozen
        assert not rig.plant.outputs.belt_run and rig.plant.outputs.jaw_closed == jaw
    assert rt.state == State.ESTOP and not rt.status().homed


# found by this test in a fresh-clone run: a 1x1 supply tray (as the job's) whose one seedling the pick physics lost
# ran out at `raise_discard`; the PLC was in its SUPPLY_EXHAUSTED alarm, where STOP and PAUSE are refused (the
# contract: an alarm is active), so the operator's way on is a new supply tray first
ONE_CELL = TraySpec(rows=1, cols=1, outer_x_mm=540.0, outer_y_mm=280.0, pitch_x_mm=520.0, pitch_y_mm=260.0,
                    cell_top_x_mm=457.6, cell_top_y_mm=228.8, depth_mm=70.0, name="1x1")


@SETTINGS
@given(jobs(), st.sampled_from(STEP_NAMES), st.integers(0, 30), st.booleans())
@example(job=(ONE_CELL, [0], 5.0, 1), step="raise_discard", extra_scans=0, stop=True)
@example(job=(ONE_CELL, [0], 5.0, 1), step="raise_discard", extra_scans=0, stop=False)
def test_pause_resume_and_stop_work_at_any_step(job, step, extra_scans, stop):
    rig, cells = job_at_step(job, step, extra_scans, [0, 1])
    rt = rig.rt
    if rt.state == State.ALARM:
        assert rt.status().alarm_name == "SUPPLY_EXHAUSTED"
        assert rig.send(Command.STOP) == CommandResult.REFUSED_ALARM
        rig.plant.load_supply(rig.spec)
        assert rig.send(Command.SUPPLY_REPLACED) == CommandResult.ACCEPTED
    if rt.sequencer is None:
        return
    in_hand = rt.sequencer.cell_index
    if stop:
        assert rig.send(Command.STOP) == CommandResult.ACCEPTED
    else:
        assert rig.send(Command.PAUSE) == CommandResult.ACCEPTED
        rt.run_until(lambda r: r.sequencer is None or r.sequencer.paused, 30)
        held = rt.gantry.true_position_mm()
        rt.run_for(3.0)
        assert rt.gantry.true_position_mm() == held and rt.state == State.PAUSED
        assert rig.send(Command.RESUME) == CommandResult.ACCEPTED
    run_job(rig)
    s = rt.status()
    assert s.alarm_code == 0 and rt.sequencer is None
    truth = rig.plant.work
    for index in cells:
        result = s.cell_results[index]
        if stop and index > in_hand:
            assert result == CellResult.ABANDONED and truth[index] == BAD
        else:  # the cell in hand was finished safely: never left emptied without a replant or a report
            assert result in (CellResult.OK, CellResult.CULL_FAILED, CellResult.REPLANT_FAILED)
            assert truth[index] != EMPTY or result == CellResult.REPLANT_FAILED
