"""The end of a job round: the PLC's figures, the re-image at the work station, a retry or the release.

Owns the check in flight (the re-image of the tray in hand, between the end of its round and the retry or release);
works on the tray in hand (Work). May read the PLC's cycle times, use the verify camera and the classifier, record
outcomes and the verify round, start the retry round through the job runner, and let the tray go with an empty job
(the PLC's hold_tray_after_job contract), which it sends again until the PLC accepts it.

The check's picture and classification take seconds (a CNN on a small CPU), so they run on a thread of their own,
off the line's lock: the line goes on reading the PLC, mirroring its alarms and taking captures, and the dashboard's
snapshot (which reads the tray in hand under that lock) goes on being published, so the machine view keeps moving
through the round end instead of freezing and then jumping. The tray waits in phase AWAITING_CHECK meanwhile; each
reading at the station looks whether the check is back and then decides the retry or the release, as before.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from core.contract.job import JobRequest
from core.contract.vocabulary import CommandResult, State
from core.errors import UserError
from core.tray import TraySpec
from host.alarms import host_alarm
from host.analysis import Classified, analysis_dict, cell_records
from host.intake import grab
from host.job_runner import JOB_RETRY_S
from host.plc_link import PlcView
from host.policy import CellDecision
from host.verify import PlcCellResults
from host.work import Phase, Work, name_of

if TYPE_CHECKING:
    from host.line import Line


@dataclass
class _Check:
    """The re-image of one tray after one round, running off the line's lock."""

    work: Work
    round_no: int
    started_t: float = field(default_factory=time.monotonic)
    seconds: float = 0.0
    decisions: list[CellDecision] | None = None
    classified: Classified | None = None
    done: threading.Event = field(default_factory=threading.Event)

    def of(self, work: Work) -> bool:
        return self.work is work and self.round_no == work.round_no


class RoundEnd:
    def __init__(self, line: Line) -> None:
        self.line = line
        self._check: _Check | None = None

    @property
    def checking(self) -> bool:
        """A check picture is being taken or classified (for tests and the dashboard's words)."""
        check = self._check
        return check is not None and not check.done.is_set()

    @property
    def verifying(self) -> bool:
        return self.line.params.config.cull.verify_rounds > 0

    def end_round(self, work: Work, view: PlcView) -> None:
        records = self.line.records
        cells = view.cells
        results = PlcCellResults(frozenset(cells.done), frozenset(cells.cull_failed), frozenset(cells.replant_failed))
        job_s, cycles = self._plc_times(work, view)  # first: a bus error here leaves the round to the next reading
        self.line.jobs.record_cells(work, view)
        records.set_cycle_times(work.job_row, cycles)
        if work.round_no == 0:  # the tray's mean cycle: the first job's full cull-discard-replant cycles, as the PLC
            work.cycles += [cycles[i] for i in work.order if i in cycles and i in cells.ok]  # clocked them
        outcomes = work.ledger.record_job(results)
        work.work_s += job_s or 0.0
        complete = set(work.order) <= set(results.done)
        records.update_job(work.job_row, status="done" if complete else "stopped", plc_s=job_s)
        records.record_outcomes(work.pending.tray_id, work.round_no, outcomes)
        if not complete:  # cut off (e-stop, stop, an alarm that lost the position): never closed as done
            self.line.jobs.interrupt(work, view, sorted(set(work.order) - results.done))
            return
        status = view.status
        holding = status.state == State.AUTO_WAIT_JOB and status.station_capture_seq == work.pending.capture_seq
        if not holding and self._tray_comes_back(work, view):
            # the job ended while the PLC was out of auto (a host restart's watchdog reset sends it to IDLE): the
            # tray still stands at the station, and is checked when auto on brings it back (no job without its check)
            work.phase = Phase.AWAITING_CHECK
            work.note = "the job ended while the machine was out of auto: re-imaged when the tray is back"
            return
        self.after_job(work, view)

    def after_job(self, work: Work, view: PlcView) -> None:
        """The round's job has ended complete: the re-image and a retry, or the release."""
        status = view.status
        holding = status.state == State.AUTO_WAIT_JOB and status.station_capture_seq == work.pending.capture_seq
        if holding and self.verifying and work.order:
            self._verify(work, view)
            return
        self._check = None  # the tray left before its check came back: the picture would show another tray
        if self.verifying and work.order and not holding:
            work.note = "the PLC released the tray at once (plc.hold_tray_after_job is off): no re-image, no retry"
        work.ledger.record_check(None)
        self._notify_round(work)
        if holding:
            self.release(work, view)
        else:
            self.line.jobs.finish(work)

    def _tray_comes_back(self, work: Work, view: PlcView) -> bool:
        status = view.status
        return (self.verifying and bool(work.order) and self.line.params.config.plc.hold_tray_after_job
                and not status.state.is_auto and status.station_capture_seq == work.pending.capture_seq)

    def _plc_times(self, work: Work, view: PlcView) -> tuple[float | None, dict[int, float]]:
        """The ended job's time and its cells' cycle times by the PLC's clock, if the PLC still shows that job."""
        if view.status.last_job_id != work.job_id or not work.order:
            return None, {}
        cycles = self.line.plc.call("cycle times", lambda c: c.read_cell_cycles_s(work.order))
        return view.status.job_time_s, cycles

    # ---- verification --------------------------------------------------------------------------------
    def _verify(self, work: Work, view: PlcView) -> None:
        """Start the tray's check, or, once it is back, record it and decide the retry or the release."""
        check = self._check
        if check is None or not check.of(work):
            self._start_check(work)
            return
        if not check.done.is_set():
            return  # still taking or classifying the picture; the next reading looks again
        self._check = None
        line = self.line
        decisions, classified = check.decisions, check.classified
        work.verify_s += check.seconds
        outcomes = work.ledger.record_check(decisions)
        line.records.record_outcomes(work.pending.tray_id, work.round_no, outcomes)
        retry = sorted(work.ledger.retry_targets())
        more = bool(retry) and work.round_no - work.resumes < line.params.config.cull.verify_rounds
        if classified is not None:
            self._record_verify_round(work, decisions, classified, retry if more else [])
        self._notify_round(work)
        if more:
            holes = work.ledger.holes() & set(retry)
            work.ledger.start_retry(retry)
            work.round_no += 1
            line.jobs.start_round(work, line.plc.view or view, cells=retry, replant_only=holes)
            return
        self.release(work, line.plc.view or view)

    def _start_check(self, work: Work) -> None:
        check = _Check(work, work.round_no)
        self._check = check
        work.phase = Phase.AWAITING_CHECK
        work.note = "the tray is re-imaged at the work station (the check after its job)"

        def run() -> None:
            try:
                check.decisions, check.classified = self._check_picture(work)
            except Exception as exc:  # noqa: BLE001 - any failure is a check without a picture, never a dead line
                self.line.note(f"the check picture failed: {exc}")
            finally:
                check.seconds = time.monotonic() - check.started_t
                check.done.set()
                self.line.on_change()

        threading.Thread(target=run, name=f"host-check-t{work.pending.tray_id}", daemon=True).start()

    def _record_verify_round(self, work: Work, decisions: list[CellDecision], classified: Classified,
                             retry: list[int]) -> None:
        line = self.line
        tray_id, round_no = work.pending.tray_id, work.round_no + 1
        override = {d.index: ("cull" if d.index in retry else "keep") for d in decisions}
        image_id, path = line.images.save(classified.analysis.rectified, f"t{tray_id:06d}-r{round_no}-verify")
        line.records.record_round(tray_id, round_no, cell_records(classified, action_override=override),
                                  image_path=str(path), purpose="verify")
        line.intake.latest = analysis_dict(classified, image_id=image_id, capture_seq=work.pending.capture_seq,
                                           tray_id=tray_id, round_no=round_no, t_s=time.time())

    def _check_picture(self, work: Work) -> tuple[list[CellDecision] | None, Classified | None]:
        line = self.line
        camera = line.verify_camera
        if camera is None:
            return None, None
        try:
            frame = grab(camera, work.pending.capture_seq, line.stopping)
        except UserError as exc:
            info = host_alarm("VERIFY_CAMERA_LOST")
            line.records.raise_alarm("host", info.code, info.name, info.text.format(source=camera.text, error=exc))
            return None, None
        line.records.clear_alarms("host", host_alarm("VERIFY_CAMERA_LOST").code)
        try:
            classified = line.analyser.classify(frame.image_bgr, work.pending.spec, line.params.config.cull,
                                                source=frame.source)
        except UserError as exc:
            info = host_alarm("ANALYSIS_FAILED")
            line.records.raise_alarm("host", info.code, info.name,
                                     info.text.format(capture=work.pending.capture_seq, error=exc))
            return None, None
        return classified.decisions, classified

    # ---- the release -------------------------------------------------------------------------------------
    def release(self, work: Work, view: PlcView | None = None) -> None:
        """Let a held tray go with an empty job (the PLC's hold_tray_after_job contract), then close its record.
        Until the PLC accepts, the tray stays in hand in phase RELEASING and the release is sent again."""
        work.phase = Phase.RELEASING
        view = view or self.line.plc.view
        if view is None or time.monotonic() < work.next_try_t:
            return
        work.next_try_t = time.monotonic() + JOB_RETRY_S
        try:
            result = self.send_empty_job(work.pending.spec)
        except UserError as exc:
            work.note = f"release of tray {work.pending.tray_id} failed: {exc}; retrying"
            return
        if result == CommandResult.ACCEPTED:
            self.line.jobs.finish(work)
        else:
            work.note = f"the PLC refused to release tray {work.pending.tray_id}: {name_of(result)}; retrying"

    def send_empty_job(self, spec: TraySpec) -> CommandResult:
        job = JobRequest(self.line.records.next_counter("job_id", modulo=2**32), spec.rows, spec.cols)
        return self.line.plc.call("release", lambda client: client.start_job(job))

    def _notify_round(self, work: Work) -> None:
        """Tell an observer (the demo's scorer) that a round ended; whatever it does never disturbs the line."""
        on_round = self.line.on_round
        if on_round is None:
            return
        info = {
            "tray_id": work.pending.tray_id, "capture_seq": work.pending.capture_seq, "round": work.round_no,
            "job_id": work.job_id, "targets": sorted(work.ledger.targets),
            "outcomes": work.ledger.outcomes(work.round_no),
        }
        try:
            on_round(info)
        except Exception as exc:  # noqa: BLE001 - an observer's failure is its own
            self.line.note(f"round observer failed: {exc}")
