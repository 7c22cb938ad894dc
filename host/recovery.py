"""Recovery: what the line does when it (re)connects to a PLC, and when the host itself starts again.

The line remembers only what it sent and what it saw, written to the records before acting on
it. So a host started again in the middle of a job (or after the PLC restarted) reads its open
trays from the records, reads the PLC, and either follows the job it finds there, sends the one
it had staged but never got acknowledged, or closes the tray with the reason. Owns the number
of the connection the line last saw; may close trays, restore the intake's pending trays and
the job runner's tray in hand.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from core.contract.vocabulary import State
from core.tray import parse_tray_spec
from host.alarms import host_alarm
from host.job_runner import CUT
from host.plc_link import PlcView
from host.policy import CellDecision
from host.verify import TrayLedger
from host.work import Pending, Phase, Work, captures_after, name_of, results_of

if TYPE_CHECKING:
    from host.line import Line

PLC_TIME_WRAP = 1 << 32  # plc_time_ms is a u32 of milliseconds since the PLC's power-up
MISSED_CAPTURES_MAX = 64  # captures a restarted host fetches at most; more apart, the numbers are another PLC's
_FOLLOWED = ("accepted", "done", "stopped", "abandoned", "refused")  # a job in these states was once sent: follow it


class Recovery:
    def __init__(self, line: Line) -> None:
        self.line = line
        self.connection = 0
        self._plc_time_ms: int | None = None
        self._power_ups: int | None = None

    @property
    def power_ups(self) -> int | None:
        """The PLC's count of boots as last read (None before the first reading)."""
        return self._power_ups

    def on_reading(self, view: PlcView) -> None:
        # on the same connection or a new one: by the first reading after a reconnection the operator may have homed
        # the rebooted PLC already (its state then tells nothing); its count of power-ups (retained) still does, and
        # a PLC without that point (contract < 5) is told by its time since power-up going back
        status = view.status
        rebooted = ((self._power_ups is not None and status.power_ups != self._power_ups) or self._went_back(status.plc_time_ms)
                    or self._captures_went_back(status.capture_seq))
        self._plc_time_ms, self._power_ups = status.plc_time_ms, status.power_ups
        if view.connection != self.connection or rebooted:
            self._on_connection(view, rebooted=rebooted)

    def _went_back(self, plc_time_ms: int) -> bool:
        """The PLC's time since power-up went back: it rebooted, whether the link broke or not (a short power dip the
        bus client's retries and reconnects rode through). Not proof of the contrary: at a fast emulator speed
        factor the rebooted PLC's time may pass the last one read before the host reads again."""
        last = self._plc_time_ms
        return last is not None and (plc_time_ms - last) % PLC_TIME_WRAP > PLC_TIME_WRAP // 2

    def _captures_went_back(self, capture_seq: int) -> bool:
        """The PLC's capture counter went back: a PLC without retained memory (another one, or an emulator process
        started again on the same port, whose boot count is 1 again and whose clock may already have passed the last
        time read) numbers its captures afresh. The counter only ever counts up, so this is a reboot."""
        last = self.line.intake.last_capture
        return last is not None and captures_after(capture_seq, last) > 0x8000

    def _on_connection(self, view: PlcView, *, rebooted: bool = False) -> None:
        line = self.line
        status = view.status
        first = self.connection == 0
        self.connection = view.connection
        last_capture = line.intake.last_capture
        # a PLC that numbers its captures afresh (another PLC, or one without retained memory) is told by the jump
        renumbered = last_capture is not None and not captures_after(status.capture_seq, last_capture) <= MISSED_CAPTURES_MAX
        restarted = rebooted or renumbered or status.state in (State.BOOT, State.HOMING)
        # a host starting against a PLC that booted since anyone commanded it (BOOT, handshake at 0): what the records
        # had open on the belt or at the station was lost with the PLC's memory, whether this host saw it or not
        booted_unseen = first and status.state == State.BOOT and status.command_ack_seq == 0
        if (restarted and not first) or booted_unseen:
            reason = f"the PLC restarted (state {name_of(status.state)}) while the tray was in hand; its job was lost"
            self._close_everything(reason, view)
        if renumbered or (first and status.state == State.BOOT and last_capture is None):
            line.jobs.handled.clear()  # a fresh PLC numbers its captures from 1 again
        if renumbered or last_capture is None:
            # captures before this connection were never ours to take; a PLC that kept its capture counter through a
            # restart (retained memory, docs/plc.md) still numbers as the camera does: what was missed is fetched
            line.intake.last_capture = status.capture_seq

    def _close_everything(self, reason: str, view: PlcView) -> None:
        line = self.line
        work = line.jobs.work
        if work is not None:
            info = host_alarm("PLC_RESTARTED")
            line.records.raise_alarm("host", info.code, info.name,
                                     info.text.format(state=name_of(view.status.state), tray=work.pending.tray_id))
            if view.status.state.is_auto:  # homed and started again before this host read it: the restart is over
                line.records.clear_alarms("host", info.code)
            line.jobs.close_work(work, reason)
        line.intake.lose_all(view.status.capture_seq)

    # ---- the host starts again ----------------------------------------------------------------------
    def restore(self) -> None:
        """Open trays from the records: pictured ones wait for the station; one with a job is followed."""
        line = self.line
        records, jobs = line.records, line.jobs
        recent = records.recent_trays(jobs.handled.maxlen)
        for tray in reversed(recent):
            if tray.status != "open" and tray.capture_seq:
                jobs.handled.append(tray.capture_seq)
        if recent and recent[0].capture_seq and line.camera.per_capture:
            # the camera keeps its captures by number: those taken while this host was down are fetched, from the
            # last one recorded on (unless the PLC turns out to have restarted: its numbers begin again)
            line.intake.last_capture = recent[0].capture_seq
        for tray in records.open_trays():
            spec = parse_tray_spec(f"{tray.rows}x{tray.cols}").replace(name=tray.spec)
            decisions = [CellDecision(c.idx, c.action, bool(c.unsure), c.reason) for c in records.cells(tray.id, 0)]
            pending = Pending(tray.id, tray.capture_seq or 0, spec, decisions)
            if not records.jobs(tray.id):
                line.intake.pending[pending.capture_seq] = pending
            elif jobs.work is not None:
                line.intake.close(pending, "another tray was in hand when the host stopped")
            else:
                jobs.work = self._restored_work(pending)
                jobs.handled.append(pending.capture_seq)
                # a tray with a job in hand means the line was in auto when this host stopped: a watchdog alarm it
                # finds on coming back is reset and auto restored, as if this host had seen the PLC working
                line.supervisor.run_state = State.AUTO_WORKING

    def _restored_work(self, pending: Pending) -> Work:
        """The tray in hand as its rounds left it in the records: the ledger replayed, the last job followed."""
        records = self.line.records
        tray_id = pending.tray_id
        jobs = records.jobs(tray_id)
        work = Work(pending, TrayLedger(pending.decisions))
        operations = records.operations(tray_id)
        for job in jobs[:-1]:
            following = list(jobs[job.round + 1].cells)
            work.ledger.record_job(results_of(operations, job.round))
            stored = {c.idx: c.outcome for c in records.cells(tray_id, job.round) if c.outcome}
            work.ledger.restore(stored, following)
            resumes = job.status == "stopped" and (job.result or "").startswith(CUT)  # the rest of a cut job
            work.ledger.start_retry(following, resumes=resumes)
            work.resumes += resumes
        last = jobs[-1]
        work.round_no, work.job_row, work.job_id, work.order = last.round, last.id, last.job_id, list(last.cells)
        work.recorded = set(results_of(operations, last.round).done)
        work.phase = Phase.RUNNING if last.status in _FOLLOWED else Phase.STARTING
        return work
