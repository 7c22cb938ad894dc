"""The bench fault `plc_power_cycle` (issue 14), seen over Modbus TCP: the PLC's runtime memory is lost as on a reboot,
what it retains is kept, and the bench world with its trays stays where it physically is."""

from __future__ import annotations

import time

import pytest
from bus_helpers import eventually

from core.contract.vocabulary import Command, CommandResult, State
from host.bus import connect
from host.bus.errors import BusError
from plc_emulator.bench_faults import PLC_FAULTS, catalogue
from plc_emulator.process import Emulator, EmulatorPlan
from plc_emulator.virtual import fast_config


@pytest.fixture
def emulator():
    plan = EmulatorPlan(modbus_tcp=("127.0.0.1", 0), speed_factor=0.0, seed=3)
    emulator = Emulator(fast_config(), plan).start()
    yield emulator
    emulator.stop()


def _url(emulator) -> str:
    host, port = emulator.modbus.tcp_address
    return f"modbus-tcp://{host}:{port}"


def _trays(world) -> list[tuple[int, float]]:
    return [(t.tray_id, round(t.lead_mm, 3)) for t in world.line.trays]


def test_the_fault_table_offers_a_power_cycle_with_its_boot_time():
    fault = PLC_FAULTS["plc_power_cycle"]
    assert fault.check(2) == 2.0 and ("plc_power_cycle", "plc", "seconds 0 .. 60") == catalogue()[-1][:3]


def test_a_power_cycle_mid_job_loses_the_plcs_memory_keeps_what_is_retained_and_leaves_the_trays_where_they_are(emulator):
    rt, world = emulator.runtime, emulator.world
    default_depth = rt.params["picking_depth_mm"]
    with connect(_url(emulator)) as client:
        assert client.send_command(Command.HOME) == CommandResult.ACCEPTED
        client.wait_for(lambda s: s.state == State.IDLE, timeout_s=60)
        client.set_parameters(picking_depth_mm=default_depth - 2)
        assert client.send_command(Command.SUPPLY_REPLACED) == CommandResult.ACCEPTED
        assert client.send_command(Command.AUTO_ON) == CommandResult.ACCEPTED
        s = client.wait_for(lambda s: s.state == State.AUTO_WAIT_JOB, timeout_s=120)
        spec = world.capture(s.station_capture_seq).spec
        cells = frozenset(range(0, spec.cell_count, 3))
        client.write_job(7, spec.rows, spec.cols, cells)
        assert client.send_command(Command.START_JOB) == CommandResult.ACCEPTED
        before = client.wait_for(lambda s: s.cells_done >= 2, timeout_s=120)
        supply_before, captures_before = before.supply_remaining, before.capture_seq
        assert before.job_id_active == 7 and supply_before < world.supply.tray.spec.cell_count
        t0 = time.monotonic()
        emulator.faults.set("plc_power_cycle", 4.0)
        trays = _trays(world)
        # the job runs on between that reading and the cut: under load a seedling more may be taken from the supply
        supply_at_cut = rt.supply.remaining
        assert supply_before - 1 <= supply_at_cut <= supply_before
        assert emulator.faults.values()["plc_power_cycle"] > 0  # it boots
        with pytest.raises(BusError):  # the connection from before the cut is gone
            client.read_status()
    with pytest.raises(BusError):  # while it boots it answers nothing
        connect(_url(emulator), timeout_s=0.2, retries=0)
    booting = rt.faults.booting()
    assert _trays(world) == trays or not booting  # a PLC without power runs no belt: the trays stay where they are
    assert booting or time.monotonic() - t0 >= 4.0
    assert eventually(lambda: not rt.faults.booting(), timeout_s=10)
    with connect(_url(emulator)) as client:
        s = client.read_status()
        assert (s.state, s.alarm_code, s.job_id_active, s.last_job_id, s.cells_done) == (State.BOOT, 0, 0, 0, 0)
        assert s.command_ack_seq == 0 and s.station_capture_seq == 0 and not any(vars(client.read_cell_results()).values())
        assert not rt.gantry.homed and not rt.gantry.jaw.closed  # the axes must be homed again; the jaw let go
        assert client.read_parameters()["picking_depth_mm"] == default_depth  # back to the stored value
        # retained memory: the supply tray's count and the capture counter (docs/plc.md)
        # (the counter as read before the cut, or beyond it: a tray may pass the camera between that reading and the cut)
        assert s.supply_remaining == supply_at_cut and captures_before <= s.capture_seq <= captures_before + 1
        assert {t for t, _ in _trays(world)} >= {t for t, _ in trays[1:]}  # the trays are all still there (the front
        # one may have been run out by the conveyor's power-up run: trays found at power-up leave unworked)
        assert client.send_command(Command.START_JOB) == CommandResult.REFUSED_NOT_HOMED
        assert client.send_command(Command.HOME) == CommandResult.ACCEPTED
        client.wait_for(lambda s: s.state == State.IDLE, timeout_s=60)
        assert rt.gantry.homed


@pytest.mark.slow
def test_a_host_rides_through_a_power_cycle_mid_job_and_the_line_goes_on_after_home_and_start(tmp_path):
    from fault_rig import host_on
    from test_host_line import Bench, _start_line

    from host.records import Records

    b = Bench(tmp_path, seed=4, trays=2)
    service = host_on(b, tmp_path)
    try:
        _start_line(service, b)
        b.wait(lambda: b.status().state == State.AUTO_WORKING and b.status().cells_done >= 1, what="a job under way")
        b.rig.rt.faults.power_cycle(0.5)  # short: the bus client's retries and reconnects may ride through it
        b.wait(lambda: any(a["name"] == "PLC_RESTARTED" for a in service.alarms(active_only=True)), what="PLC_RESTARTED")
        _start_line(service, b)
        b.wait(lambda: b.rig.conveyor.released >= 2, timeout_s=120, what="the next tray worked")
        b.wait(lambda: not any(a["name"] == "PLC_RESTARTED" for a in service.alarms(active_only=True)), what="cleared")
    finally:
        service.stop()
        b.stop()
    records = Records(tmp_path / "r.db")
    first, second = records.tray_rows()  # the cut tray, still at the station after the reboot, is let through unrecorded
    assert first["status"] == "interrupted" and "restarted" in first["close_reason"] and first["capture_seq"] == 1
    assert second["status"] == "done" and second["capture_seq"] == 2
    # the restart, and, when the bus client's retries did not ride through the 0.5 s boot, the link's loss; nothing else
    names = [a["name"] for a in records.alarms()]
    assert "PLC_RESTARTED" in names and set(names) <= {"PLC_RESTARTED", "PLC_LINK_LOST"}, names
    records.close()


@pytest.mark.slow
def test_a_reboot_the_host_sees_only_after_the_machine_was_homed_again_is_still_a_restart(tmp_path):
    """The host's first reading after the reboot shows a homed PLC in auto: only its time since power-up, gone back,
    says it rebooted (its job lost, the tray in hand closed with that reason)."""
    from fault_rig import host_on
    from test_host_line import Bench, _start_line

    from host.records import Records

    b = Bench(tmp_path, seed=4, trays=1)
    service = host_on(b, tmp_path)
    rt = b.rig.rt
    try:
        _start_line(service, b)
        b.wait(lambda: b.status().state == State.AUTO_WORKING and b.status().cells_done >= 1, what="a job under way")
        rt.faults.drop_bus_replies(probability=1.0)  # the host hears nothing until the machine is in auto again
        rt.faults.power_cycle(0.0)
        b.wait(lambda: not service.plc.health.ok, what="the link lost")
        assert rt.command(1, Command.HOME) == CommandResult.ACCEPTED
        b.wait(lambda: rt.state == State.IDLE, what="homed")
        assert rt.command(2, Command.AUTO_ON) == CommandResult.ACCEPTED
        rt.faults.drop_bus_replies(probability=0.0)
        b.wait(lambda: service.plc.health.ok and service.line.jobs.work is None, what="the tray in hand closed")
    finally:
        service.stop()
        b.stop()
    records = Records(tmp_path / "r.db")
    (tray,) = records.tray_rows()
    assert tray["status"] == "interrupted" and "restarted" in tray["close_reason"]
    assert "PLC_RESTARTED" in [a["name"] for a in records.alarms()]
    records.close()
