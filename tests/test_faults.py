"""The fault table and its pieces without a bus: names and values as the command line and the lab take them, faults
at a time on the PLC's clock, forced pick failures by probability."""

import numpy as np
import pytest

from core.pick_model import PickPhysics
from core.tray import parse_tray_spec
from plc_emulator.bench_faults import PLC_FAULTS, BenchFaults, check, parse_assignment
from plc_emulator.faults import FaultError
from plc_emulator.virtual import VirtualPlc


def test_command_line_assignments_take_the_faults_own_values_and_name_what_is_allowed():
    assert parse_assignment("x_stall=true") == ("x_stall", True)
    assert parse_assignment("bus_delay_s=1") == ("bus_delay_s", 1.0)
    assert parse_assignment(" cull_fail_next = 3 ") == ("cull_fail_next", 3)
    assert parse_assignment("sensor1=") == ("sensor1", "")
    assert parse_assignment("sensor2=stuck_on") == ("sensor2", "stuck_on")
    assert parse_assignment("jam_at_mm=850") == ("jam_at_mm", 850.0)
    assert parse_assignment("z_home_switch='dead'") == ("z_home_switch", "dead")
    with pytest.raises(FaultError, match=r"--fault 'bus_drop_probability=2': fault bus_drop_probability = 2: allowed a number 0 \.\. 1"):
        parse_assignment("bus_drop_probability=2")
    with pytest.raises(FaultError, match="fault y_missed_steps = 1.5: allowed a whole number >= 0"):
        parse_assignment("y_missed_steps=1.5")
    with pytest.raises(FaultError, match="expected NAME=VALUE"):
        parse_assignment("x_stall")
    with pytest.raises(FaultError, match="unknown fault 'w_stall'; faults: sensor1, .*, x_stall, "):
        check("w_stall", True)
    assert {f"{a}_{what}" for a in "xyz" for what in ("stall", "missed_steps", "home_switch")} <= set(PLC_FAULTS)


def test_each_plc_fault_reads_back_what_was_set_and_reaches_the_machine():
    rig = VirtualPlc()
    board = BenchFaults(rig.plant, rig.rt)  # a plant with pick physics but no world faults
    assert "sensor1" not in board.names() and "pick_fail_next" in board.names()
    values = {"y_stall": True, "z_missed_steps": 120, "x_home_switch": "stuck", "jaw_stuck": True,
              "input_supply_present": "dead", "bus_delay_s": 0.5, "bus_drop_next": 2, "bus_drop_probability": 0.25,
              "replant_fail_next": 4, "pick_fail_probability": 0.1}
    board.set_many(values)
    assert {name: board.values()[name] for name in values} == values
    gantry, physics = rig.rt.gantry, rig.plant.physics
    assert gantry.axes["y"].drive.stalled and gantry.axes["x"].drive.home_switch and gantry.jaw.stuck
    assert physics.forced() == {"next": {"cull": 0, "replant": 4, "any": 0},
                                "probability": {"cull": 0.0, "replant": 0.0, "any": 0.1}}
    rig.rt.scan()
    assert not rig.rt.status().inputs.supply_present
    with pytest.raises(FaultError, match="fault x_stall = 'yes': allowed true or false"):
        board.set_many({"x_stall": "yes", "y_stall": False})
    assert gantry.axes["y"].drive.stalled  # a refused change set nothing
    rig.rt.faults.clear()  # every PLC-side fault off (the pick faults belong to the plant)
    cleared = board.values()
    assert not any(cleared[n] for n in ("y_stall", "z_missed_steps", "jaw_stuck", "bus_delay_s", "bus_drop_next",
                                        "bus_drop_probability"))
    assert (cleared["x_home_switch"], cleared["input_supply_present"]) == ("ok", "ok")


def test_scheduled_faults_take_effect_on_the_plc_clock_in_order():
    rig = VirtualPlc()
    board = BenchFaults(rig.plant, rig.rt)
    board.schedule([(0.5, "jaw_stuck", True), (0.2, "bus_delay_s", 0.1), (0.5, "jaw_stuck", False)])
    assert rig.rt.faults.scheduled() == [(0.2, ("bus_delay_s", 0.1)), (0.5, ("jaw_stuck", True)),
                                         (0.5, ("jaw_stuck", False))]
    rig.rt.run_for(0.3)
    assert rig.rt.faults.bus_delay_s == 0.1 and len(rig.rt.faults.scheduled()) == 2
    rig.rt.run_for(0.3)
    assert not rig.rt.gantry.jaw.stuck and rig.rt.faults.scheduled() == []  # equal times keep their order
    with pytest.raises(FaultError, match="allowed seconds 0 .. 60"):
        board.schedule([(1.0, "bus_delay_s", 100)])


def test_forced_pick_failure_probability_fails_picks_and_leaves_the_models_draws_alone():
    spec = parse_tray_spec("50")
    point = (230.0, 130.0, 40.0, 61.0)
    plain, faulted = PickPhysics(np.random.default_rng(8)), PickPhysics(np.random.default_rng(8))
    faulted.force_failure_probability(0.0, "cull")
    assert [plain.cull_succeeds(spec, *point) for _ in range(50)] == [faulted.cull_succeeds(spec, *point) for _ in range(50)]
    faulted.force_failure_probability(1.0, "cull")
    assert not any(faulted.cull_succeeds(spec, *point) for _ in range(20))
    faulted.force_failure_probability(0.0, "cull")
    faulted.force_failure_probability(1.0, "any")
    assert {faulted.replant_outcome(spec, *point) for _ in range(10)} == {"dropped"}
    with pytest.raises(ValueError, match="probability must lie in 0 .. 1"):
        faulted.force_failure_probability(1.5)


def test_a_stop_while_the_jaw_holds_a_supply_seedling_counts_its_cell_as_taken():
    """Issue 14 item 8: a watchdog stop during the lift from the supply left the cell counted untaken; the job
    went back to it and closed the jaw on the emptied cell (an extra trip, and a count one short meanwhile)."""
    from core.contract.vocabulary import Command, State

    cells = list(range(0, 50, 5))
    rig = VirtualPlc(bad_cells=cells)
    rt = rig.rt
    rig.home()
    rig.send(Command.SUPPLY_REPLACED)
    rig.to_wait_job()
    rig.start_job(cells)
    assert rt.run_until(lambda r: r.sequencer is not None and r.sequencer.step_name == "lift_supply", 500)
    rt.safety.raise_alarm("HOST_WATCHDOG", rt.now_s, lift=True)  # as the watchdog does: stop, lift, keep the jaw
    rt.run_for(2)
    assert rt.state == State.ALARM and rt.supply.remaining == sum(rig.plant.supply)  # the count is the tray's truth
    rig.send(Command.RESET_ALARM)
    assert rig.finish_job()
    assert rt.last_job.counts["supply_empty_cells"] == 0 and rt.supply.remaining == sum(rig.plant.supply)


@pytest.mark.parametrize("step", ["lift_cull", "descend_supply", "lift_supply", "descend_replant"])
def test_a_watchdog_reset_before_the_lift_has_finished_resumes_the_job_without_a_program_fault(step):
    """Found with bench chaos (a restarted host resets the watchdog within a fraction of a second): the reset halted
    the watchdog's lift, the job resumed with an XY move while Z was still below the travel plane, the interlock refused
    it, and the PLC stopped with PLC_FAULT (position lost: the operator had to home)."""
    from core.contract.vocabulary import Command

    cells = list(range(0, 50, 7))
    rig = VirtualPlc(bad_cells=cells)
    rt = rig.rt
    rig.home()
    rig.send(Command.SUPPLY_REPLACED)
    rig.to_wait_job()
    rig.start_job(cells)
    assert rt.run_until(lambda r: r.sequencer is not None and r.sequencer.step_name == step, 500)
    rt.run_for(0.03)
    rt.safety.raise_alarm("HOST_WATCHDOG", rt.now_s, lift=True)  # as the watchdog does
    rt.run_for(0.05)  # the lift under way
    rig.send(Command.RESET_ALARM)
    assert rig.finish_job(500)
    status = rt.status()
    assert status.alarm_code == 0 and status.cells_done == len(cells)
