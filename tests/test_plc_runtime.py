"""The PLC runtime through its bus-facing API, against the scripted plant (plc_emulator/virtual.py)."""

import statistics
import time

import pytest

from core.contract.vocabulary import CellResult, Command, CommandResult, State
from core.pick_model import PickPhysics
from core.tray import parse_tray_spec
from plc_emulator.refused import Refused
from plc_emulator.runtime import PlcRuntime
from plc_emulator.virtual import BAD, FALLEN, REPLANTED, ScriptedConveyor, ScriptedPlant, VirtualPlc, fast_config, paper_config

R = CommandResult


class Perfect(PickPhysics):
    """Every pick works: for tests about the sequence rather than the odds."""

    def cull_succeeds(self, *a):
        return True

    def replant_outcome(self, *a):
        return "ok"


def working_rig(bad=(0, 5, 17, 44), physics=None, **kw) -> VirtualPlc:
    rig = VirtualPlc(bad_cells=bad, physics=physics or Perfect(0), **kw)
    rig.home()
    rig.to_wait_job()
    return rig


def test_refusals_carry_a_code_and_a_reason():
    rig = VirtualPlc()
    rt = rig.rt
    assert rig.send(Command.AUTO_ON) == R.REFUSED_NOT_HOMED
    assert "not homed" in rt.status().command_message
    assert rig.send(Command.JOG) == R.REFUSED_NOT_HOMED
    assert rig.send(Command.RESUME) == R.REFUSED_STATE
    assert "only in PAUSED" in rt.status().command_message
    rig.home()
    assert rig.send(Command.JAW_CLOSE) == R.REFUSED_STATE
    assert rig.send(Command.AUTO_ON) == R.ACCEPTED
    assert rig.send(Command.JOG) == R.REFUSED_STATE  # no jog in AUTO
    assert rig.start_job([1]) == R.REFUSED_NO_TRAY
    assert rt.status().command_result == R.REFUSED_NO_TRAY and rt.status().command_ack_seq == rig.seq


def test_a_repeated_sequence_number_is_not_executed_again():
    rig = VirtualPlc()
    assert rig.rt.command(7, Command.HOME) == R.ACCEPTED
    assert rig.rt.state == State.HOMING
    rig.rt.run_until(lambda r: r.state == State.IDLE, 200)
    assert rig.rt.command(7, Command.HOME) == R.ACCEPTED  # the kept result, not a second homing
    assert rig.rt.command(8, 99) == R.REFUSED_UNKNOWN_COMMAND and "unknown command 99" in rig.rt.status().command_message
    assert rig.rt.state == State.IDLE
    assert rig.rt.command(0, Command.HOME) == R.ACCEPTED and rig.rt.state == State.HOMING  # 0 differs from 7


def test_homing_raises_z_before_x_and_y_move():
    rig = VirtualPlc(start_mm={"x": 800.0, "y": 300.0, "z": 200.0})
    rig.send(Command.HOME)
    rt = rig.rt
    while rt.state == State.HOMING:
        rt.scan()
        x, y, z = rt.gantry.true_position_mm()
        if not rt.gantry.z.homed:
            assert (x, y) == (800.0, 300.0)
    assert rt.state == State.IDLE and rt.status().homed
    s = rt.status()
    assert (s.x_mm, s.y_mm, s.z_mm) == (0.0, 0.0, 0.0) and s.inputs.z_home and s.inputs.x_home


def test_a_job_culls_row_by_row_and_replants_from_the_supply_in_order():
    rig = working_rig(config=paper_config())
    assert rig.start_job([44, 0, 17, 5]) == R.ACCEPTED
    assert rig.rt.state == State.AUTO_WORKING and rig.rt.status().job_id_active == 1
    assert rig.finish_job()
    s = rig.rt.status()
    worked = [t.cell_index for t in s.step_timings if t.step == "to_cell"]
    assert worked == [0, 5, 17, 44]  # row 1 first, left to right
    assert s.cell_results[0] == s.cell_results[44] == CellResult.OK and s.cell_results[1] == CellResult.NOT_IN_JOB
    assert (s.culled_ok, s.replanted_ok, s.cull_failed, s.replant_failed) == (4, 4, 0, 0)
    assert s.cells_done == 4 and s.cells_done_set == {0, 5, 17, 44}
    # truth: the four bad cells now hold replants taken from supply cells 1..4 in row-major order
    assert [rig.plant.work[i] for i in (0, 5, 17, 44)] == [REPLANTED] * 4
    assert rig.plant.supply[:4] == [False] * 4 and all(rig.plant.supply[4:])
    assert s.supply_remaining == 46 and rig.plant.tally.discarded == 4
    assert rig.rt.state == State.AUTO_RELEASE
    assert rig.rt.run_until(lambda r: r.state == State.AUTO_WAIT_TRAY, 30)
    assert rig.conveyor.released == 1 and rig.rt.status().job_id_active == 0


def test_every_step_and_cycle_is_timed():
    rig = working_rig(bad=(12, 13), config=paper_config())
    rig.start_job([12, 13])
    rig.finish_job()
    s = rig.rt.status()
    names = [t.step for t in s.step_timings if t.cell_index == 13]
    assert names == ["to_cell", "descend_cull", "close_cull", "lift_cull", "to_discard", "lower_discard", "open_discard",
                     "raise_discard", "to_supply", "descend_supply", "close_supply", "lift_supply", "to_cell_replant",
                     "descend_replant", "open_replant", "lift_replant"]
    cycle = sum(t.duration_s for t in s.step_timings if t.cell_index == 13)
    assert s.cell_cycle_s[13] == pytest.approx(cycle)
    breakdown = s.step_breakdown_s()
    assert breakdown["close_cull"] == pytest.approx(rig.config.jaw.close_time_s, abs=0.011)
    # a seedling is carried at the working speed, an empty jaw at the travel speed
    assert breakdown["lift_cull"] > breakdown["descend_cull"]


def test_the_plc_learns_failed_picks_from_the_jaw_alone():
    single_pass = fast_config(pick={"cull_retries": 0, "replant_retries": 0})  # every failure ends its cell (no retry in the job)
    rig = working_rig(bad=range(50), physics=PickPhysics(3), config=single_pass)
    rig.start_job(range(50))
    rig.rt.run_until(lambda r: r.state != State.AUTO_WORKING, 2000)
    rt = rig.rt
    if rt.state == State.ALARM:  # 50 cells use up the supply tray
        assert rt.status().alarm_name == "SUPPLY_EXHAUSTED"
        rig.plant.load_supply(rig.spec)
        assert rig.send(Command.SUPPLY_REPLACED) == R.ACCEPTED
        assert rig.finish_job()
    s = rt.status()
    truth = rig.plant.work
    still_bad = {i for i, v in enumerate(truth) if v == BAD}
    assert still_bad == {i for i, r in enumerate(s.cell_results) if r == CellResult.CULL_FAILED}
    assert s.cull_failed == len(still_bad) > 0
    # what the PLC calls replanted is either really replanted or fell over after planting (it cannot see that)
    ok = {i for i, r in enumerate(s.cell_results) if r == CellResult.OK}
    assert {truth[i] for i in ok} <= {REPLANTED, FALLEN} and FALLEN in {truth[i] for i in ok}
    dropped = {i for i, r in enumerate(s.cell_results) if r == CellResult.REPLANT_FAILED}
    assert dropped and all(truth[i] == "empty" for i in dropped)
    assert s.culled_ok == s.replanted_ok + s.replant_failed == 50 - s.cull_failed


def test_empty_supply_cells_are_skipped_not_failed():
    rig = working_rig(bad=(3, 4), config=paper_config())
    rig.plant.load_supply(rig.spec, empty_cells=(0, 1, 2))
    rig.start_job([3, 4])
    rig.finish_job()
    s = rig.rt.status()
    assert s.replanted_ok == 2 and s.replant_failed == 0
    assert rig.plant.work[3] == rig.plant.work[4] == REPLANTED
    assert s.supply_remaining == 45  # three empty cells looked at, two seedlings taken


def test_supply_exhausted_waits_and_resumes_after_replacement():
    rig = working_rig(bad=(1, 2, 3))
    rig.rt.supply.next_index = rig.spec.cell_count - 1  # one seedling left
    rig.start_job([1, 2, 3])
    assert rig.rt.run_until(lambda r: r.state == State.ALARM, 100)
    s = rig.rt.status()
    assert s.alarm_name == "SUPPLY_EXHAUSTED" and s.replanted_ok == 1 and s.culled_ok == 2
    assert rig.send(Command.RESET_ALARM) == R.REFUSED_ALARM and "supply tray replaced" in rig.rt.status().command_message
    rig.rt.run_for(5.0)
    assert rig.rt.status().x_mm == s.x_mm  # it waits in place
    rig.plant.load_supply(rig.spec)
    assert rig.send(Command.SUPPLY_REPLACED) == R.ACCEPTED and rig.rt.state == State.AUTO_WORKING
    assert rig.finish_job()
    assert [rig.plant.work[i] for i in (1, 2, 3)] == [REPLANTED] * 3 and rig.rt.status().supply_remaining == 48


def test_a_supply_tray_of_another_size_stops_the_job():
    spec21 = parse_tray_spec("21")
    cfg = fast_config()
    plant = ScriptedPlant(cfg, spec21, (2,), physics=Perfect(0), supply_spec=spec21)
    rig = VirtualPlc(spec21, config=cfg, plant=plant)
    rig.home()
    rig.to_wait_job()
    rig.start_job([2])
    assert rig.rt.run_until(lambda r: r.state == State.ALARM, 60)
    assert rig.rt.status().alarm_name == "SUPPLY_WRONG_SIZE" and rig.rt.status().supply_tray == "5x10"
    rig.send(Command.SUPPLY_REPLACED)
    assert rig.finish_job() and plant.work[2] == REPLANTED and rig.rt.status().supply_tray == "3x7"


def test_pause_holds_after_the_current_step_and_resume_finishes():
    rig = working_rig()
    rig.start_job([0, 5])
    rt = rig.rt
    rt.run_until(lambda r: r.sequencer.step_name == "to_discard", 30)
    assert rig.send(Command.PAUSE) == R.ACCEPTED and rt.state == State.PAUSED
    rt.run_until(lambda r: not r.gantry.busy, 10)
    held = rt.status()
    rt.run_for(10.0)
    later = rt.status()
    assert (held.x_mm, held.y_mm, held.z_mm) == (later.x_mm, later.y_mm, later.z_mm)
    assert later.step == "" and later.culled_ok == 1 and later.replanted_ok == 0
    assert rig.send(Command.RESUME) == R.ACCEPTED
    assert rig.finish_job() and rt.status().replanted_ok == 2


def test_stop_finishes_the_cell_in_hand_and_abandons_the_rest():
    rig = working_rig(bad=(0, 5, 17))
    rig.start_job([0, 5, 17])
    rt = rig.rt
    rt.run_until(lambda r: r.sequencer.cell_index == 5 and r.sequencer.step_name == "descend_cull", 60)
    assert rig.send(Command.STOP) == R.ACCEPTED
    assert rig.finish_job()
    s = rt.status()
    assert [s.cell_results[i] for i in (0, 5, 17)] == [CellResult.OK, CellResult.OK, CellResult.ABANDONED]
    assert rig.plant.work[5] == REPLANTED and rig.plant.work[17] == BAD
    assert rt.run_until(lambda r: r.state == State.AUTO_WAIT_JOB and not r.gantry.busy, 10)  # the tray stays
    assert rig.start_job([17], job_id=2) == R.ACCEPTED and rig.finish_job() and rig.plant.work[17] == REPLANTED


@pytest.mark.parametrize("how", ["command", "coil", "input"])
def test_estop_stops_everything_within_one_scan_and_needs_release_reset_and_homing(how):
    rig = working_rig()
    rt = rig.rt
    rig.start_job([0, 5, 17, 44])
    rt.run_until(lambda r: r.gantry.x.busy and abs(r.gantry.x.velocity(r.now_s)) > 100, 60)
    rig.press_estop(how)
    frozen = rt.gantry.true_position_mm()
    for _ in range(20):
        rt.scan()
        assert rt.gantry.true_position_mm() == frozen
        assert not rig.plant.outputs.belt_run
    s = rt.status()
    assert s.state == State.ESTOP and s.alarm_name == "ESTOP" and not s.homed
    assert CellResult.ABANDONED in s.cell_results and s.job_id_active == 0
    if how != "command":
        assert rig.send(Command.RESET_ALARM) == R.REFUSED_ESTOP
        rt.set_estop_coil(False)
        rig.plant.estop_pressed = False
        rt.scan()
    assert rig.send(Command.RESET_ALARM) == R.ACCEPTED and rt.state == State.BOOT
    assert rig.send(Command.AUTO_ON) == R.REFUSED_NOT_HOMED
    rig.home()


SHORT_WATCHDOG_S = 0.3  # the host watchdog counts wall-clock time too: a short one keeps the real waits short


def _watchdog_config():
    return fast_config(bus={"host_heartbeat_timeout_s": SHORT_WATCHDOG_S})


def test_host_watchdog_lifts_stops_alarms_and_resumes_after_reset():
    rig = working_rig(bad=(0, 5), config=_watchdog_config())
    rt = rig.rt
    rt.host_heartbeat(1)
    rig.start_job([0, 5])
    beat = 1
    while not (rt.sequencer.step_name == "descend_replant" and rt.gantry.z.busy):
        beat += 1
        rt.host_heartbeat(beat)
        rt.scan()
    time.sleep(SHORT_WATCHDOG_S + 0.05)  # the host falls silent, in the real world too
    rt.run_until(lambda r: r.state == State.ALARM, SHORT_WATCHDOG_S + 1)
    s = rt.status()
    assert s.alarm_name == "HOST_WATCHDOG" and not rig.plant.outputs.belt_run
    rt.run_for(3.0)
    s = rt.status()
    assert s.z_mm == pytest.approx(rt.sequencer.layout.travel_z_mm, abs=0.01) and not rt.gantry.busy
    assert rt.gantry.jaw.closed and rt.status().inputs.jaw_gripping  # still holding the seedling, lifted clear
    rt.host_heartbeat(beat + 1)
    assert rig.send(Command.RESET_ALARM) == R.ACCEPTED and rt.state == State.AUTO_WORKING
    for _ in range(100000):
        if rt.sequencer is None:
            break
        beat += 1
        rt.host_heartbeat(beat)
        rt.scan()
    assert rt.status().cell_results[0] == rt.status().cell_results[5] == CellResult.OK
    assert rig.plant.work[0] == rig.plant.work[5] == REPLANTED and rig.plant.tally.debris == 0


def test_watchdog_is_armed_only_by_a_first_heartbeat_and_then_watches_every_state():
    rig = working_rig(config=_watchdog_config())
    time.sleep(SHORT_WATCHDOG_S + 0.05)
    rig.rt.run_for(10.0)
    assert rig.rt.state == State.AUTO_WAIT_JOB  # never beaten: not watched
    rig.send(Command.AUTO_OFF)
    rig.rt.host_heartbeat(5)
    time.sleep(SHORT_WATCHDOG_S + 0.05)
    rig.rt.run_for(SHORT_WATCHDOG_S - 0.05)
    assert rig.rt.state == State.IDLE
    rig.rt.run_for(0.1)
    assert rig.rt.status().alarm_name == "HOST_WATCHDOG"
    rig.rt.host_heartbeat(6)
    assert rig.send(Command.RESET_ALARM) == R.ACCEPTED and rig.rt.state == State.IDLE


def test_the_watchdog_needs_the_timeout_in_plc_time_and_in_wall_clock_time():
    rig = working_rig(config=_watchdog_config())
    rt = rig.rt
    rig.send(Command.AUTO_OFF)
    # PLC time far past the timeout (a stepped runtime, as at speed factor 0), wall time not: a healthy host
    rt.host_heartbeat(1)
    rt.run_for(10 * SHORT_WATCHDOG_S)
    assert rt.status().alarm_code == 0
    # then the wall clock passes it too: the very next scan trips
    time.sleep(SHORT_WATCHDOG_S + 0.05)
    assert rt.status().alarm_code == 0
    rt.scan()
    assert rt.status().alarm_name == "HOST_WATCHDOG"
    # the other way round (an emulator slower than real time): wall time past it, PLC time not yet
    rt.host_heartbeat(2)
    assert rig.send(Command.RESET_ALARM) == R.ACCEPTED
    time.sleep(SHORT_WATCHDOG_S + 0.05)
    rt.run_for(SHORT_WATCHDOG_S - 0.02)
    assert rt.status().alarm_code == 0
    rt.run_for(0.02 + 2 * rt.clock.scan_s)  # the timeout and a scan
    assert rt.status().alarm_name == "HOST_WATCHDOG"


@pytest.mark.parametrize("factor", [0.0, 1.0, 20.0])
def test_a_healthy_host_never_trips_the_watchdog_and_a_silent_one_does_at_any_speed_factor(factor):
    rig = working_rig(config=_watchdog_config())
    rt = rig.rt
    rig.send(Command.AUTO_OFF)
    rt.set_speed_factor(factor)
    rt.start()
    try:
        beats = 0
        while beats < 16:  # 0.8 s of real time: at factor 0 or 20 many times the timeout in PLC time
            beats += 1
            rt.host_heartbeat(beats)
            time.sleep(0.05)
        assert rt.status().alarm_code == 0 and rt.state == State.IDLE
        deadline = time.monotonic() + 10.0  # the host stops beating: an alarm must follow (generous for a busy CPU)
        while rt.status().alarm_code == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert rt.status().alarm_name == "HOST_WATCHDOG"
    finally:
        rt.stop()


def test_parameters_and_job_staging_refuse_with_the_bus_kinds():
    rig = working_rig()
    rt = rig.rt
    with pytest.raises(Refused) as e:
        rt.set_parameter("x_speed", 100)
    assert e.value.kind == "illegal_address"
    with pytest.raises(Refused) as e:
        rt.set_parameter("x_speed_mm_s", 4000)
    assert e.value.kind == "illegal_value" and "1 .. 3000" in str(e.value)
    with pytest.raises(Refused) as e:
        rt.set_parameter("picking_depth_mm", 200)
    assert e.value.kind == "illegal_value"
    rt.set_parameter("x_speed_mm_s", 250)
    assert rt.status().parameters["x_speed_mm_s"] == 250
    with pytest.raises(Refused) as e:
        rt.stage_job(tray_rows=5, tray_cols=10, cull_mask=frozenset({50}))
    assert e.value.kind == "illegal_value" and "outside the staged 5x10 tray" in str(e.value)
    with pytest.raises(Refused):
        rt.stage_job(job_id=0)
    rig.start_job([1, 2])
    with pytest.raises(Refused) as e:
        rt.set_parameter("z_speed_mm_s", 200)
    assert e.value.kind == "busy"
    rt.set_parameter("jog_distance_mm", 5.0)  # manual parameters stay writable
    rt.set_parameter("x_speed_mm_s", 250)  # writing the value in force is no change


def test_start_job_checks_the_whole_staged_job():
    rig = working_rig()
    rt = rig.rt
    rt.stage_job(tray_rows=5, tray_cols=10, cull_mask=frozenset({3}))
    assert rig.send(Command.START_JOB) == R.REFUSED_INVALID_JOB and "job_id" in rt.status().command_message
    rt.stage_job(job_id=9, tray_rows=12, tray_cols=24, cull_mask=frozenset({3}))
    assert rig.send(Command.START_JOB) == R.REFUSED_TRAY_DOES_NOT_FIT
    assert "exceeds the 28 mm deep cells" in rt.status().command_message
    rt.set_parameter("picking_depth_mm", 20)
    rt.stage_job(tray_rows=5, tray_cols=10)
    rt.stage_job(tray_rows=3, tray_cols=1)  # the mask {3} now lies outside: caught at START_JOB
    assert rig.send(Command.START_JOB) == R.REFUSED_INVALID_JOB and "outside tray" in rt.status().command_message
    rig.plant.supply_present = False
    rt.scan()
    rt.stage_job(tray_rows=5, tray_cols=10)
    assert rig.send(Command.START_JOB) == R.REFUSED_NO_SUPPLY


def test_an_empty_cull_mask_releases_the_tray():
    rig = working_rig()
    assert rig.start_job([]) == R.ACCEPTED
    assert rig.rt.run_until(lambda r: r.state == State.AUTO_WAIT_TRAY, 30) and rig.conveyor.released == 1


def test_manual_jog_and_jaw():
    rig = VirtualPlc()
    rig.home()
    rt = rig.rt
    assert rig.send(Command.MANUAL_ON) == R.ACCEPTED
    rt.set_parameter("jog_axis", 0)
    rt.set_parameter("jog_distance_mm", 120.0)
    assert rig.send(Command.JOG) == R.ACCEPTED
    rt.run_until(lambda r: not r.gantry.busy, 10)
    assert rt.status().x_mm == pytest.approx(120.0, abs=0.02)
    rig.seq += 1
    assert rt.command(rig.seq, Command.JOG, {"jog_distance_mm": -200.0}) == R.REFUSED_BAD_ARGUMENT
    assert "outside the stroke" in rt.status().command_message
    rig.seq += 1
    assert rt.command(rig.seq, Command.JOG, {"jog_axis": 7}) == R.REFUSED_BAD_ARGUMENT
    assert "jog_axis = 7" in rt.status().command_message
    rt.set_parameter("jog_axis", 2)
    rt.set_parameter("jog_distance_mm", 330.0)
    assert rig.send(Command.JOG) == R.ACCEPTED
    rt.run_until(lambda r: not r.gantry.busy, 10)
    rt.set_parameter("jog_axis", 1)
    rt.set_parameter("jog_distance_mm", 10.0)
    assert rig.send(Command.JOG) == R.REFUSED_BAD_ARGUMENT and "travel plane" in rt.status().command_message
    assert rig.send(Command.JAW_CLOSE) == R.ACCEPTED
    rt.run_for(0.5)
    assert rt.status().jaw_closed and rig.plant.outputs.jaw_closed


def test_a_stalled_axis_alarms_and_the_job_is_abandoned_after_reset():
    rig = working_rig()
    rig.start_job([0, 5])
    rig.rt.run_until(lambda r: r.sequencer.step_name == "to_supply", 30)
    rig.rt.faults.stall_axis("x")
    assert rig.rt.run_until(lambda r: r.state == State.ALARM, 20)
    s = rig.rt.status()
    assert s.alarm_name == "X_MOVE_TIMEOUT" and not s.homed
    rig.rt.faults.stall_axis("x", False)
    assert rig.send(Command.RESET_ALARM) == R.ACCEPTED and rig.rt.state == State.BOOT
    s = rig.rt.status()
    # cell 0's plug was out (culled, on its way to the supply): its cavity is empty, not abandoned
    assert s.cell_results[0] == CellResult.REPLANT_FAILED and s.cell_results[5] == CellResult.ABANDONED


def test_a_stuck_jaw_raises_jaw_fault():
    rig = working_rig()
    rig.rt.faults.jaw_stuck()
    rig.start_job([0])
    assert rig.rt.run_until(lambda r: r.state == State.ALARM, 30)
    assert rig.rt.status().alarm_name == "JAW_FAULT"


def test_sensor_faults_change_what_the_plc_sees():
    rig = VirtualPlc()
    rig.rt.faults.sensor("sensor2", "stuck")
    rig.rt.faults.sensor("supply_present", "dead")
    rig.rt.scan()
    s = rig.rt.status()
    assert s.inputs.sensor2 and not s.inputs.supply_present
    rig.rt.faults.clear()
    rig.rt.scan()
    assert not rig.rt.status().inputs.sensor2
    reply = rig.rt.faults.bus_reply()
    assert not reply.drop and reply.delay_s == 0
    rig.rt.faults.drop_bus_replies(count=2)
    rig.rt.faults.slow_bus(0.2)
    assert [rig.rt.faults.bus_reply().drop for _ in range(3)] == [True, True, False]
    assert rig.rt.faults.bus_reply().delay_s == 0.2


def test_alarms_hold_the_belt_off_and_the_conveyor_alarm_is_raised():
    conveyor = ScriptedConveyor()
    rig = working_rig(conveyor=conveyor)
    conveyor.alarm = "CONVEYOR_JAM"
    rig.rt.scan()
    assert rig.rt.state == State.ALARM and rig.rt.status().alarm_name == "CONVEYOR_JAM"
    assert rig.send(Command.RESET_ALARM) == R.ACCEPTED and conveyor.alarm is None and rig.rt.state == State.IDLE


def test_the_same_logic_runs_in_real_time_scaled_and_as_fast_as_possible():
    """A job stepped at factor 0 and one run by the scan thread at factor 200 give the same steps and times."""
    results = []
    for factor in (0.0, 200.0):
        cfg = fast_config(plc={"speed_factor": factor})
        rig = VirtualPlc(bad_cells=(4, 9), config=cfg, physics=Perfect(0))
        rig.home()
        rig.to_wait_job()
        rig.start_job([4, 9])
        if factor:
            rig.rt.start()
            deadline = time.monotonic() + 30
            while rig.rt.status().state == State.AUTO_WORKING and time.monotonic() < deadline:
                time.sleep(0.02)
            rig.rt.stop()
        else:
            rig.finish_job()
        results.append([(t.step, round(t.duration_s, 6)) for t in rig.rt.status().step_timings])
    assert results[0] == results[1] and len(results[0]) == 32


def test_cycle_at_the_papers_optimum_is_five_to_six_seconds():
    """The default layout at 230 / 130 mm/s: a full-tray job's mean cull-discard-replant cycle (docs/plc.md)."""
    rig = working_rig(bad=range(50), config=paper_config())
    rig.start_job(range(50))
    assert rig.finish_job()
    s = rig.rt.status()
    cycles = [s.cell_cycle_s[i] for i in range(50)]
    assert 5.0 <= statistics.mean(cycles) <= 6.0


def test_runtime_builds_the_real_conveyor_when_none_is_given():
    pytest.importorskip("conveyor.controller")
    cfg = fast_config()
    rt = PlcRuntime(cfg, ScriptedPlant(cfg, cfg.tray.tray_spec()), seed=1)
    rt.run_for(1.0)
    assert rt.status().state == State.BOOT and rt.status().scan.scans == 100


def test_holding_the_tray_for_verification_until_an_empty_job_releases_it():
    rig = working_rig(bad=(3, 8), config=fast_config(plc={"hold_tray_after_job": True}))
    rig.start_job([3])
    assert rig.finish_job() and rig.rt.state == State.AUTO_WAIT_JOB
    rig.rt.run_for(5.0)
    assert rig.rt.state == State.AUTO_WAIT_JOB and rig.conveyor.released == 0
    assert rig.start_job([8], job_id=2) == R.ACCEPTED  # the host's retry round on the same tray
    assert rig.finish_job() and rig.rt.state == State.AUTO_WAIT_JOB and rig.plant.work[8] == REPLANTED
    assert rig.start_job([], job_id=3) == R.ACCEPTED
    assert rig.rt.run_until(lambda r: r.state == State.AUTO_WAIT_TRAY, 30) and rig.conveyor.released == 1


def test_a_program_fault_halts_the_machine_but_the_scan_goes_on(caplog):
    rig = working_rig()
    rt = rig.rt
    assert rig.start_job([0, 5, 17]) == R.ACCEPTED
    rt.run_for(1.0)
    assert rt.status().state == State.AUTO_WORKING

    def broken_handler(now_s, inputs):
        raise RuntimeError("bug in a handler")

    rt.handlers = {**rt.handlers, State.AUTO_WORKING: broken_handler}
    heartbeat = rt.status().plc_heartbeat
    rt.scan()  # must not raise
    status = rt.status()
    assert status.state == State.ALARM and status.alarm_code == 91
    assert not any(axis.busy for axis in rt.gantry.axes.values())
    assert not rt.gantry.homed  # position no longer trusted: re-home before moving
    assert "bug in a handler" in caplog.text
    rt.run_for(0.5)
    assert rt.status().plc_heartbeat > heartbeat


@pytest.mark.parametrize(("cut_in", "in_hand"), [("descend_cull", CellResult.ABANDONED), ("to_discard", CellResult.REPLANT_FAILED),
                                                 ("to_supply", CellResult.REPLANT_FAILED), ("open_replant", CellResult.OK),
                                                 ("lift_replant", CellResult.OK)])
def test_an_estop_reports_the_cell_in_hand_as_what_its_cavity_now_holds(cut_in, in_hand):
    """Issue 14: a cell whose plug was out when the e-stop came is not 'abandoned' (a host would cull it again,
    gripping nothing, and never replant it): culled and not replanted, or done once its seedling was let go."""
    rig = working_rig(bad=(0, 5))
    rig.start_job([0, 5])
    rt = rig.rt
    assert rt.run_until(lambda r: r.sequencer.cell_index == 0 and r.sequencer.step_name == cut_in, 60)
    rig.press_estop("command")
    s = rt.status()
    assert s.state == State.ESTOP
    assert s.cell_results[0] == in_hand and s.cell_results[5] == CellResult.ABANDONED
    assert (rig.plant.work[0] == BAD) == (in_hand == CellResult.ABANDONED)  # the plug still there only if not culled
    # what the PLC says of the cell is what the cavity holds: a seedling from the moment the jaw was told to open in it
    # (an e-stop while it opens leaves it open), so the host neither replants over it nor leaves a hole unreported
    assert (rig.plant.work[0] in (REPLANTED, FALLEN)) == (in_hand == CellResult.OK)
