"""The host's work on the line: picture each tray, decide, hand the job to the PLC, follow it, verify.

The PLC's state is the truth the line follows; the line itself only remembers what it sent
and what it saw, and writes each of those to the records before acting on it. So a host
started again in the middle of a job (or after the PLC restarted) reads its open trays from
the records, reads the PLC, and either follows the job it finds there, sends the one it had
staged but never got acknowledged, or closes the tray with the reason. A START_JOB is only
sent for a job the PLC does not already hold (its job_id_active), so no cell is culled twice.

Per tray:
  capture_seq changes (sensor 1)  -> grab that capture's frame, classify every cell in one
                                     pass, apply the cull policy, record tray + round 0
  the tray stops at the station   -> plan the order, stage the job (records), write it,
  (AUTO_WAIT_JOB, station seq)       START_JOB with a new sequence number
  AUTO_WORKING                    -> record each cell as the PLC's masks report it
  job done                        -> the PLC's job time and cycle times of its cells (its own
                                     clock, read once), re-image at the work station, re-classify, retry the
                                     cells still unqualified (up to cull.verify_rounds),
                                     then release the tray and close its record
"""

from __future__ import annotations

import collections
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from core.contract import points as contract
from core.contract.vocabulary import ALARM_BY_NAME, Command, CommandResult, State
from core.errors import UserError
from core.tray import TraySpec, parse_tray_spec
from host.alarms import host_alarm
from host.analysis import Analyser, Classified, analysis_dict, cell_records
from host.camera import CameraLink
from host.images import ImageStore
from host.models import ModelShelf
from host.parameters import Parameters
from host.path import plan_job
from host.plc_link import PlcLink, PlcView
from host.policy import CellDecision
from host.records import Records, TraySummary
from host.review_hold import ReviewDesk
from host.verify import PlcCellResults, TrayLedger

# What the contract offers beyond the paper's row-major order (see docs/host.md): checked once, by name.
ORDER_SUPPORTED = "cull_order" in contract.BY_NAME
REPLANT_ONLY_SUPPORTED = "replant_mask" in contract.BY_NAME
RETRY_LATER = {CommandResult.REFUSED_STATE, CommandResult.REFUSED_BUSY, CommandResult.REFUSED_NO_SUPPLY,
               CommandResult.REFUSED_ALARM, CommandResult.REFUSED_ESTOP}
JOB_RETRY_S = 1.0
GRAB_ATTEMPTS = 4  # a triggered capture is asked for again (with the camera's backoff) before the tray goes unseen
WATCHDOG_CODE = ALARM_BY_NAME["HOST_WATCHDOG"].code
WORKING_STATES = {State.AUTO_WORKING, State.PAUSED, State.ALARM, State.ESTOP}


@dataclass
class Pending:
    """A tray pictured and classified, not yet at the work station."""

    tray_id: int
    capture_seq: int
    spec: TraySpec
    decisions: list[CellDecision]
    classified: Classified | None = None  # None when restored from the records after a restart


@dataclass
class Work:
    """The tray at the work station and the job round in hand."""

    pending: Pending
    ledger: TrayLedger
    round_no: int = 0
    job_row: int | None = None
    job_id: int = 0
    order: list[int] = field(default_factory=list)
    replant_only: frozenset[int] = frozenset()  # cells of the job whose plug is gone: replant without a cull
    phase: str = "starting"  # starting | running | done
    recorded: set[int] = field(default_factory=set)
    work_s: float = 0.0
    verify_s: float = 0.0
    cycles: list[float] = field(default_factory=list)  # the first job's full cycles (culled and replanted), PLC s
    next_try_t: float = 0.0
    fresh_epoch: int = 0  # readings older than the job's START_JOB say nothing about it
    note: str = ""
    close_reason: str = ""  # set for a tray that passes without work (no picture): closed, not done
    close_status: str = "closed"  # review (issue 13): "passed" for a tray let pass uncut after its review


class Line:
    def __init__(self, *, params: Parameters, records: Records, plc: PlcLink, camera: CameraLink,
                 verify_camera: CameraLink | None, analyser: Analyser, images: ImageStore,
                 on_round: Callable[[dict], None] | None = None, on_change: Callable[[], None] | None = None):
        self.params = params
        self.records = records
        self.plc = plc
        self.camera = camera
        self.verify_camera = verify_camera
        self.analyser = analyser
        self.images = images
        self.on_round = on_round  # the demo's scorer: called after each job round, never needed for control
        self.on_change = on_change or (lambda: None)
        self._lock = threading.RLock()
        self._pending: dict[int, Pending] = {}
        self._failed_captures: dict[int, str] = {}
        self._in_flight: set[int] = set()  # captures queued or being analysed
        self._handled: collections.deque[int] = collections.deque(maxlen=64)  # captures whose tray was worked
        self._fresh_epoch = 0
        self.work: Work | None = None
        self.latest: dict | None = None  # latest analysis dict for the dashboard
        self.trays_done = 0
        self._last_capture: int | None = None
        self._connection = 0
        self._last_alarm = 0
        self._refused_parameters: dict | None = None
        self._watchdog_reset_t = 0.0
        self._run_state = State.BOOT  # the last state seen outside ALARM and ESTOP
        self._restore_auto = False
        self._release_retry_t = 0.0
        self._captures: queue.Queue[int | None] = queue.Queue()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self.review = ReviewDesk(records, params)  # review (issue 13): trays held for a person, corrections
        self.models = ModelShelf(records, analyser, params.config.host.models_dir)  # review (issue 13)
        self._restore()

    # --- lifetime -----------------------------------------------------------------------
    def start(self) -> None:
        self._stop.clear()
        for name, target in (("host-line", self._run), ("host-capture", self._capture_loop)):
            thread = threading.Thread(target=target, name=name, daemon=True)
            thread.start()
            self._threads.append(thread)

    def stop(self) -> None:
        self._stop.set()
        self._captures.put(None)
        for thread in self._threads:
            thread.join(10)
        self._threads.clear()

    def _run(self) -> None:
        seen = 0
        while not self._stop.is_set():
            seen = self.plc.wait_reading(seen, 0.5)
            view = self.plc.view
            if view is None or not self.plc.health.ok:
                continue
            try:
                self.step(view)
            except UserError as exc:
                # a bus or camera failure mid-step: the link thread reconnects; the next reading resumes
                self._note(f"{type(exc).__name__}: {exc}")

    # --- one reading ------------------------------------------------------------------------
    def step(self, view: PlcView) -> None:
        with self._lock:
            if view.connection != self._connection:
                self._on_connection(view)
            self._mirror_alarm(view)
            self._apply_parameters(view)
            self._queue_captures(view)
            self._station(view)

    def _on_connection(self, view: PlcView) -> None:
        status = view.status
        first = self._connection == 0
        self._connection = view.connection
        restarted = status.state in (State.BOOT, State.HOMING) or (
            self._last_capture is not None and status.capture_seq < self._last_capture
        )
        if restarted and not first:
            reason = f"the PLC restarted (state {_name(status.state)}) while the tray was in hand; its job was lost"
            self._close_everything(reason, view)
        if restarted or (first and status.state == State.BOOT):
            self._handled.clear()  # a fresh PLC numbers its captures from 1 again
        if restarted or self._last_capture is None:
            # captures before this connection were never ours to take
            self._last_capture = status.capture_seq

    def _close_everything(self, reason: str, view: PlcView) -> None:
        info = host_alarm("PLC_RESTARTED")
        if self.work is not None:
            self.records.raise_alarm("host", info.code, info.name,
                                     info.text.format(state=_name(view.status.state), tray=self.work.pending.tray_id))
            self._close_work(self.work, reason)
        for pending in list(self._pending.values()):
            self._close_pending(pending, "the PLC restarted before the tray reached the work station")
        self._pending.clear()

    def _mirror_alarm(self, view: PlcView) -> None:
        code = view.status.alarm_code
        state = view.status.state
        if state not in (State.ALARM, State.ESTOP):
            if self._restore_auto and state == State.IDLE and view.epoch >= self.plc.epoch:
                self._restore_auto = False
                self.plc.call("AUTO_ON", lambda c: c.send_command(Command.AUTO_ON))
            elif state != State.IDLE:
                self._restore_auto = False
            self._run_state = state
        if code == WATCHDOG_CODE and self.params.config.host.reset_watchdog and time.monotonic() > self._watchdog_reset_t:
            # the host's own heartbeat was missing (it was down, cut off or starved) and beats again: the PLC may
            # go on; a PLC that was in auto without a job in hand goes back to IDLE on the reset, so auto is restored
            self._watchdog_reset_t = time.monotonic() + 1.0
            self._restore_auto = self._run_state.is_auto
            self.plc.call("RESET_ALARM", lambda c: c.send_command(Command.RESET_ALARM))
        if code == self._last_alarm:
            return
        if self._last_alarm:
            self.records.clear_alarms("plc", self._last_alarm)
        if code:
            from core.contract.vocabulary import ALARM_BY_CODE

            info = ALARM_BY_CODE.get(code)
            self.records.raise_alarm("plc", code, info.name if info else f"UNKNOWN_{code}",
                                     info.text if info else "alarm code not in this host's table")
        self._last_alarm = code

    # --- parameters ---------------------------------------------------------------------------
    def parameters_changed(self) -> None:
        self._refused_parameters = None

    def _apply_parameters(self, view: PlcView) -> None:
        """Bring the PLC's working parameters to the desired values while it is not working a job."""
        if view.status.state in (State.AUTO_WORKING, State.HOMING) or not view.parameters:
            return
        desired = self.params.plc_desired()
        if desired == self._refused_parameters:
            return
        diff = {k: v for k, v in desired.items() if k in view.parameters and abs(view.parameters[k] - v) > 0.051}
        if not diff:
            return
        from host.bus import BusRefused

        try:
            self.plc.set_parameters(diff)
        except BusRefused as exc:
            self._refused_parameters = desired
            info = host_alarm("PARAMETER_REFUSED")
            name, value = next(iter(diff.items()))
            self.records.raise_alarm("host", info.code, info.name, info.text.format(name=name, value=value, error=exc))
            return
        self.records.clear_alarms("host", host_alarm("PARAMETER_REFUSED").code)

    # --- captures -----------------------------------------------------------------------------
    def _queue_captures(self, view: PlcView) -> None:
        seq = view.status.capture_seq
        if self._last_capture is None:
            self._last_capture = seq
        while self._last_capture != seq:
            self._last_capture = (self._last_capture + 1) & 0xFFFF
            if self._last_capture:
                self._in_flight.add(self._last_capture)
                self._captures.put(self._last_capture)

    def _capture_loop(self) -> None:
        while not self._stop.is_set():
            seq = self._captures.get()
            if seq is None:
                return
            try:
                self._capture(seq)
            finally:
                self._in_flight.discard(seq)
                self.on_change()

    def _capture(self, capture_seq: int) -> None:
        config = self.params.config
        spec = config.tray.tray_spec()
        self.camera.retarget(config.camera.source)
        self.models.apply_pending()  # review (issue 13): a model switch takes effect between trays
        try:
            frame = _grab(self.camera, capture_seq, self._stop)
        except UserError as exc:
            info = host_alarm("CAMERA_LOST")
            self.records.raise_alarm("host", info.code, info.name, info.text.format(source=self.camera.text, error=exc))
            self._failed_captures[capture_seq] = f"no picture: {exc}"
            return
        self.records.clear_alarms("host", host_alarm("CAMERA_LOST").code)
        try:
            classified = self.analyser.classify(frame.image_bgr, spec, config.cull, source=frame.source,
                                                roi=config.camera.roi)
        except UserError as exc:
            info = host_alarm("ANALYSIS_FAILED")
            self.records.raise_alarm("host", info.code, info.name, info.text.format(capture=capture_seq, error=exc))
            self._failed_captures[capture_seq] = f"picture not analysed: {exc}"
            return
        tray_id = self.records.new_tray(
            spec_name=spec.name, rows=spec.rows, cols=spec.cols, capture_seq=capture_seq, captured_t_s=frame.t_s,
            method=classified.analysis.method, path_order=config.cull.path_order,
            moisture_pct=config.pick.substrate_moisture_pct,
        )
        raw_id, raw_path = self.images.save(frame.image_bgr, f"t{tray_id:06d}-r0-capture", t_s=frame.t_s)
        view_id, view_path = self.images.save(classified.analysis.rectified, f"t{tray_id:06d}-r0-rectified", t_s=frame.t_s)
        self.records.record_round(tray_id, 0, cell_records(classified), image_path=str(raw_path), purpose="capture",
                                  t_s=frame.t_s)
        pending = Pending(tray_id, capture_seq, spec, classified.decisions, classified)
        with self._lock:
            self._pending[capture_seq] = pending
            self.latest = analysis_dict(classified, image_id=view_id, raw_image_id=raw_id, capture_seq=capture_seq,
                                        tray_id=tray_id, t_s=frame.t_s)
        self.review.record(tray_id, classified, self.latest, view_path)  # review (issue 13): verdict, view, alarm
        self.models.record_tray(tray_id)  # review (issue 13): which model classified the tray
        self.on_change()

    # --- the work station -------------------------------------------------------------------
    def _station(self, view: PlcView) -> None:
        status = view.status
        work = self.work
        if work is not None and work.phase != "done":
            self._follow(work, view)
            work = self.work
        if work is None and status.state == State.AUTO_WAIT_JOB and status.station_capture_seq:
            self._arrive(view)

    def _arrive(self, view: PlcView) -> None:
        seq = view.status.station_capture_seq
        if view.epoch < self._fresh_epoch:
            return  # a reading older than the last tray's release
        if seq in self._handled:
            # a tray whose work is finished stands at the station waiting for a job: its release was lost
            # (an alarm during AUTO_RELEASE sends the PLC back to IDLE, and auto on brings the tray back)
            if time.monotonic() > self._release_retry_t:
                self._release_retry_t = time.monotonic() + JOB_RETRY_S
                self._send_empty_job(self.params.config.tray.tray_spec())
            return
        if seq in self._in_flight:
            return  # the picture is still being taken or analysed: the tray waits for it
        self._close_passed(seq)
        pending = self._pending.pop(seq, None)
        if pending is None:
            reason = self._failed_captures.pop(seq, "no picture of this tray (taken before the host started?)")
            info = host_alarm("NO_PICTURE")
            self.records.raise_alarm("host", info.code, info.name, info.text.format(capture=seq))
            spec = self.params.config.tray.tray_spec()
            tray_id = self.records.new_tray(spec_name=spec.name, rows=spec.rows, cols=spec.cols, capture_seq=seq,
                                            captured_t_s=time.time(), method="none", path_order="none")
            pending = Pending(tray_id, seq, spec, [])
            self._handled.append(seq)
            self.work = Work(pending, TrayLedger([]), note=reason, close_reason=reason)
            self._start_round(self.work, view, cells=[])
            return
        self._handled.append(seq)
        self.work = Work(pending, TrayLedger(pending.decisions))
        action = self.review.at_station(self.work)  # review (issue 13): corrections, then work / hold / pass
        if action != "hold":
            self._start_round(self.work, view, cells=[] if action == "pass" else sorted(self.work.ledger.targets))

    def _close_passed(self, seq: int) -> None:
        """Trays pictured before the one now at the station never reached it (lifted off the belt, say)."""
        for other in [s for s in self._pending if 0 < (seq - s) & 0xFFFF < 0x8000]:
            self._close_pending(self._pending.pop(other), f"never reached the work station (capture {seq} came first)")

    def _start_round(self, work: Work, view: PlcView, *, cells: list[int], replant_only: frozenset[int] = frozenset()) -> None:
        config = self.params.config
        spec = work.pending.spec
        order_kind = config.cull.path_order if ORDER_SUPPORTED else "row-major"
        work.order = plan_job(config, spec, cells, order_kind, supply_remaining=view.status.supply_remaining,
                              head_xy=(view.status.x_mm, view.status.y_mm),
                              x_speed_mm_s=view.parameters.get("x_speed_mm_s"),
                              y_speed_mm_s=view.parameters.get("y_speed_mm_s"))
        work.job_id = self.records.next_counter("job_id", modulo=2**32)
        work.job_row = self.records.stage_job(work.pending.tray_id, work.round_no, job_id=work.job_id, cells=work.order)
        work.phase = "starting"
        work.recorded = set()
        work.replant_only = frozenset(replant_only)
        self._send_job(work, view)

    def _send_job(self, work: Work, view: PlcView) -> None:
        if view.status.job_id_active == work.job_id:
            self._accepted(work, view)  # the PLC already holds it: never send it twice
            return
        if time.monotonic() < work.next_try_t:
            return
        work.next_try_t = time.monotonic() + JOB_RETRY_S
        spec = work.pending.spec

        def send(client) -> CommandResult:
            if REPLANT_ONLY_SUPPORTED:
                client.io.write({"replant_mask": frozenset()})
            client.write_job(work.job_id, spec.rows, spec.cols, work.order)
            if ORDER_SUPPORTED and work.order != sorted(work.order):
                client.write_order(work.order)  # after the mask (which resets it to row-major)
            if REPLANT_ONLY_SUPPORTED and work.replant_only:
                client.io.write({"replant_mask": frozenset(work.replant_only)})
            return client.send_command(Command.START_JOB)

        result = self.plc.call("START_JOB", send)
        if result == CommandResult.ACCEPTED:
            self._accepted(work, self.plc.view or view)
            return
        self.records.update_job(work.job_row, status="refused", result=_name(result))
        if result in RETRY_LATER:
            work.note = f"the PLC refused the job ({_name(result)}); retrying"
            return
        info = host_alarm("JOB_REFUSED")
        self.records.raise_alarm("host", info.code, info.name, info.text.format(tray=work.pending.tray_id, result=_name(result)))
        self._close_work(work, f"the PLC refused the job: {_name(result)}")

    def _verifying(self) -> bool:
        return self.params.config.cull.verify_rounds > 0

    def _accepted(self, work: Work, view: PlcView) -> None:
        work.phase = "running"
        work.next_try_t = 0.0  # the retry delay is for refusals; the release may follow at once
        work.fresh_epoch = self.plc.epoch
        self.records.update_job(work.job_row, status="accepted", result="ACCEPTED",
                                command_seq=view.status.command_ack_seq)
        self.on_change()

    def _follow(self, work: Work, view: PlcView) -> None:
        status = view.status
        if work.phase == "held":  # review (issue 13): the tray waits at the station for the operator's decision
            action = self.review.decision(work)
            if action != "hold":
                self._start_round(work, view, cells=[] if action == "pass" else sorted(work.ledger.targets))
            return
        if work.phase == "starting":
            if status.state == State.AUTO_WAIT_JOB and status.station_capture_seq == work.pending.capture_seq:
                self._send_job(work, view)
            elif status.job_id_active == work.job_id:
                self._accepted(work, view)
            elif status.station_capture_seq != work.pending.capture_seq:
                self._close_work(work, "the tray left the work station before its job was started")
            return
        if view.epoch < work.fresh_epoch:
            return  # taken before the job was started
        if work.phase == "releasing":
            still_held = status.state == State.AUTO_WAIT_JOB and status.station_capture_seq == work.pending.capture_seq
            if still_held:
                self._release(work, view)
            else:
                self._finish(work)
            return
        ours = status.job_id_active == work.job_id
        if ours:
            if view.cells is not None:
                self._record_cells(work, view)
            if status.state in WORKING_STATES:
                return  # working, paused, or stopped by an alarm: wait (the operator resets, resumes or stops)
        # The PLC no longer holds our job: it finished, was stopped or abandoned (e-stop). No other job can have
        # started since (only this host starts jobs), so its per-cell masks are still ours.
        self._end_round(work, view)

    def _record_cells(self, work: Work, view: PlcView) -> None:
        """One operation per cell as the masks report it; its cycle time comes with the round's end."""
        cells = view.cells
        new = sorted(set(cells.done) & set(work.order) - work.recorded)
        for index in new:
            self.records.record_operation(
                work.job_row, idx=index, position=work.order.index(index),
                cull_ok=index not in cells.cull_failed, replant_ok=index not in cells.cull_failed | cells.replant_failed,
                cycle_s=None,
            )
            work.recorded.add(index)
        if new:
            self.on_change()

    def _plc_times(self, work: Work, view: PlcView) -> tuple[float | None, dict[int, float]]:
        """The ended job's time and its cells' cycle times by the PLC's clock, if the PLC still shows that job."""
        if view.status.last_job_id != work.job_id or not work.order:
            return None, {}
        cycles = self.plc.call("cycle times", lambda c: c.read_cell_cycles_s(work.order))
        return view.status.job_time_s, cycles

    def _end_round(self, work: Work, view: PlcView) -> None:
        cells = view.cells
        results = PlcCellResults(frozenset(cells.done), frozenset(cells.cull_failed), frozenset(cells.replant_failed))
        job_s, cycles = self._plc_times(work, view)  # first: a bus error here leaves the round to the next reading
        self._record_cells(work, view)
        self.records.set_cycle_times(work.job_row, cycles)
        if work.round_no == 0:  # the tray's mean cycle: the first job's full cull-discard-replant cycles, as the PLC
            work.cycles += [cycles[i] for i in work.order if i in cycles and i in cells.ok]  # clocked them
        outcomes = work.ledger.record_job(results)
        work.work_s += job_s or 0.0
        complete = set(work.order) <= set(results.done)
        self.records.update_job(work.job_row, status="done" if complete else "stopped", plc_s=job_s)
        self.records.record_outcomes(work.pending.tray_id, work.round_no, outcomes)
        status = view.status
        holding = status.state == State.AUTO_WAIT_JOB and status.station_capture_seq == work.pending.capture_seq
        if holding and self._verifying() and work.order:
            self._verify(work, view)
            return
        if self._verifying() and work.order and not holding:
            work.note = "the PLC released the tray at once (plc.hold_tray_after_job is off): no re-image, no retry"
        work.ledger.record_check(None)
        self._notify_round(work)
        if holding:
            self._release(work, view)
        else:
            self._finish(work)

    # --- verification ---------------------------------------------------------------------
    def _verify(self, work: Work, view: PlcView) -> None:
        config = self.params.config
        started = time.monotonic()
        decisions, classified = self._check_picture(work)
        work.verify_s += time.monotonic() - started
        outcomes = work.ledger.record_check(decisions)
        self.records.record_outcomes(work.pending.tray_id, work.round_no, outcomes)
        retry = sorted(work.ledger.retry_targets())
        more = bool(retry) and work.round_no < config.cull.verify_rounds
        if classified is not None:
            override = {d.index: ("cull" if more and d.index in retry else "keep") for d in decisions}
            image_id, path = self.images.save(classified.analysis.rectified,
                                              f"t{work.pending.tray_id:06d}-r{work.round_no + 1}-verify")
            self.records.record_round(work.pending.tray_id, work.round_no + 1,
                                      cell_records(classified, action_override=override),
                                      image_path=str(path), purpose="verify")
            self.latest = analysis_dict(classified, image_id=image_id, capture_seq=work.pending.capture_seq,
                                        tray_id=work.pending.tray_id, round_no=work.round_no + 1, t_s=time.time())
        self._notify_round(work)
        if more:
            holes = work.ledger.holes() & set(retry)
            work.ledger.start_retry(retry)
            work.round_no += 1
            self._start_round(work, self.plc.view or view, cells=retry,
                              replant_only=holes if REPLANT_ONLY_SUPPORTED else frozenset())
            return
        self._release(work, self.plc.view or view)

    def _check_picture(self, work: Work) -> tuple[list[CellDecision] | None, Classified | None]:
        camera = self.verify_camera
        if camera is None:
            return None, None
        config = self.params.config
        try:
            frame = _grab(camera, work.pending.capture_seq, self._stop)
        except UserError as exc:
            info = host_alarm("VERIFY_CAMERA_LOST")
            self.records.raise_alarm("host", info.code, info.name, info.text.format(source=camera.text, error=exc))
            return None, None
        self.records.clear_alarms("host", host_alarm("VERIFY_CAMERA_LOST").code)
        try:
            classified = self.analyser.classify(frame.image_bgr, work.pending.spec, config.cull, source=frame.source)
        except UserError as exc:
            info = host_alarm("ANALYSIS_FAILED")
            self.records.raise_alarm("host", info.code, info.name,
                                     info.text.format(capture=work.pending.capture_seq, error=exc))
            return None, None
        return classified.decisions, classified

    def _release(self, work: Work, view: PlcView | None = None) -> None:
        """Let a held tray go with an empty job (the PLC's hold_tray_after_job contract), then close its record.
        Until the PLC accepts, the tray stays in hand in phase 'releasing' and the release is sent again."""
        work.phase = "releasing"
        view = view or self.plc.view
        if view is None or time.monotonic() < work.next_try_t:
            return
        work.next_try_t = time.monotonic() + JOB_RETRY_S
        try:
            result = self._send_empty_job(work.pending.spec)
        except UserError as exc:
            work.note = f"release of tray {work.pending.tray_id} failed: {exc}; retrying"
            return
        if result == CommandResult.ACCEPTED:
            self._finish(work)
        else:
            work.note = f"the PLC refused to release tray {work.pending.tray_id}: {_name(result)}; retrying"

    def _send_empty_job(self, spec: TraySpec) -> CommandResult:
        job_id = self.records.next_counter("job_id", modulo=2**32)

        def send(client) -> CommandResult:
            if REPLANT_ONLY_SUPPORTED:
                client.io.write({"replant_mask": frozenset()})
            client.write_job(job_id, spec.rows, spec.cols, [])
            return client.send_command(Command.START_JOB)

        return self.plc.call("release", send)

    def _notify_round(self, work: Work) -> None:
        """Tell an observer (the demo's scorer) that a round ended; whatever it does never disturbs the line."""
        if self.on_round is None:
            return
        info = {
            "tray_id": work.pending.tray_id, "capture_seq": work.pending.capture_seq, "round": work.round_no,
            "job_id": work.job_id, "targets": sorted(work.ledger.targets),
            "outcomes": work.ledger.outcomes(work.round_no),
        }
        try:
            self.on_round(info)
        except Exception as exc:  # noqa: BLE001 - an observer's failure is its own
            self._note(f"round observer failed: {exc}")

    # --- closing a tray ---------------------------------------------------------------------
    def _summary(self, work: Work) -> TraySummary:
        culled, replanted = work.ledger.culled_replanted()
        cycles = work.cycles
        return TraySummary(
            first_pass=work.ledger.first_pass(), final=work.ledger.final(), culled=culled, replanted=replanted,
            flagged=len(work.ledger.flagged), rounds=work.round_no + 1,
            cycle_s_mean=sum(cycles) / len(cycles) if cycles else None,
            work_s=work.work_s, verify_s=work.verify_s,
        )

    def _finish(self, work: Work) -> None:
        if work.close_reason:  # review (issue 13): close_status
            self.records.close_tray(work.pending.tray_id, self._summary(work), status=work.close_status,
                                    reason=work.close_reason)
        else:
            self.records.close_tray(work.pending.tray_id, self._summary(work))
        work.phase = "done"
        self.work = None
        self._fresh_epoch = self.plc.epoch
        self.trays_done += 1
        self.on_change()

    def _close_work(self, work: Work, reason: str) -> None:
        if work.job_row is not None and work.phase != "done":
            self.records.update_job(work.job_row, status="abandoned", result=reason[:200])
        work.ledger.record_job(_results_of(self.records.operations(work.pending.tray_id), work.round_no))
        self.records.close_tray(work.pending.tray_id, self._summary(work), status="closed", reason=reason)
        work.phase = "done"
        self.work = None
        self._fresh_epoch = self.plc.epoch
        self.on_change()

    def _close_pending(self, pending: Pending, reason: str) -> None:
        ledger = TrayLedger(pending.decisions)
        ledger.record_job(PlcCellResults(frozenset(), frozenset(), frozenset()))
        summary = TraySummary(first_pass=ledger.first_pass(), final=ledger.final(), culled=0, replanted=0,
                              flagged=len(ledger.flagged), rounds=0, cycle_s_mean=None, work_s=None, verify_s=None)
        self.records.close_tray(pending.tray_id, summary, status="closed", reason=reason)

    # --- restart ------------------------------------------------------------------------------
    def _restore(self) -> None:
        """Open trays from the records: pictured ones wait for the station; one with a job is followed."""
        for tray in reversed(self.records.recent_trays(self._handled.maxlen)):
            if tray["status"] != "open" and tray["capture_seq"]:
                self._handled.append(tray["capture_seq"])
        for tray in self.records.open_trays():
            spec = parse_tray_spec(f"{tray['rows']}x{tray['cols']}").replace(name=tray["spec"])
            decisions = [
                CellDecision(c["idx"], c["action"], bool(c["unsure"]), c["reason"]) for c in self.records.cells(tray["id"], 0)
            ]
            pending = Pending(tray["id"], tray["capture_seq"] or 0, spec, decisions)
            jobs = self.records.jobs(tray["id"])
            if not jobs:
                self._pending[pending.capture_seq] = pending
                continue
            if self.work is not None:
                self._close_pending(pending, "another tray was in hand when the host stopped")
                continue
            work = Work(pending, TrayLedger(decisions))
            self._handled.append(pending.capture_seq)
            operations = self.records.operations(tray["id"])
            for job in jobs[:-1]:
                following = jobs[job["round"] + 1]["cells"]
                work.ledger.record_job(_results_of(operations, job["round"]))
                stored = {c["idx"]: c["outcome"] for c in self.records.cells(tray["id"], job["round"]) if c["outcome"]}
                work.ledger.restore(stored, following)
                work.ledger.start_retry(following)
            last = jobs[-1]
            work.round_no, work.job_row, work.job_id, work.order = last["round"], last["id"], last["job_id"], last["cells"]
            work.recorded = set(_results_of(operations, last["round"]).done)
            work.phase = "running" if last["status"] == "accepted" else "starting"
            if last["status"] in ("done", "stopped", "abandoned", "refused"):
                work.phase = "running"
            self.work = work
            # a tray with a job in hand means the line was in auto when this host stopped: a watchdog alarm it finds
            # on coming back is reset and auto restored, as if this host had seen the PLC working
            self._run_state = State.AUTO_WORKING

    def _note(self, text: str) -> None:
        if self.work is not None:
            self.work.note = text

    # --- for the service ----------------------------------------------------------------------
    def start_now(self) -> tuple[bool, str, str]:
        """The operator's 'start': retry at once a job the PLC refused (e.g. after the supply was replaced)."""
        with self._lock:
            work = self.work
            if work is not None and work.phase == "starting":
                work.next_try_t = 0.0
                return True, "ACCEPTED", f"the job for tray {work.pending.tray_id} is sent again"
        return (False, "NOTHING_TO_START",
                "the host starts each tray's job by itself when the tray reaches the work station; none is waiting")

    def tray_in_hand(self) -> dict | None:
        with self._lock:
            work = self.work
            if work is None:
                return None
            return {
                "tray_id": work.pending.tray_id,
                "capture_seq": work.pending.capture_seq,
                "spec": work.pending.spec.name,
                "rows": work.pending.spec.rows,
                "cols": work.pending.spec.cols,
                "round": work.round_no,
                "job_id": work.job_id,
                "phase": work.phase,
                "order": list(work.order),
                "cull": sorted(work.ledger.targets),
                "flagged": sorted(work.ledger.flagged),
                "recorded": sorted(work.recorded),
                "note": work.note,
            }

    def queued(self) -> list[dict]:
        with self._lock:
            return [{"tray_id": p.tray_id, "capture_seq": p.capture_seq, "cull": len([d for d in p.decisions if d.cull])}
                    for p in self._pending.values()]


def _grab(camera: CameraLink, capture_seq: int, stop: threading.Event):
    """A frame of this capture. A camera that holds its triggered frames (a {capture_seq} source) is asked again
    after a failure - the tray waits at the station for its picture - a live one is not: later it shows another scene."""
    for _ in range((GRAB_ATTEMPTS if camera.per_capture else 1) - 1):
        try:
            return camera.grab(capture_seq)
        except UserError:
            if stop.is_set():
                raise
    return camera.grab(capture_seq)


def _results_of(operations: list[dict], round_no: int) -> PlcCellResults:
    """The PLC's per-cell results of one round as the records kept them (one operation per cell worked)."""
    ops = [op for op in operations if op["round"] == round_no]
    return PlcCellResults(
        frozenset(op["idx"] for op in ops),
        frozenset(op["idx"] for op in ops if op["cull_ok"] == 0),
        frozenset(op["idx"] for op in ops if op["cull_ok"] == 1 and op["replant_ok"] == 0),
    )


def _name(value) -> str:
    return getattr(value, "name", str(value))
