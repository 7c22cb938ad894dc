"""`cullreplant demo`: the emulator (Modbus TCP + bench camera on 127.0.0.1), the host and the dashboard together.

The emulator runs as its own process, exactly as `cullreplant emulator` would, so the host
shares nothing with it but the bus and the camera; the demo only adds the scoring: it reads
the bench world's truth through the lab HTTP interface (never used by the host) to say how
well the line did, per tray and in total.

    cullreplant demo                                   # trays keep flowing until Ctrl-C
    cullreplant demo --headless --trays 10 --tray 50 --speed-factor 0 --seed 1 --json
    cullreplant demo --headless --scenario conveyor/scenarios/estop_recovery.toml --json

A scenario's [[operator]] entries are performed through the host's command API on the PLC's clock
(cullreplant.scripted_operator). The host and the dashboard outlive the controller: an emulator process
that dies is reported and started again on the same ports (a "PLC power cycle"); the bench world dies with
it (its trays and their truth are lost), so the summary covers the trays of the world running at the end.
The dashboard's session secret is kept in the work folder, so its logins outlast a restart of the demo.
"""

from __future__ import annotations

import argparse
import json
import os
import secrets
import signal
import subprocess
import sys
import tempfile
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path

from core.config import CLASSES
from core.errors import UserError
from cullreplant.commands.common import add_config_option
from cullreplant.commands.host import quiet_bus_logs

READY_TIMEOUT_S = 90.0
BENCH_CAMERA_TIMEOUT_S = 20.0


class DemoError(UserError):
    """The demo could not run; the message says which part failed."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--headless", action="store_true", help="no dashboard; with --trays, exit after the summary")
    parser.add_argument("--trays", type=int, default=0, metavar="N", help="run N trays, then stop (0: until Ctrl-C)")
    parser.add_argument("--tray", metavar="SPEC", help="tray spec (preset hole count or ROWSxCOLS; default tray.spec)")
    parser.add_argument("--speed-factor", type=float, metavar="F",
                        help="emulated time: 1 real time, N faster, 0 as fast as possible (default: 1, headless 0)")
    parser.add_argument("--seed", type=int, default=1, metavar="S", help="seed of the bench world and pick physics")
    parser.add_argument("--path-order", choices=("row-major", "optimized"), help="job order (default cull.path_order)")
    parser.add_argument("--verify-rounds", type=int, metavar="N", help="re-image and retry rounds (default cull.verify_rounds)")
    parser.add_argument("--workdir", metavar="DIR", help="keep records, images and logs here (default: a temporary folder)")
    parser.add_argument("--scenario", metavar="FILE", help="scenario TOML: trays, faults and operator actions (conveyor/scenarios/)")
    parser.add_argument("--timeout-s", type=float, default=1800.0, metavar="S", help="give up after S seconds of wall time")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    add_config_option(parser)


def run(args: argparse.Namespace) -> int:
    from core.config import load_config

    quiet_bus_logs()
    if args.trays < 0:
        raise DemoError(f"--trays {args.trays}: give 0 (until stopped) or a number of trays")
    base = load_config(args.config)
    scenario = _load_scenario(args.scenario, base) if args.scenario else None
    trays = args.trays or (scenario.tray_count if scenario else 0)
    if args.headless and not trays:
        raise DemoError("--headless needs --trays N (there is no dashboard to stop it from)")
    speed = args.speed_factor if args.speed_factor is not None else (
        scenario.speed_factor if scenario and scenario.speed_factor is not None else (0.0 if args.headless else 1.0))
    # the bench camera renders each picture (about a second at 2548 px, more on a busy CPU): give it time
    overrides: dict = {"plc": {"speed_factor": speed, "seed": args.seed}, "cull": {},
                       "camera": {"timeout_s": max(base.camera.timeout_s, BENCH_CAMERA_TIMEOUT_S)}}
    tray_spec = args.tray or (_scenario_spec(scenario) if scenario else None)
    if tray_spec:
        overrides["tray"] = {"spec": tray_spec}
    if args.path_order:
        overrides["cull"]["path_order"] = args.path_order
    if args.verify_rounds is not None:
        overrides["cull"]["verify_rounds"] = args.verify_rounds
    config = load_config(args.config, overrides=overrides)
    # closed-loop verification needs the PLC to keep the tray at the station after each job
    config = load_config(args.config, overrides=overrides | {
        "plc": overrides["plc"] | {"hold_tray_after_job": config.cull.verify_rounds > 0 or base.plc.hold_tray_after_job}})
    workdir = Path(args.workdir) if args.workdir else default_workdir(args.headless)
    workdir.mkdir(parents=True, exist_ok=True)
    demo = Demo(config, workdir, trays=trays, speed=speed, seed=args.seed, headless=args.headless,
                quiet=args.json, scenario=scenario, scenario_path=args.scenario)
    stopping = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stopping.set())
    try:
        demo.start()
        demo.run(stopping, timeout_s=args.timeout_s)
        summary = demo.summary()  # after Ctrl-C too: what was done so far
    finally:
        demo.stop()
    if args.json:
        print(json.dumps(summary, indent=1))
    else:
        print(summary_text(summary))
    return 0


def _load_scenario(path: str, config):
    """The scenario checked before anything starts (the PLC's faults too): a bad file is one line naming the key."""
    from conveyor.scenario import load_scenario
    from plc_emulator.bench_faults import PLC_FAULTS

    return load_scenario(path, bench=config.conveyor.bench, extra_faults={n: f.check for n, f in PLC_FAULTS.items()})


def _scenario_spec(scenario) -> str | None:
    """The one tray spec a scenario's trays all name (the host must expect the trays it is fed), else None."""
    specs = {entry.spec for entry in (*scenario.trays, *scenario.on_belt)}
    return specs.pop() if len(specs) == 1 and "" not in specs else None


def default_workdir(headless: bool) -> Path:
    """Headless runs get a fresh temporary folder; the dashboard's demo keeps one folder per user, so its records
    and the dashboard's session secret (the logins) outlast a restart of the demo."""
    if headless:
        return Path(tempfile.mkdtemp(prefix="cullreplant-demo-"))
    state = Path(os.environ.get("XDG_STATE_HOME") or Path.home() / ".local" / "state")
    return state / "cullreplant" / "demo"


def session_secret(workdir: Path) -> bytes:
    """The dashboard's session secret, made once per work folder (mode 0600): a restarted demo keeps the logins
    it gave (the start-up token is still new and one-time on every start)."""
    path = workdir / "dashboard.secret"
    try:
        secret = path.read_bytes()
        if len(secret) >= 32:
            return secret
    except FileNotFoundError:
        pass
    secret = secrets.token_bytes(32)
    temporary = path.with_name(f".{path.name}.tmp{os.getpid()}")
    fd = os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as handle:
        handle.write(secret)
    os.replace(temporary, path)
    return secret


class Demo:
    def __init__(self, config, workdir: Path, *, trays: int, speed: float, seed: int, headless: bool, quiet: bool,
                 scenario=None, scenario_path: str | None = None):
        self.config = config
        self.workdir = workdir
        self.trays = trays
        self.speed = speed
        self.seed = seed
        self.headless = headless
        self.quiet = quiet
        self.emulator: subprocess.Popen | None = None
        self.service = None
        self.dashboard = None
        self.lab: LabClient | None = None
        self.rounds: dict[int, dict] = {}  # capture_seq -> truth after the first job (for first-pass scoring)
        self._supply_next_t = 0.0
        self._log = None
        self.scenario = scenario
        self.scenario_path = scenario_path
        self.operator = None  # the scenario's operator (cullreplant.scripted_operator)
        self.fault_runner = None  # and its faults set on a condition (the same runner, through the lab interface)
        self.ports: tuple[int, int] | None = None  # Modbus TCP, lab: a restarted emulator binds the same
        self.power_cycles: list[dict] = []  # each dead emulator process the demo started again
        self.first_tray_id = 1  # the summary's trays: those of the bench world running now
        self.started_t_s = time.time()

    def say(self, text: str) -> None:
        if not self.quiet:
            print(f"demo: {text}", flush=True)

    # --- start and stop ---------------------------------------------------------------------
    def start(self) -> None:
        from host.service import HostService

        self.ports = free_port(), free_port()
        modbus_port, lab_port = self.ports
        self._log = (self.workdir / "emulator.log").open("a")
        self._start_emulator()
        self.lab = LabClient(f"http://127.0.0.1:{lab_port}")
        capture = f"snapshot+http://127.0.0.1:{lab_port}/captures/{{capture_seq}}.jpg"
        verify = self.lab.work_station_source()
        if not verify and self.config.cull.verify_rounds:
            self.say("the bench camera has no work-station view yet: verification uses the PLC's per-cell results only")
        self.service = HostService(
            self.config, plc_url=f"modbus-tcp://127.0.0.1:{modbus_port}", camera_source=capture,
            verify_camera_source=verify, db_path=str(self.workdir / "records.db"), image_dir=str(self.workdir / "images"),
            on_round=self._on_round,
        ).start()
        self.first_tray_id = self._next_tray_id()
        older = self.first_tray_id - 1
        earlier = (f" (they hold {older} tray{'s' if older != 1 else ''} of earlier runs: this run's are numbered from "
                   f"{self.first_tray_id})" if self.first_tray_id > 1 else "")
        self.say(f"emulator on modbus-tcp://127.0.0.1:{modbus_port} and {self.lab.url} (speed factor {self.speed:g}); "
                 f"host records in {self.workdir}{earlier}; classifier: {self.service.analyser.note}")
        if not self.headless:
            from web.server import DashboardServer

            self.dashboard = DashboardServer(self.service, self.config, secret_key=session_secret(self.workdir)).start()
            print(f"host: dashboard at {self.dashboard.url}", flush=True)

    def _start_emulator(self) -> None:
        config_path = self.workdir / "machine.toml"
        config_path.write_text(self.config.to_toml())
        modbus_port, lab_port = self.ports
        command = [sys.executable, "-m", "cullreplant", "emulator", "--config", str(config_path),
                   "--modbus-tcp", f"127.0.0.1:{modbus_port}", "--lab-http", f"127.0.0.1:{lab_port}",
                   "--speed-factor", f"{self.speed:g}", "--seed", str(self.seed)]
        if self.scenario_path:
            command += ["--scenario", str(Path(self.scenario_path).resolve())]
        elif self.trays:
            command += ["--trays", str(self.trays)]
        # its own session: Ctrl-C in the terminal reaches the demo alone, which still reads the world's truth for
        # the summary and then stops the emulator itself (stop())
        self.emulator = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=self._log, text=True,
                                         env=dict(os.environ, PYTHONUNBUFFERED="1"), start_new_session=True)
        self._wait_ready()

    def _next_tray_id(self) -> int:
        rows = self.service.records.tray_rows()
        return max((t["tray_id"] for t in rows), default=0) + 1

    def watch_emulator(self) -> bool:
        """Start the emulator again if its process died (True if it had)."""
        if self.emulator is None or self.emulator.poll() is None:
            return False
        self._power_cycle()
        return True

    def _power_cycle(self) -> None:
        """The emulator process died: say so in words, start it again on the same ports (the host reconnects by
        itself, with backoff, and resumes from the PLC's state). Its bench world is lost with the process."""
        code = self.emulator.returncode
        when = time.strftime("%H:%M:%S")
        self.say(f"{when}: the emulator process stopped (exit {code}): the machine's controller is gone. Starting it "
                 "again (a PLC power cycle); the bench world (trays on the belt, supply, their truth) was lost with "
                 f"the process, so the summary covers the trays of the new one; see {self.workdir / 'emulator.log'}")
        # recorded before the new process starts: the host reconnects to it at once, and whoever sees the link back
        # (the dashboard, a test) must find the cycle already counted
        self.power_cycles.append({"at": when, "exit": code, "trays_before": self._next_tray_id() - self.first_tray_id})
        self.first_tray_id = self._next_tray_id()
        self._start_emulator()
        if self.headless and self.operator is None:
            self._home_and_start()  # nobody else would: the headless demo is its own operator
        else:
            self.say("the controller is back, unhomed: press Home, then Start on the dashboard")

    def _wait_ready(self) -> None:
        deadline = time.monotonic() + READY_TIMEOUT_S
        lines = []
        while time.monotonic() < deadline:
            line = self.emulator.stdout.readline()
            if not line:
                break
            lines.append(line.rstrip())
            if line.strip() == "ready":
                threading.Thread(target=self._drain, daemon=True).start()
                return
        self.emulator.kill()
        log = (self.workdir / "emulator.log").read_text()[-2000:]
        raise DemoError(f"the emulator did not start: {' / '.join(lines[-5:])} {log.strip()}".strip())

    def _drain(self) -> None:
        for _ in self.emulator.stdout:
            pass

    def stop(self) -> None:
        if self.dashboard is not None:
            self.dashboard.stop()
        if self.service is not None:
            self.service.stop()
        if self.emulator is not None and self.emulator.poll() is None:
            self.emulator.send_signal(signal.SIGTERM)
            try:
                self.emulator.wait(20)
            except subprocess.TimeoutExpired:
                self.emulator.kill()
                self.emulator.wait(5)
        if self._log is not None:
            self._log.close()

    # --- running ------------------------------------------------------------------------------
    def run(self, stopping: threading.Event, *, timeout_s: float) -> None:
        service = self.service
        deadline = time.monotonic() + timeout_s
        self._home_and_start()
        if self.scenario is not None:
            from cullreplant.scripted_operator import ScriptedOperator

            self.operator = ScriptedOperator(service, self.scenario.operators, say=self.say).start()
            self.fault_runner = ScriptedOperator(service, self.scenario.conditional_faults, say=self.say,
                                                 inject=lambda name, value: self.lab.post("/lab/faults", {name: value})).start()
        reported = 0
        while not stopping.is_set():
            self.watch_emulator()
            self._operator()
            done = service.line.trays_done
            if done > reported:
                reported = done
                self.say(progress_line(done, self.trays, service.line.last_done_tray_id))
            if self.trays and self._finished():
                self._wait_records_closed()
                break
            if time.monotonic() > deadline:
                raise DemoError(f"{done} of {self.trays} trays done after {timeout_s:g} s; see {self.workdir}")
            stopping.wait(0.2)
        for runner in (self.operator, self.fault_runner):
            if runner is not None:
                runner.stop()
        try:
            service.command("auto_off", user="demo")
        except UserError:
            pass

    def _home_and_start(self) -> None:
        service = self.service
        self._wait(lambda: service.plc.health.ok and _state(service) is not None, 60, "the host could not reach the emulator's PLC")
        self._command("home")
        self._wait(lambda: _state(service) == "IDLE", 120, "the machine did not finish homing")
        self._command("auto_on")
        self.say("homed; auto on: trays flowing" + (f" ({self.trays})" if self.trays else " (Ctrl-C to stop)"))

    def _wait_records_closed(self, grace_s: float = 30.0) -> None:
        """Every tray is out of the world: give the host a moment to record every picture the camera took (one taken
        just before a PLC reboot may still be in analysis) and to close its last records. A record it never closes is
        in the summary as `open`, a picture it never recorded under `world_trays_without_record`: never dropped."""
        deadline = time.monotonic() + grace_s
        while time.monotonic() < deadline:
            rows = [t for t in self.service.records.tray_rows() if t["tray_id"] >= self.first_tray_id]
            pictured = {c["number"] for c in self.lab.get("/captures") if c["tray_id"]}
            if not [t for t in rows if t["status"] == "open"] and pictured <= {t["capture_seq"] for t in rows}:
                return
            time.sleep(0.2)
        self.say("the host has not recorded and closed every tray the camera pictured (see the summary)")

    def _finished(self) -> bool:
        """Every tray out at the outfeed, none in the host's hand, and the scenario's operator through."""
        if any(r is not None and not r.done.is_set() for r in (self.operator, self.fault_runner)):
            return False
        return self.service.line.tray_in_hand() is None and self._all_left()

    def _operator(self) -> None:
        """What the operator by the machine does in the demo: put a fresh supply tray in place when asked."""
        view = self.service.plc.view
        if view is None or view.status.alarm_name not in ("SUPPLY_EXHAUSTED", "SUPPLY_WRONG_SIZE"):
            return
        if time.monotonic() < self._supply_next_t:
            return
        self._supply_next_t = time.monotonic() + 2.0
        self.lab.post("/lab/supply/replace", {})
        answer = self.service.command("supply_replaced", user="demo operator")
        self.say(f"supply tray replaced ({answer.result})")

    def _all_left(self) -> bool:
        return len(self.lab.get("/lab/score")["trays"]) >= self.trays

    def _command(self, name: str) -> None:
        answer = self.service.command(name, user="demo")
        if not answer.ok:
            raise DemoError(f"{name}: {answer.message}")

    def _wait(self, predicate, timeout_s: float, message: str) -> None:
        deadline = time.monotonic() + timeout_s
        while not predicate():
            if time.monotonic() > deadline:
                raise DemoError(message)
            time.sleep(0.05)

    def _on_round(self, info: dict) -> None:
        """After each job round: keep the truth after the first job (the paper's open-loop result)."""
        if info["round"] != 0 or self.lab is None:
            return
        tray_id = self.lab.tray_of_capture(info["capture_seq"])
        if tray_id is not None:
            self.rounds[info["capture_seq"]] = self.lab.get(f"/lab/trays/{tray_id}")

    # --- the summary --------------------------------------------------------------------------
    def summary(self) -> dict:
        summary = build_summary(self.service.records, self.lab, self.rounds, self.config.cull.classes,
                                first_tray_id=self.first_tray_id, reimage_s=modelled_reimage_s(self.config))
        if self.scenario is not None:
            summary["scenario"] = self.scenario.name
            summary["operator"] = list(self.operator.log) if self.operator is not None else []
            summary["faults_set"] = list(self.fault_runner.log) if self.fault_runner is not None else []
        summary["power_cycles"] = list(self.power_cycles)
        # every alarm raised while the demo ran, oldest first: what the operator saw, in the host's words
        summary["alarms"] = [{"source": a["source"], "name": a["name"], "text": a["text"], "cleared": a["cleared_t_s"] is not None}
                             for a in reversed(self.service.records.alarms()) if a["raised_t_s"] >= self.started_t_s]
        return summary


def modelled_reimage_s(config) -> float:
    """The modelled seconds of one re-image after a job (0 without verification): core.operating_point's figure."""
    from core.operating_point import DEFAULT_REIMAGE_S

    return DEFAULT_REIMAGE_S if config.cull.verify_rounds > 0 else 0.0


def progress_line(done: int, trays: int, tray_id: int | None) -> str:
    """A finished tray named by its number in the records (the summary table's and the dashboard's), which goes on
    from an earlier demo's trays, with the count of this run beside it."""
    count = f"{done}{'/' + str(trays) if trays else ''} this run"
    return f"tray {tray_id} done ({count})" if tray_id is not None else f"{count} done"


def build_summary(records, lab, first_truths: dict[int, dict], cull_classes, *, first_tray_id: int = 1,
                  reimage_s: float = 0.0) -> dict:
    """Per tray and in total: truth vs predictions, first-pass and verified Q (truth-scored), H, times.
    A tray the host could not picture is in the summary too: no predictions, nothing culled; so is one cut off
    (`interrupted`) or let pass, each with its status and reason, and left out of the percentages. A tray the
    host closed that has not reached the outfeed yet (Ctrl-C) is scored from the world's truth as it is now.
    Only trays from `first_tray_id` on: older records belong to a bench world that is gone (a power cycle).

    work_s is PLC-clock seconds, reproducible whatever the CPU load: the cells' cycle times of every round
    (the PLC's own step timing; a wait for a supply swap is not in them) plus one modelled re-image
    (`reimage_s`) per job round, as bench/bench_speed.py counts them. The host's wall-clock tray time
    (its real re-imaging at speed factor 0) stays in tray_s_mean."""
    # an open record is in the summary too, as `open`: a tray the host never closed must show, not vanish
    host_trays = {t["capture_seq"]: t for t in records.tray_rows() if t["tray_id"] >= first_tray_id}
    captures = {c["number"]: c["tray_id"] for c in lab.get("/captures")}
    predictions: dict[int, list[str]] = {}
    world_of: dict[int, int] = {}
    for seq, tray in host_trays.items():
        world_id = captures.get(seq)
        if not world_id:
            continue
        world_of[seq] = world_id
        cells = records.cells(tray["tray_id"], 0)
        if cells:
            predictions[world_id] = [c.cls for c in cells]
    scored = {s["tray_id"]: s for s in lab.post("/lab/score", {"predictions": predictions})["trays"]}
    rows = []
    for seq, world_id in sorted(world_of.items()):
        truth = lab.get(f"/lab/trays/{world_id}")
        if world_id not in scored:  # still on the belt: closed by the host, not out at the outfeed yet
            scored[world_id] = _score_on_belt(truth, predictions.get(world_id), cull_classes)
        row = _tray_row(host_trays[seq], truth, first_truths.get(seq), scored[world_id], predictions.get(world_id, []), cull_classes)
        rows.append({**row, **_plc_work_s(records, host_trays[seq], reimage_s)})
    # the world's trays that no record of this run names: pictured by the camera (a record lost: the host could have
    # had it), or let out never pictured (e.g. run out unworked by the conveyor's power-up run: no host could know them)
    recorded = set(world_of.values())
    pictured = {c["tray_id"] for c in lab.get("/captures") if c["tray_id"]}
    finished = set(lab.get("/lab/state")["finished"])
    return {"trays": rows, "totals": _totals(rows), "world_trays_without_record": sorted(pictured - recorded),
            "world_trays_never_pictured": sorted(finished - pictured - recorded)}


def _tray_row(host: dict, truth: dict, first: dict | None, score: dict, predicted: list[str], cull_classes) -> dict:
    from core.metrics import CullCounts

    intake = [c["intake"] for c in truth["cells"]]
    counts = _first_pass(first or truth, cull_classes)
    row = {
        "tray": host["tray_id"],
        "world_tray": truth["tray_id"],
        "spec": host["spec"],
        "cells": len(intake),
        "truth": {k: intake.count(k) for k in CLASSES},
        "predicted": {k: predicted.count(k) for k in CLASSES},
        "classification_accuracy_pct": score["accuracy_pct"],
        "culled": counts.failed_cells - counts.not_culled,
        "replanted": counts.failed_cells - counts.not_culled - counts.replant_failed,
        "not_culled": counts.not_culled,
        "replant_failed": counts.replant_failed,
        "Q1_pct": counts.q1_pct,
        "Q2_pct": counts.q2_pct,
        "Q_pct": counts.q_pct,
        "Q_verified_pct": CullCounts(score["failed_cells"], score["not_culled"], score["replant_failed"]).q_pct,
        "H_pct": score["h_pct"],
        "cycle_s_mean": host["cycle_s_mean"],
        "tray_s_mean": host["tray_s"],
        # bad cells made right after the last round (job_s and work_s: _plc_work_s)
        "good_replacements": sum(1 for c in truth["cells"] if c["intake"] in cull_classes and c["now"] == "healthy"),
        "rounds": host["rounds"],
        "status": host["status"],
        "close_reason": host["close_reason"],
        "cells_unworked": host["cells_unworked"],
        "parameters": host["parameters"],  # the PLC's working parameters its first job ran with
    }
    if host["status"] == "open":  # still on its way (Ctrl-C): nothing to score yet, not Q 0
        row.update(dict.fromkeys(("Q1_pct", "Q2_pct", "Q_pct", "Q_verified_pct", "H_pct"), None))
    return row


def _score_on_belt(truth: dict, predicted: list[str] | None, cull_classes) -> dict:
    """The lab's score of a tray that has not left yet, from its truth now: S, S1, S2 and the accuracy (H needs
    the tray at the outfeed: None)."""
    from core.metrics import accuracy_pct

    cells = truth["cells"]
    failed = [c for c in cells if c["intake"] in cull_classes]
    right = sum(p == c["intake"] for p, c in zip(predicted or [], cells, strict=False))
    return {"accuracy_pct": accuracy_pct(right, len(cells)) if predicted else None, "failed_cells": len(failed),
            "not_culled": sum(bool(c["original_plug"]) for c in failed),
            "replant_failed": sum(not c["original_plug"] and c["now"] != "healthy" for c in failed), "h_pct": None}


def _plc_work_s(records, host: dict, reimage_s: float) -> dict:
    """A tray's time at the work station by the PLC's clock: job_s = its cells' cycle times over every round,
    work_s = job_s + one modelled re-image per job round (none for a tray that was never worked)."""
    job_s = sum(op.cycle_s or 0.0 for op in records.operations(host["tray_id"]))
    images = (host["rounds"] or 0) if job_s else 0
    return {"job_s": job_s, "reimages": images, "work_s": job_s + images * reimage_s}


def _first_pass(truth: dict, cull_classes):
    """The paper's counts from the world's truth right after the first job (before any retry)."""
    from core.metrics import CullCounts

    failed = not_culled = replant_failed = 0
    for cell in truth["cells"]:
        if cell["intake"] not in cull_classes:
            continue
        failed += 1
        if cell["original_plug"]:
            not_culled += 1
        elif cell["now"] != "healthy":
            replant_failed += 1
    return CullCounts(failed, not_culled, replant_failed)


def _totals(rows: list[dict]) -> dict:
    """Counts summed; percentages and times as the paper's 'Average' (mean of per-tray values)."""
    from core.metrics import accuracy_pct, mean_pct

    cells = sum(r["cells"] for r in rows)
    classified = [r for r in rows if r["classification_accuracy_pct"] is not None]
    correct = sum(r["classification_accuracy_pct"] * r["cells"] / 100 for r in classified)
    totals = {"trays": len(rows), "cells": cells}
    for key in ("truth", "predicted"):
        totals[key] = {k: sum(r[key][k] for r in rows) for k in CLASSES}
    # of the cells the host classified (a tray it could not picture has no predictions)
    totals["classification_accuracy_pct"] = accuracy_pct(round(correct), sum(r["cells"] for r in classified))
    for key in ("culled", "replanted", "not_culled", "replant_failed", "good_replacements", "job_s", "work_s"):
        totals[key] = sum(r[key] for r in rows)
    # the rate of the trays the host closed: an open one's cells made right so far count in the world's truth before its
    # job's cycle times reach the records (they are written when the job ends), which would inflate the rate
    closed = [r for r in rows if r["status"] != "open"]
    closed_work_s = sum(r["work_s"] for r in closed)
    totals["good_per_hour"] = sum(r["good_replacements"] for r in closed) / closed_work_s * 3600 if closed_work_s else None
    totals["trays_by_status"] = {status: sum(r["status"] == status for r in rows) for status in {r["status"] for r in rows}}
    finished = [r for r in rows if r["status"] == "done"]  # a tray cut off or not worked has no Q (issue 14)
    for key in ("Q1_pct", "Q2_pct", "Q_pct", "Q_verified_pct", "H_pct", "cycle_s_mean", "tray_s_mean"):
        totals[key] = mean_pct(r[key] for r in finished)
    return totals


def summary_text(summary: dict) -> str:
    t = summary["totals"]
    lines = [f"{'tray':>5} {'cells':>5} {'acc%':>6} {'S':>3} {'S1':>3} {'S2':>3} {'Q1%':>6} {'Q2%':>6} {'Q%':>6} "
             f"{'Qver%':>6} {'H%':>6} {'cycle_s':>7} {'tray_s':>7}"]
    for r in summary["trays"]:
        s = r["culled"] + r["not_culled"]
        lines.append(f"{r['tray']:>5} {r['cells']:>5} {_f(r['classification_accuracy_pct'])} {s:>3} {r['not_culled']:>3} "
                     f"{r['replant_failed']:>3} {_f(r['Q1_pct'])} {_f(r['Q2_pct'])} {_f(r['Q_pct'])} {_f(r['Q_verified_pct'])} "
                     f"{_f(r['H_pct'])} {_f(r['cycle_s_mean'], 7)} {_f(r['tray_s_mean'], 7)}")
    lines.append(f"total: {t['trays']} trays, {t['cells']} cells, accuracy {_f(t['classification_accuracy_pct'], 0)} % (on rendered trays), "
                 f"Q1 {_f(t['Q1_pct'], 0)} %, Q2 {_f(t['Q2_pct'], 0)} %, Q {_f(t['Q_pct'], 0)} %, "
                 f"Q after verification {_f(t['Q_verified_pct'], 0)} %, H {_f(t['H_pct'], 0)} %")
    open_trays = sum(r["status"] == "open" for r in summary["trays"])
    lines.append(f"good replacements {t['good_replacements']} in {t['work_s']:.1f} s at the work station (PLC clock, "
                 f"re-images modelled): {_f(t['good_per_hour'], 0)} per hour"
                 + (f" (of the closed trays; {open_trays} still open left out)" if open_trays else ""))
    if t["trays"]:  # Q and the times count finished (done) trays only
        lines.append("trays by status: " + ", ".join(f"{status} {n}" for status, n in sorted(t["trays_by_status"].items())))
    for row in summary["trays"]:
        if row["status"] != "done":
            why = row["close_reason"] or ("on its way: pictured, not finished when the demo stopped" if row["status"] == "open"
                                          else "no reason recorded")
            lines.append(f"tray {row['tray']} {row['status']}: {why}")
    for cycle in summary.get("power_cycles", []):
        lines.append(f"PLC power cycle at {cycle['at']} (the emulator process stopped, exit {cycle['exit']}): "
                     f"{cycle['trays_before']} tray(s) before it were lost with its bench world and are not above")
    for row in summary.get("operator", []):
        lines.append(f"operator {row['action']} at PLC {row.get('plc_s', '-')} s: {row['result']} ({row['message']})")
    return "\n".join(lines)


def _f(value, width: int = 6) -> str:
    return f"{'-':>{width}}" if value is None else f"{value:>{width}.2f}"


def _state(service) -> str | None:
    view = service.plc.view
    return getattr(view.status.state, "name", None) if view is not None else None


def free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class LabClient:
    """The bench's lab interface (JSON over HTTP): truth and scores, for the demo's summary only."""

    def __init__(self, url: str, timeout_s: float = 30.0):
        self.url = url
        self.timeout_s = timeout_s

    def get(self, path: str):
        return self._call(urllib.request.Request(self.url + path))

    def post(self, path: str, body: dict):
        request = urllib.request.Request(self.url + path, data=json.dumps(body).encode(), method="POST",
                                         headers={"Content-Type": "application/json"})
        return self._call(request)

    def _call(self, request):
        try:
            with urllib.request.urlopen(request, timeout=self.timeout_s) as response:
                return json.loads(response.read())
        except urllib.error.HTTPError as exc:
            raise DemoError(f"lab interface {request.full_url}: HTTP {exc.code} {exc.read()[:200]!r}") from None
        except (urllib.error.URLError, OSError) as exc:
            raise DemoError(f"lab interface {request.full_url}: {exc}") from None

    def tray_of_capture(self, capture_seq: int) -> int | None:
        for capture in self.get("/captures"):
            if capture["number"] == capture_seq:
                return capture["tray_id"] or None
        return None

    def work_station_source(self) -> str:
        """The bench camera's view of the work station ({capture_seq}: that tray), if it has one."""
        if "/station.jpg" in self.get("/").get("camera", {}):
            return f"snapshot+{self.url}/station.jpg?capture={{capture_seq}}"
        return ""
