"""The bench camera and the lab interface over real HTTP, read with the host's own image sources.

The conveyor controller triggers the captures exactly as the PLC scan would (outputs ->
world.exchange -> inputs -> controller), so each frame is the tray as it really stood at sensor 1.
"""

from __future__ import annotations

import json
import socket
import urllib.error
import urllib.request

import cv2
import numpy as np
import pytest

from classifier.pipeline import analyse_tray
from classifier.sources import open_source
from conveyor.controller import ConveyorController
from conveyor.lab_server import LabServer, LabServerError
from conveyor.world import BenchWorld
from core.config import load_config
from core.plant_io import PlantOutputs


def world_with(trays: int, *, tray_px: float = 700.0, **bench) -> BenchWorld:
    config = load_config(overrides={"conveyor": {"bench": {"trays": trays, **bench}, "camera": {"tray_px": tray_px}}})
    return BenchWorld(config, seed=3)


def run_line(world: BenchWorld, captures: int, limit_s: float = 120.0, *, until_station: bool = False) -> None:
    """Belt and camera trigger driven by the conveyor controller; trays are released at once (no jobs),
    or the line stops once a tray stands at the work station."""
    controller = ConveyorController.for_machine(world.config)
    t_s, seq, decision = 0.0, world._last_capture_seq, None
    while (seq < captures or (until_station and not decision.tray_at_station)) and t_s < limit_s:
        outputs = PlantOutputs(belt_run=bool(decision and decision.belt_run),
                               belt_speed_mm_s=decision.belt_speed_mm_s if decision else 0.0, capture_seq=seq)
        inputs = world.exchange(outputs, 0.01 if decision else 0.0)
        t_s += 0.01
        job_done = not until_station and bool(decision and decision.tray_at_station)
        decision = controller.scan(t_s, inputs, auto_on=True, job_done=job_done, stop=False)
        seq += decision.capture
    world.exchange(PlantOutputs(capture_seq=seq), 0.01)
    assert seq == captures or (until_station and seq > captures)


def get(url: str, data: bytes | None = None, content_type: str = "application/json"):
    request = urllib.request.Request(url, data=data, headers={"Content-Type": content_type} if data else {})
    try:
        with urllib.request.urlopen(request, timeout=30) as response:
            return response.status, dict(response.headers), response.read()
    except urllib.error.HTTPError as exc:
        return exc.code, dict(exc.headers), exc.read()


@pytest.fixture
def lab():
    world = world_with(2)
    with LabServer(world, port=0) as server:
        yield world, server


def test_snapshot_before_any_capture_is_the_empty_belt(lab):
    world, server = lab
    status, headers, body = get(f"{server.url}/snapshot.jpg")
    assert status == 200 and headers["Content-Type"] == "image/jpeg" and headers["X-Capture-Seq"] == "0"
    assert cv2.imdecode(np.frombuffer(body, np.uint8), cv2.IMREAD_COLOR) is not None


def test_captures_are_numbered_tied_to_their_tray_and_read_as_an_ip_camera(lab):
    world, server = lab
    run_line(world, 2)
    status, headers, _ = get(f"{server.url}/captures/1.jpg")
    assert status == 200 and (headers["X-Capture-Seq"], headers["X-Tray-Id"]) == ("1", "1")
    _, headers, _ = get(f"{server.url}/snapshot.jpg")
    assert (headers["X-Capture-Seq"], headers["X-Tray-Id"]) == ("2", "2")
    assert "truth" not in json.dumps(headers).lower()
    listing = json.loads(get(f"{server.url}/captures")[2])
    assert [(c["number"], c["tray_id"]) for c in listing] == [(1, 1), (2, 2)]
    for url in (f"{server.url}/snapshot.jpg", f"{server.url}/stream.mjpg"):
        source = open_source(url, timeout_s=20)  # the host's camera code: snapshot URL, then MJPEG stream
        try:
            frame = source.read()
        finally:
            source.close()
        assert frame.image_bgr.shape[:2] == (world.captures[-1] and cv2.imdecode(
            np.frombuffer(get(f"{server.url}/snapshot.jpg")[2], np.uint8), cv2.IMREAD_COLOR).shape[:2])
    assert get(f"{server.url}/captures/9.jpg")[0] == 404


def test_the_work_station_view_shows_the_tray_standing_there_as_it_is_now(lab):
    world, server = lab
    run_line(world, 1, until_station=True)
    status, headers, before = get(f"{server.url}/station.jpg?capture=1")
    assert status == 200 and (headers["X-Tray-Id"], headers["X-View"]) == ("1", "work-station")
    assert get(f"{server.url}/snapshot.jpg?capture=1")[1]["X-Tray-Id"] == "1"
    tray = world.trays[1]
    healthy = next(i for i, c in enumerate(tray.cells) if c.cls == "healthy")
    tray.cells[healthy] = tray.cells[healthy].empty(plug=False)  # as a cull leaves it
    after = get(f"{server.url}/station.jpg?capture=1")[2]
    assert after != before
    assert cv2.imdecode(np.frombuffer(after, np.uint8), cv2.IMREAD_COLOR).shape == \
        cv2.imdecode(np.frombuffer(before, np.uint8), cv2.IMREAD_COLOR).shape
    assert get(f"{server.url}/station.jpg?capture=7")[0] == 404


def test_lab_truth_faults_scenario_and_score(lab):
    world, server = lab
    run_line(world, 1)
    truth = json.loads(get(f"{server.url}/lab/trays/1")[2])
    assert len(truth["cells"]) == 50 and truth["captures"] == [1] and truth["location"] == "belt"
    assert {c["intake"] for c in truth["cells"]} <= {"empty", "weak", "healthy"}
    status, _, body = get(f"{server.url}/lab/faults", json.dumps({"sensor2": "stuck_on"}).encode())
    assert status == 200 and json.loads(body)["sensor2"] == "stuck_on" and world.line.sensors[1].fault == "stuck_on"
    status, _, body = get(f"{server.url}/lab/faults", json.dumps({"sensor2": "broken"}).encode())
    assert status == 400 and "fault sensor2 = 'broken': allowed" in json.loads(body)["error"]
    scenario = b'[[tray]]\ncells = "HHHHHHHHHH/HHHHHHHHHH/HHHHHHHHHH/HHHHHHHHHH/HHHHHHHHHE"\n[[fault]]\nat_s = 1\nsensor2 = ""\n'
    status, _, body = get(f"{server.url}/lab/scenario", scenario, "application/toml")
    assert status == 200 and json.loads(body) == {"loaded": "posted scenario", "trays": 1, "faults": 1}
    status, _, body = get(f"{server.url}/lab/scenario", b"[[tray]]\ncells = 'Q'\n", "application/toml")
    assert status == 400 and "tray[0]: cells gives 1 letters for a 5x10 tray" in json.loads(body)["error"]
    score = json.loads(get(f"{server.url}/lab/score")[2])
    assert score["summary"]["trays"] == 0  # nothing has reached the outfeed yet
    assert get(f"{server.url}/lab/speed")[0] == 400  # no PLC runtime attached to this server
    assert json.loads(get(f"{server.url}/lab/supply/replace", b"{}")[2])["remaining"] == 50


def test_a_taken_port_is_one_clear_error():
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        with pytest.raises(LabServerError, match=f"lab HTTP 127.0.0.1:{port}: port already in use"):
            LabServer(world_with(0), port=port).start()


@pytest.mark.slow
def test_the_bench_camera_image_classifies_as_the_truth():
    """Full-size frames (the paper's 2548 px across the tray), threshold method, trays without leaf crossing."""
    world = world_with(3, tray_px=2548.0, crossing_rate=0.0)
    server = LabServer(world, port=0).start()
    try:
        run_line(world, 3)
        matches = cells = 0
        for capture in list(world.captures):
            status, headers, body = get(f"{server.url}/captures/{capture.number}.jpg")
            image = cv2.imdecode(np.frombuffer(body, np.uint8), cv2.IMREAD_COLOR)
            analysis = analyse_tray(image, capture.spec, method="threshold")
            truth = world.trays[int(headers["X-Tray-Id"])].intake
            matches += sum(cell.cls == t.cls for cell, t in zip(analysis.cells, truth, strict=True))
            cells += len(truth)
    finally:
        server.stop()
    assert matches / cells >= 0.99, (matches, cells)


def test_the_lab_sets_the_plc_runtimes_speed_factor():
    from plc_emulator.runtime import PlcRuntime

    world = world_with(0)
    runtime = PlcRuntime(world.config, world, seed=0)
    with LabServer(world, port=0, speed=runtime) as server:
        status, _, body = get(f"{server.url}/lab/speed", json.dumps({"speed_factor": 5}).encode())
        assert status == 200 and json.loads(body) == {"speed_factor": 5.0} and runtime.clock.speed_factor == 5.0
        status, _, body = get(f"{server.url}/lab/speed", json.dumps({"speed_factor": -1}).encode())
        assert status == 400 and "0 .. 1000" in json.loads(body)["error"]
