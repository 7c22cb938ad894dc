"""The machine view at the end of a job round: the longest time the dashboard's live snapshot stood still while
the head really moved (issue 14 point 4: "the machine view freezes 1.3-4.7 s at the end of every job round").

The virtual line with the check after each job (cull.verify_rounds = 1, the tray held at the station, the bench
camera's work-station view as the verify camera): the emulator in this process, the HostService reading it over
Modbus TCP. A watcher polls the runtime's true head position every 10 ms; the publisher's builds are stamped as
they are made (a snapshot is published the moment it is built, when it differs from the last). For each gap between
two snapshots whose head position differs, the head's true travel within the gap (less the last LATENCY_S, a
reading's latency) says whether the view stood still while the machine moved (a freeze) or the head was at rest.
The builds are timed too (the longest build: how long one snapshot took to make, lock waits included).
"""

from __future__ import annotations

import tempfile
import threading
import time
from pathlib import Path

MOVED_MM = 2.0  # true travel within a gap above this: the view stood still while the head moved
LATENCY_S = 0.2  # a move that began this little before the next snapshot is the reading's latency, not a freeze


def _travel_mm(samples: list[tuple[float, tuple[float, float, float]]], t0: float, t1: float) -> float:
    """The head's largest distance from where it was at t0, over (t0, t1)."""
    start = next((p for t, p in samples if t >= t0), None)
    if start is None:
        return 0.0
    out = 0.0
    for t, p in samples:
        if t0 <= t <= t1:
            out = max(out, max(abs(a - b) for a, b in zip(p, start, strict=True)))
    return out


def _line(folder: Path, config):
    """The virtual line (cullreplant.virtual_line.LiveHost) with the bench camera's work-station view as the
    verify camera, so that every job round ends with the re-image at the station."""
    from cullreplant.virtual_line import LiveHost
    from host.service import HostService
    from plc_emulator.process import Emulator, EmulatorPlan

    live = LiveHost.__new__(LiveHost)
    live.config = config
    plan = EmulatorPlan(modbus_tcp=("127.0.0.1", 0), lab_http=("127.0.0.1", 0), speed_factor=config.plc.speed_factor,
                        seed=config.plc.seed)
    live.emulator = Emulator(config, plan).start()
    lab = f"http://127.0.0.1:{live.emulator.lab.port}"
    live.service = HostService(
        config, plc_url=f"modbus-tcp://127.0.0.1:{live.emulator.modbus.tcp_address[1]}",
        camera_source=f"snapshot+{lab}/captures/{{capture_seq}}.jpg",
        verify_camera_source=f"snapshot+{lab}/station.jpg?capture={{capture_seq}}",
        db_path=str(folder / "records.db"), image_dir=str(folder / "images"),
    ).start()
    live.wait(lambda: live.service.plc.health.ok and live.state() is not None, 20, "the host's PLC link")
    return live


def run(quick: bool = False, *, rounds: int | None = None, speed_factor: float = 4.0, timeout_s: float = 240.0) -> dict:
    from core.contract.vocabulary import State
    from cullreplant.virtual_line import line_config

    wanted_rounds = rounds or (2 if quick else 4)
    config = line_config(plc={"speed_factor": speed_factor, "seed": 5, "hold_tray_after_job": True},
                         cull={"verify_rounds": 1}, tray={"spec": "32"})
    with tempfile.TemporaryDirectory() as folder:
        live = _line(Path(folder), config)
        service, runtime = live.service, live.runtime
        builds: list[tuple[float, float]] = []  # (start, seconds) of every snapshot the publisher built
        published: list[tuple[float, tuple[float, float, float]]] = []  # (when built, head position) of each
        build = service.publisher._build

        def timed_build():
            t0 = time.monotonic()
            snapshot = build()
            t1 = time.monotonic()
            builds.append((t0, t1 - t0))
            machine = snapshot.get("machine")
            if machine:  # published the moment it is built (a version whenever it differs from the last)
                published.append((t1, (machine["x_mm"], machine["y_mm"], machine["z_mm"])))
            return snapshot

        service.publisher._build = timed_build
        truth: list[tuple[float, tuple[float, float, float]]] = []
        round_ends: list[float] = []
        readings: list[float] = []  # when each new PLC reading of the host was first seen
        stop = threading.Event()

        def watch():
            last_state, last_reading = None, -1
            while not stop.is_set():
                if service.plc.readings != last_reading:
                    last_reading = service.plc.readings
                    readings.append(time.monotonic())
                status = runtime.status()
                truth.append((time.monotonic(), (status.x_mm, status.y_mm, status.z_mm)))
                if last_state == State.AUTO_WORKING and status.state != State.AUTO_WORKING:
                    round_ends.append(time.monotonic())
                last_state = status.state
                time.sleep(0.01)

        threads = [threading.Thread(target=watch, daemon=True)]
        try:
            for thread in threads:
                thread.start()
            service.command("home", user="bench")
            live.wait(lambda: live.state() == "IDLE", 120, "homing")
            service.command("auto_on", user="bench")
            started = time.monotonic()
            deadline = started + timeout_s
            while len(round_ends) < wanted_rounds and time.monotonic() < deadline:
                time.sleep(0.2)
            time.sleep(1.0)  # the last round's end, published or not
            stop.set()
            for thread in threads:
                thread.join(3)
            wall_s = time.monotonic() - started
        finally:
            stop.set()
            service.command("auto_off", user="bench")
            live.stop()
    moves = [(t, p) for i, (t, p) in enumerate(published) if i == 0 or p != published[i - 1][1]]
    freezes, gaps = [], []
    for (t0, _), (t1, _) in zip(moves, moves[1:], strict=False):
        gaps.append(t1 - t0)
        if _travel_mm(truth, t0, t1 - LATENCY_S) > MOVED_MM:
            freezes.append(t1 - t0)
    return {
        "rounds_ended": len(round_ends),
        "wall_s": round(wall_s, 1),
        "speed_factor": speed_factor,
        "snapshots_built": len(published),
        "longest_gap_between_published_positions_s": round(max(gaps), 3) if gaps else None,  # head at rest too
        "longest_gap_while_head_moved_s": round(max(freezes), 3) if freezes else None,
        "gaps_over_0_5_s_while_head_moved": sum(g > 0.5 for g in freezes),
        "longest_gap_between_plc_readings_s": round(max(b - a for a, b in zip(readings, readings[1:], strict=False)), 3),
        "longest_snapshot_build_s": round(max(s for _, s in builds), 3) if builds else None,
        "builds_over_0_5_s": sum(s > 0.5 for _, s in builds),
    }


if __name__ == "__main__":
    import json
    import sys

    print(json.dumps(run("--quick" in sys.argv), indent=2))
