"""The job runner: the tray at the work station, from its arrival to its last round.

Owns the tray in hand (Work), the captures whose trays were worked, and the count of trays
done. May stage jobs in the records, plan their order, hand them to the PLC (PlcClient.start_job)
and record each cell as the PLC's masks report it; at the end of a round it hands over to the
round's end (verify, retry, release) and closes the tray. A START_JOB is only sent for a job the
PLC does not already hold (its job_id_active), so no cell is culled twice.
"""

from __future__ import annotations

import collections
import time
from typing import TYPE_CHECKING

from core.contract.job import JobRequest
from core.contract.vocabulary import CommandResult, State
from host.alarms import host_alarm
from host.path import plan_job
from host.plc_link import PlcView
from host.verify import TrayLedger
from host.work import Pending, Phase, Work, name_of, results_of

if TYPE_CHECKING:
    from host.line import Line

# refusals the operator's recovery ends (home included: a stall or an e-stop between a reading and START_JOB)
RETRY_LATER = {CommandResult.REFUSED_STATE, CommandResult.REFUSED_BUSY, CommandResult.REFUSED_NO_SUPPLY,
               CommandResult.REFUSED_ALARM, CommandResult.REFUSED_ESTOP, CommandResult.REFUSED_NOT_HOMED}
JOB_RETRY_S = 1.0
CUT = "cut: "  # a job's result when the PLC ended it with cells undone; the next round of the tray finishes them
WORKING_STATES = {State.AUTO_WORKING, State.PAUSED, State.ALARM, State.ESTOP}


class JobRunner:
    def __init__(self, line: Line) -> None:
        self.line = line
        self.work: Work | None = None
        self.handled: collections.deque[int] = collections.deque(maxlen=64)  # captures whose tray was worked
        self.fresh_epoch = 0
        self.trays_done = 0
        self.last_done_tray_id: int | None = None  # the records' number of the tray finished last
        self._release_retry_t = 0.0

    def station(self, view: PlcView) -> None:
        status = view.status
        work = self.work
        if work is not None and work.phase != Phase.DONE:
            self.follow(work, view)
            work = self.work
        if work is None and status.state == State.AUTO_WAIT_JOB and status.station_capture_seq:
            self.arrive(view)

    # ---- a tray arrives ------------------------------------------------------------------------------
    def arrive(self, view: PlcView) -> None:
        line = self.line
        seq = view.status.station_capture_seq
        if view.epoch < self.fresh_epoch:
            return  # a reading older than the last tray's release
        if seq in self.handled:
            # a tray whose work is finished stands at the station waiting for a job: its release was lost
            # (an alarm during AUTO_RELEASE sends the PLC back to IDLE, and auto on brings the tray back)
            if time.monotonic() > self._release_retry_t:
                self._release_retry_t = time.monotonic() + JOB_RETRY_S
                line.round_end.send_empty_job(line.params.config.tray.tray_spec())
            return
        if seq in line.intake.in_flight:
            return  # the picture is still being taken or analysed: the tray waits for it
        line.intake.close_passed(seq)
        pending = line.intake.pending.pop(seq, None)
        if pending is None:
            self.work = self._unseen(seq)
            self.handled.append(seq)
            self.start_round(self.work, view, cells=[])
            return
        self.handled.append(seq)
        line.records.clear_alarms("host", host_alarm("NO_PICTURE").code)  # a tray with its picture: the camera works
        self.work = Work(pending, TrayLedger(pending.decisions))
        self._work_or_hold(self.work, view, self.line.review.at_station(self.work))  # review (issue 13)

    def _work_or_hold(self, work: Work, view: PlcView, action: str) -> None:
        """review (issue 13): the review desk's answer for the tray at the station: work it, hold it, or let it pass."""
        if action != "hold":
            self.start_round(work, view, cells=[] if action == "pass" else sorted(work.ledger.targets))

    def _unseen(self, seq: int) -> Work:
        """A tray with no picture: recorded, let through with an empty job, closed with the reason."""
        line = self.line
        reason = line.intake.failed.pop(seq, "no picture of this tray (taken before the host started?)")
        info = host_alarm("NO_PICTURE")
        line.records.raise_alarm("host", info.code, info.name, info.text.format(capture=seq))
        spec = line.params.config.tray.tray_spec()
        tray_id = line.records.new_tray(spec_name=spec.name, rows=spec.rows, cols=spec.cols, capture_seq=seq,
                                        captured_t_s=time.time(), method="none", path_order="none")
        return Work(Pending(tray_id, seq, spec, []), TrayLedger([]), note=reason, close_reason=reason, close_status="passed")

    # ---- a job round -------------------------------------------------------------------------------------
    def start_round(self, work: Work, view: PlcView, *, cells: list[int], replant_only: frozenset[int] = frozenset()) -> None:
        line = self.line
        config = line.params.config
        spec = work.pending.spec
        work.order = plan_job(config, spec, cells, config.cull.path_order, supply_remaining=view.status.supply_remaining,
                              head_xy=(view.status.x_mm, view.status.y_mm),
                              x_speed_mm_s=view.parameters.get("x_speed_mm_s"),
                              y_speed_mm_s=view.parameters.get("y_speed_mm_s"))
        work.job_id = line.records.next_counter("job_id", modulo=2**32)
        work.job_row = line.records.stage_job(work.pending.tray_id, work.round_no, job_id=work.job_id, cells=work.order,
                                              parameters=view.parameters or None)
        work.phase = Phase.STARTING
        work.recorded = set()
        work.replant_only = frozenset(replant_only)
        self.send_job(work, view)

    def send_job(self, work: Work, view: PlcView) -> None:
        line = self.line
        if view.status.job_id_active == work.job_id:
            self.accepted(work, view)  # the PLC already holds it: never send it twice
            return
        if time.monotonic() < work.next_try_t:
            return
        work.next_try_t = time.monotonic() + JOB_RETRY_S
        spec = work.pending.spec
        job = JobRequest(work.job_id, spec.rows, spec.cols, frozenset(work.order), work.replant_only, tuple(work.order))
        booted = line.recovery.power_ups

        def start(client):
            # the reading this job was decided on may predate a reboot after which another tray came to the station
            # (bench chaos: a retry culled a cell of the next tray): the PLC's count of boots is read again first
            if booted is not None and int(client.read_points(["power_ups"])["power_ups"]) != booted:
                return None
            return client.start_job(job)

        result = line.plc.call("START_JOB", start)
        if result is None:
            work.note = "the PLC rebooted: the job waits for the host to see it"
            return
        if result == CommandResult.ACCEPTED:
            self.accepted(work, line.plc.view or view)
            return
        line.records.update_job(work.job_row, status="refused", result=name_of(result))
        if result in RETRY_LATER:
            work.note = f"the PLC refused the job ({name_of(result)}); retrying"
            return
        info = host_alarm("JOB_REFUSED")
        line.records.raise_alarm("host", info.code, info.name,
                                 info.text.format(tray=work.pending.tray_id, result=name_of(result)))
        self.close_work(work, f"the PLC refused the job: {name_of(result)}")

    def accepted(self, work: Work, view: PlcView) -> None:
        work.phase = Phase.RUNNING
        work.next_try_t = 0.0  # the retry delay is for refusals; the release may follow at once
        work.fresh_epoch = self.line.plc.epoch
        self.line.records.update_job(work.job_row, status="accepted", result="ACCEPTED",
                                     command_seq=view.status.command_ack_seq)
        self.line.on_change()

    def follow(self, work: Work, view: PlcView) -> None:
        status = view.status
        at_station = status.state == State.AUTO_WAIT_JOB and status.station_capture_seq == work.pending.capture_seq
        if work.phase == Phase.HELD:  # review (issue 13): the tray waits at the station for the operator's decision
            self._work_or_hold(work, view, self.line.review.decision(work))
            return
        if work.phase == Phase.INTERRUPTED:
            self._after_cut(work, view, at_station)
            return
        if work.phase == Phase.AWAITING_CHECK:
            if at_station:
                self.line.round_end.after_job(work, view)
            elif status.state.is_auto and status.station_capture_seq != work.pending.capture_seq:
                work.note = "the tray left the work station before its check"
                self.line.round_end.after_job(work, view)
            return
        if work.phase == Phase.STARTING:
            if at_station:
                self.send_job(work, view)
            elif status.job_id_active == work.job_id:
                self.accepted(work, view)
            elif status.station_capture_seq != work.pending.capture_seq:
                self.close_work(work, "the tray left the work station before its job was started")
            return
        if view.epoch < work.fresh_epoch:
            return  # taken before the job was started
        if work.phase == Phase.RELEASING:
            if at_station:
                self.line.round_end.release(work, view)
            else:
                self.finish(work)
            return
        if status.job_id_active == work.job_id:
            if view.cells is not None:
                self.record_cells(work, view)
            if status.state in WORKING_STATES:
                return  # working, paused, or stopped by an alarm: wait (the operator resets, resumes or stops)
        # The PLC no longer holds our job: it finished, was stopped or abandoned (e-stop). No other job can have
        # started since (only this host starts jobs), so its per-cell masks are still ours.
        self.line.round_end.end_round(work, view)

    def record_cells(self, work: Work, view: PlcView) -> None:
        """One operation per cell as the masks report it; its cycle time comes with the round's end."""
        cells = view.cells
        new = sorted(set(cells.done) & set(work.order) - work.recorded)
        for index in new:
            self.line.records.record_operation(
                work.job_row, idx=index, position=work.order.index(index),
                # a replant-only cell (its plug already gone) had no cull: none is recorded, so it never reads as a 2nd cull
                cull_ok=None if index in work.replant_only else index not in cells.cull_failed,
                replant_ok=index not in cells.cull_failed | cells.replant_failed,
                cycle_s=None,
            )
            work.recorded.add(index)
        if new:
            self.line.on_change()

    # ---- a job cut off (issue 14) ------------------------------------------------------------------------
    def interrupt(self, work: Work, view: PlcView, left: list[int]) -> None:
        """The PLC ended the job with cells undone: the tray waits for the recovery, or the operator's choice."""
        status = view.status
        work.phase = Phase.INTERRUPTED
        work.unworked = frozenset(left)
        work.cut_reason = cut_reason(status)
        work.resume_ok = not status.state.is_auto
        work.note = (f"job {work.job_id} cut ({work.cut_reason}) with {len(left)} cell(s) undone: after the recovery"
                     " (reset alarm, home, start) the host finishes them, unless the tray is let pass")
        self.line.records.update_job(work.job_row, status="stopped", result=f"{CUT}{work.cut_reason}"[:200])
        self.line.on_change()

    def _after_cut(self, work: Work, view: PlcView, at_station: bool) -> None:
        status = view.status
        if not status.state.is_auto:
            work.resume_ok = True  # e-stop, alarm, idle, homing: the way back goes through auto on
            return
        if at_station and work.let_pass:
            work.close_status = "interrupted"
            work.close_reason = f"{work.cut_reason}; let pass by the operator with cells {_cells(work.unworked)} undone"
            self.line.round_end.release(work, view)
        elif at_station and work.resume_ok:
            self.resume(work, view)
        elif status.station_capture_seq != work.pending.capture_seq:
            self.close_work(work, f"{work.cut_reason}; the tray left the work station with cells "
                                  f"{_cells(work.unworked)} undone")

    def resume(self, work: Work, view: PlcView) -> None:
        """The rest of a cut job as a new job round (the same pass continued: not a verification retry)."""
        left = sorted(work.unworked)
        self.line.records.note_recovery(
            work.pending.tray_id, f"resumed after {work.cut_reason}: cells {_cells(left)} in round {work.round_no + 1}")
        work.ledger.start_retry(left, resumes=True)
        work.round_no += 1
        work.resumes += 1
        work.unworked = frozenset()
        work.cut_reason = ""
        self.start_round(work, view, cells=left)

    def let_pass(self) -> tuple[bool, str, str]:
        """The operator's 'let pass' for a tray whose job was cut: released with its undone cells, recorded so."""
        work = self.work
        if work is None or work.phase != Phase.INTERRUPTED:
            return False, "NOTHING_TO_PASS", "no tray at the work station has a job cut off"
        work.let_pass = True
        return True, "ACCEPTED", (f"tray {work.pending.tray_id} is let pass with cells {_cells(work.unworked)} undone"
                                  " once the machine is back in auto")

    # ---- closing the tray -------------------------------------------------------------------------------
    def finish(self, work: Work) -> None:
        records = self.line.records
        if work.close_reason:  # review (issue 13): close_status
            records.close_tray(work.pending.tray_id, work.summary(), status=work.close_status, reason=work.close_reason,
                               unworked=work.unworked if work.close_status == "interrupted" else None)
        else:
            records.close_tray(work.pending.tray_id, work.summary())
        self.trays_done += 1
        self.last_done_tray_id = work.pending.tray_id
        self._put_down(work)

    def close_work(self, work: Work, reason: str) -> None:
        """Give up the tray in hand: `interrupted` with its undone cells if a job of it ran, else `closed`."""
        records = self.line.records
        ran = work.phase in (Phase.RUNNING, Phase.INTERRUPTED) or work.round_no > 0
        if work.job_row is not None and work.phase not in (Phase.DONE, Phase.INTERRUPTED):
            records.update_job(work.job_row, status="abandoned", result=reason[:200])
        if work.phase != Phase.INTERRUPTED:
            results = results_of(records.operations(work.pending.tray_id), work.round_no)
            work.ledger.record_job(results)
            work.unworked = frozenset(set(work.order) - results.done)
        if ran:
            records.close_tray(work.pending.tray_id, work.summary(), status="interrupted", reason=reason,
                               unworked=work.unworked)
        else:
            records.close_tray(work.pending.tray_id, work.summary(), status="passed", reason=reason)  # never worked
        self._put_down(work)

    def _put_down(self, work: Work) -> None:
        work.phase = Phase.DONE
        self.work = None
        self.fresh_epoch = self.line.plc.epoch
        self.line.on_change()


def cut_reason(status) -> str:
    """What cut a job, in the operator's words, from the PLC's state when the host saw it end."""
    if status.state == State.ESTOP:
        return "e-stop"
    if status.state == State.ALARM:
        return f"alarm {status.alarm_name or status.alarm_code}"
    if status.state == State.AUTO_WAIT_JOB:
        return "stopped by the operator"
    return f"the PLC dropped the job (state {name_of(status.state)})"


def _cells(cells) -> str:
    return ", ".join(str(i) for i in sorted(cells)) or "none"
