"""Bench faults end to end: injected through the lab HTTP interface, the command line or a scenario file, seen by
the host over the bus. The emulator is the product's own composition (plc_emulator.process.Emulator, or
`cullreplant emulator` as its own process); the host side is the host's bus client and HostService.
"""

from __future__ import annotations

import json
import urllib.error
import urllib.request

import pytest
from bus_helpers import emulator_process, eventually, free_port

from core.contract.vocabulary import ALARM_BY_NAME, Command, CommandResult, State
from host.bus import connect
from plc_emulator.process import Emulator, EmulatorPlan
from plc_emulator.virtual import fast_config


def http(url: str, body: dict | bytes | None = None, content_type: str = "application/json") -> tuple[int, dict]:
    data = json.dumps(body).encode() if isinstance(body, dict) else body
    request = urllib.request.Request(url, data=data, headers={"Content-Type": content_type} if data is not None else {})
    try:
        with urllib.request.urlopen(request, timeout=10) as reply:
            return reply.status, json.loads(reply.read())
    except urllib.error.HTTPError as error:
        return error.code, json.loads(error.read())


@pytest.fixture
def emulator():
    """The emulator in this process at factor 0, Modbus TCP and the lab interface on free ports."""
    plan = EmulatorPlan(modbus_tcp=("127.0.0.1", 0), lab_http=("127.0.0.1", 0), speed_factor=0.0, seed=2)
    emulator = Emulator(fast_config(), plan).start()
    yield emulator
    emulator.stop()


def test_the_lab_lists_every_fault_and_refuses_bad_ones_naming_what_is_allowed(emulator):
    faults_url = f"{emulator.lab.url}/lab/faults"
    status, body = http(faults_url)
    catalogue = body["catalogue"]
    assert status == 200 and {"sensor1", "jam_at_mm", "x_stall", "z_home_switch", "jaw_stuck", "input_sensor2",
                              "bus_delay_s", "bus_drop_next", "cull_fail_next", "pick_fail_probability"} <= set(catalogue)
    assert catalogue["x_stall"] == {"value": False, "allowed": "true or false", "part": "plc",
                                    "doc": catalogue["x_stall"]["doc"]} and body["x_stall"] is False
    assert catalogue["sensor1"]["part"] == "world" and catalogue["sensor1"]["allowed"] == "'', 'stuck_on', 'dead'"
    status, body = http(faults_url, {"x_stall": 3})
    assert status == 400 and body["error"] == "fault x_stall = 3: allowed true or false"
    status, body = http(faults_url, {"y_stall": True, "x_stal": True})  # all checked before any is set
    assert status == 400 and "unknown fault 'x_stal'; faults: sensor1, " in body["error"] and "x_stall" in body["error"]
    status, body = http(faults_url, {"bus_delay_s": 0.25, "sensor2": "dead", "cull_fail_probability": 0.5})
    assert status == 200 and body["y_stall"] is False and body["sensor2"] == "dead"
    assert (body["bus_delay_s"], body["cull_fail_probability"]) == (0.25, 0.5)
    assert emulator.runtime.faults.bus_delay_s == 0.25 and emulator.world.line.sensors[1].fault == "dead"
    status, body = http(faults_url, {"bus_delay_s": 0, "sensor2": ""})
    assert status == 200


def test_an_axis_stalled_over_http_raises_move_timeout_seen_over_modbus(emulator):
    host, port = emulator.modbus.tcp_address
    with connect(f"modbus-tcp://{host}:{port}") as client:
        assert client.send_command(Command.HOME) == CommandResult.ACCEPTED
        client.wait_for(lambda s: s.state == State.IDLE, timeout_s=30)
        assert client.send_command(Command.MANUAL_ON) == CommandResult.ACCEPTED
        assert http(f"{emulator.lab.url}/lab/faults", {"x_stall": True})[0] == 200
        assert client.jog("x", 40.0) == CommandResult.ACCEPTED
        status = client.wait_for(lambda s: s.alarm_code != 0, timeout_s=30)
        assert status.state == State.ALARM and status.alarm_code == ALARM_BY_NAME["X_MOVE_TIMEOUT"].code
        # cleared over HTTP, the alarm resets and the machine must home again (the position is no longer trusted)
        assert http(f"{emulator.lab.url}/lab/faults", {"x_stall": False})[0] == 200
        assert client.send_command(Command.RESET_ALARM) == CommandResult.ACCEPTED
        assert client.wait_for(lambda s: s.alarm_code == 0, timeout_s=10).state == State.BOOT


def test_a_posted_scenario_schedules_plc_faults_and_a_bad_one_names_the_entry(emulator):
    url = emulator.lab.url
    scenario = b"[source]\ntrays = 0\n[[fault]]\nat_s = 2\nz_home_switch = 'dead'\n[[fault]]\nat_s = 1\nsensor1 = 'dead'\n"
    status, body = http(f"{url}/lab/scenario", scenario, "application/toml")
    assert status == 200 and body["faults"] == 2
    assert eventually(lambda: http(f"{url}/lab/faults")[1]["z_home_switch"] == "dead", timeout_s=10)
    assert http(f"{url}/lab/faults")[1]["sensor1"] == "dead" and emulator.runtime.faults.scheduled() == []
    status, body = http(f"{url}/lab/scenario", b"[[fault]]\nat_s = 1\nbus_drop_next = -2\n", "application/toml")
    assert status == 400 and body["error"] == ("scenario posted scenario: fault[0]: fault bus_drop_next = -2: "
                                               "allowed a whole number >= 0")


def test_forced_pick_failures_from_the_command_line_and_a_scenario_show_over_the_bus(tmp_path):
    """--fault cull_fail_next=2 at start-up and a scenario's replant_fail_next = 4 at 0 s: the job's first cull and
    its retry (pick.cull_retries = 1), and the first two replants and their retries (replant_retries = 1) fail, and
    the PLC's counters and masks over Modbus say so. (Without the faults this seed culls all four cells.)"""
    scenario = tmp_path / "picks.toml"
    scenario.write_text("seed = 3\n[source]\ntrays = 2\n[[fault]]\nat_s = 0\nreplant_fail_next = 4\n")
    port = free_port()
    with emulator_process("--modbus-tcp", f"127.0.0.1:{port}", "--speed-factor", "0", "--fault", "cull_fail_next=2",
                          "--scenario", str(scenario), folder=tmp_path) as banner:
        assert "faults      cull_fail_next=2" in "".join(banner)
        with connect(f"modbus-tcp://127.0.0.1:{port}") as client:
            assert client.send_command(Command.HOME) == CommandResult.ACCEPTED
            client.wait_for(lambda s: s.state == State.IDLE, timeout_s=30)
            assert client.send_command(Command.AUTO_ON) == CommandResult.ACCEPTED
            client.wait_for(lambda s: s.state == State.AUTO_WAIT_JOB, timeout_s=30)
            cells = frozenset({0, 1, 2, 3})
            assert client.submit_job(11, 5, 10, cells) == CommandResult.ACCEPTED
            status = client.wait_for(lambda s: s.last_job_id == 11 and s.job_id_active == 0, timeout_s=30)
            results = client.read_cell_results()
    assert results.done == cells and 0 in results.cull_failed  # the first cull, whatever the odds
    culled = sorted(cells - results.cull_failed)
    assert set(culled[:2]) <= results.replant_failed  # the first two replants (and their retries) were dropped on the way
    assert (status.cull_failed, status.replant_failed) == (len(results.cull_failed), len(results.replant_failed))
    assert status.cells_done == status.replanted_ok + status.cull_failed + status.replant_failed == len(cells)


def test_a_lab_server_without_a_plc_offers_the_worlds_faults_only():
    from conveyor.lab_server import LabServer
    from conveyor.scenario import FAULTS
    from conveyor.world import BenchWorld

    with LabServer(BenchWorld(fast_config(), None, seed=1), port=0) as server:
        status, body = http(f"{server.url}/lab/faults")
        assert status == 200 and set(body["catalogue"]) == set(FAULTS) and body["catalogue"]["estop"]["value"] is False
        status, body = http(f"{server.url}/lab/faults", {"x_stall": True})
        assert status == 400 and body["error"].startswith("unknown fault 'x_stall'; faults: sensor1")
        status, body = http(f"{server.url}/lab/scenario", b"[[fault]]\nat_s = 1\nx_stall = true\n", "application/toml")
        assert status == 400 and "fault[0]: unknown fault 'x_stall'" in body["error"]


@pytest.mark.slow
def test_the_host_line_rides_through_dropped_and_slowed_replies_without_losing_a_record(tmp_path):
    """HostService over Modbus TCP while the PLC loses 3 % of its replies and answers every one 20 ms late: reads are
    retried (reconnecting), a command whose answer is lost is checked by its echo, never sent twice; the tray is
    recorded, worked and closed exactly as without the faults."""
    from test_host_line import Bench, _start_line

    from host.records import Records
    from host.service import HostService

    bench = Bench(tmp_path, seed=5)
    service = None
    try:
        bench.rig.rt.faults.drop_bus_replies(probability=0.03)
        bench.rig.rt.faults.slow_bus(0.02)
        service = HostService(bench.config, plc_url=f"{bench.url}?timeout_s=0.25", camera_source=str(bench.image),
                              verify_camera_source="", db_path=str(tmp_path / "r.db"), image_dir=str(tmp_path / "img")).start()
        _start_line(service, bench)
        bench.wait(lambda: service.line.trays_done >= 1, timeout_s=120, what="tray done")
    finally:
        if service is not None:
            service.stop()
        bench.stop()
    plc, faults = bench.status(), bench.rig.rt.faults
    assert faults.replies_dropped >= 1 and faults.replies_delayed >= 1  # the faults were met
    records = Records(tmp_path / "r.db")
    (tray,) = records.tray_rows()
    (job,) = records.jobs(tray["tray_id"])
    decided = sorted(c.idx for c in records.cells(tray["tray_id"], 0) if c.action == "cull")
    assert job.status == "done" and sorted(job.cells) == decided and len(decided) >= 1
    assert sorted(op.idx for op in records.operations(tray["tray_id"])) == decided  # each cell once
    assert plc.cells_done == len(decided) and bench.rig.plant.tally.discarded == plc.culled_ok  # none culled twice
    assert tray["status"] == "done" and tray["not_culled"] == plc.cull_failed and tray["replant_failed"] == plc.replant_failed
    assert "HOST_WATCHDOG" not in [a["name"] for a in records.alarms()]
    records.close()
