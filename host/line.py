"""The host's work on the line: picture each tray, decide, hand the job to the PLC, follow it, verify.

The PLC's state is the truth the line follows; the line itself only remembers what it sent
and what it saw, and writes each of those to the records before acting on it (recovery.py
reads them back after a restart). This module ties the parts together and serves the views;
each part has its own module:

  intake (intake.py)          capture_seq changes (sensor 1) -> grab that capture's frame, classify every
                              cell in one pass, apply the cull policy, record tray + round 0
  job runner (job_runner.py)  the tray stops at the station (AUTO_WAIT_JOB, station seq) -> plan the order,
                              stage the job (records), hand it over, START_JOB; AUTO_WORKING -> record each
                              cell as the PLC's masks report it
  round end (round_end.py)    job done -> the PLC's job time and cycle times of its cells (its own clock,
                              read once), re-image at the work station, re-classify, retry the cells still
                              unqualified (up to cull.verify_rounds), then release the tray and close its record
  supervision (supervision.py) the PLC's alarms mirrored, the working parameters applied, watchdog reset
  recovery (recovery.py)      a new connection or a host restart: follow, resend or close what was in hand
  review (review_hold.py,     a tray whose classes need a person is held at the station (or let pass); the
    models.py)                operator's corrections decide its job; a model switch applies between captures
"""

from __future__ import annotations

import threading
from collections.abc import Callable

from core.errors import UserError
from host.analysis import Analyser
from host.camera import CameraLink
from host.images import ImageStore
from host.intake import Intake
from host.job_runner import JobRunner
from host.models import ModelShelf
from host.parameters import Parameters
from host.plc_link import PlcLink, PlcView
from host.records import Records
from host.recovery import Recovery
from host.review_hold import ReviewDesk
from host.round_end import RoundEnd
from host.supervision import PlcSupervisor
from host.work import Phase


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
        self.lock = threading.RLock()
        self.stopping = threading.Event()
        self.review = ReviewDesk(records, params)  # review (issue 13): trays held for a person, corrections
        self.models = ModelShelf(records, analyser, params.config.host.models_dir)  # review (issue 13)
        self.intake = Intake(self)
        self.jobs = JobRunner(self)
        self.round_end = RoundEnd(self)
        self.supervisor = PlcSupervisor(self)
        self.recovery = Recovery(self)
        self._threads: list[threading.Thread] = []
        self.recovery.restore()

    # --- lifetime -----------------------------------------------------------------------
    def start(self) -> None:
        self.stopping.clear()
        for name, target in (("host-line", self._run), ("host-capture", lambda: self.intake.run(self.stopping))):
            thread = threading.Thread(target=target, name=name, daemon=True)
            thread.start()
            self._threads.append(thread)

    def stop(self) -> None:
        self.stopping.set()
        self.intake.wake()
        for thread in self._threads:
            thread.join(10)
        self._threads.clear()

    def _run(self) -> None:
        seen = 0
        while not self.stopping.is_set():
            seen = self.plc.wait_reading(seen, 0.5)
            view = self.plc.view
            if view is None or not self.plc.health.ok:
                continue
            try:
                self.step(view)
            except UserError as exc:
                # a bus or camera failure mid-step: the link thread reconnects; the next reading resumes
                self.note(f"{type(exc).__name__}: {exc}")

    # --- one reading ------------------------------------------------------------------------
    def step(self, view: PlcView) -> None:
        with self.lock:
            self.recovery.on_reading(view)
            self.supervisor.mirror_alarm(view)
            self.supervisor.apply_parameters(view)
            self.intake.queue_captures(view)
            self.jobs.station(view)

    def note(self, text: str) -> None:
        if self.jobs.work is not None:
            self.jobs.work.note = text

    # --- for the service ----------------------------------------------------------------------
    @property
    def trays_done(self) -> int:
        return self.jobs.trays_done

    @property
    def last_done_tray_id(self) -> int | None:
        return self.jobs.last_done_tray_id

    @property
    def latest(self) -> dict | None:
        """The latest analysis (capture or verify) for the dashboard."""
        return self.intake.latest

    def parameters_changed(self) -> None:
        self.supervisor.parameters_changed()

    def start_now(self) -> tuple[bool, str, str]:
        """The operator's 'start': retry at once a job the PLC refused (e.g. after the supply was replaced)."""
        with self.lock:
            work = self.jobs.work
            if work is not None and work.phase == Phase.STARTING:
                work.next_try_t = 0.0
                return True, "ACCEPTED", f"the job for tray {work.pending.tray_id} is sent again"
            if work is not None and work.phase == Phase.INTERRUPTED:
                work.resume_ok = True
                return True, "ACCEPTED", f"the cells left of tray {work.pending.tray_id} are worked as a new job"
        return (False, "NOTHING_TO_START",
                "the host starts each tray's job by itself when the tray reaches the work station; none is waiting")

    def let_pass(self) -> tuple[bool, str, str]:
        """The operator lets a tray whose job was cut go with its cells undone (recorded `interrupted`)."""
        with self.lock:
            return self.jobs.let_pass()

    def tray_in_hand(self) -> dict | None:
        with self.lock:
            work = self.jobs.work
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
                "phase": work.phase.value,
                "order": list(work.order),
                "cull": sorted(work.ledger.targets),
                "flagged": sorted(work.ledger.flagged),
                "recorded": sorted(work.recorded),
                "unworked": sorted(work.unworked),
                "note": work.note,
            }

    def queued(self) -> list[dict]:
        with self.lock:
            return [{"tray_id": p.tray_id, "capture_seq": p.capture_seq, "cull": len([d for d in p.decisions if d.cull])}
                    for p in self.intake.pending.values()]
