"""The line's intake: capture -> analysis -> decision, for every tray that passes the camera.

Owns the trays pictured and not yet at the work station (Pending, by capture number), the
captures still being taken or analysed, why a capture failed, and the latest analysis for the
dashboard. May use the camera, the classifier, the image store and the records (a new tray and
its round 0); never the PLC (it only reads capture numbers from the readings it is handed).
"""

from __future__ import annotations

import queue
import threading
from collections import Counter
from typing import TYPE_CHECKING

from classifier.sources import Frame
from core.errors import UserError
from host.alarms import host_alarm
from host.analysis import analysis_dict, cell_records
from host.camera import CameraLink
from host.plc_link import PlcView
from host.work import Pending, captures_after, unworked_summary

if TYPE_CHECKING:
    from host.line import Line

LOST_AT_RESTART = "the PLC restarted before the tray reached the work station (its tracking of the belt was lost)"
LOST_AT_CONVEYOR_RESET = ("a conveyor alarm was reset before the tray reached the work station: the conveyor re-synced "
                          "and ran the trays on the belt out unworked")
GRAB_ATTEMPTS = 4  # a triggered capture is asked for again (with the camera's backoff) before the tray goes unseen


class Intake:
    def __init__(self, line: Line) -> None:
        self.line = line
        self.pending: dict[int, Pending] = {}
        self.failed: dict[int, str] = {}  # capture -> why it has no picture
        # captures queued or being analysed, counted: a PLC without retained memory gives a number again while the
        # capture of the old numbering is still being analysed (Counter: `seq in in_flight` while any is)
        self.in_flight: Counter[int] = Counter()
        self.latest: dict | None = None  # latest analysis dict for the dashboard
        self.last_capture: int | None = None
        self.lost_upto: int | None = None  # captures up to this one were on the belt when the PLC lost its tracking
        self.lost_reason = LOST_AT_RESTART
        # how many times the PLC lost its tracking: a capture queued or being analysed across a loss is of the trays
        # lost with it, whatever its number (a PLC without retained memory numbers its captures from 1 again)
        self.losses = 0
        self._captures: queue.Queue[tuple[int, int] | None] = queue.Queue()

    # ---- from the readings ------------------------------------------------------------------------
    def queue_captures(self, view: PlcView) -> None:
        seq = view.status.capture_seq
        if self.last_capture is None:
            self.last_capture = seq
        while self.last_capture != seq:
            self.last_capture = (self.last_capture + 1) & 0xFFFF
            if self.last_capture:
                self.in_flight[self.last_capture] += 1
                self._captures.put((self.last_capture, self.losses))

    # ---- the capture thread -----------------------------------------------------------------------
    def run(self, stop: threading.Event) -> None:
        while not stop.is_set():
            item = self._captures.get()
            if item is None:
                return
            seq, losses = item
            try:
                self.capture(seq, losses)
            finally:
                self.in_flight[seq] -= 1
                if self.in_flight[seq] <= 0:
                    del self.in_flight[seq]
                self.line.on_change()

    def wake(self) -> None:
        """Let the capture thread see the stop."""
        self._captures.put(None)

    def capture(self, capture_seq: int, losses: int) -> None:
        """Picture, analyse and record one capture; `losses`: the count of tracking losses when it was queued."""
        line = self.line
        config = line.params.config
        spec = config.tray.tray_spec()
        line.camera.retarget(config.camera.source, config.camera.lens)
        line.models.apply_pending()  # review (issue 13): a model switch takes effect between trays
        try:
            frame = grab(line.camera, capture_seq, line.stopping)
        except UserError as exc:
            info = host_alarm("CAMERA_LOST")
            line.records.raise_alarm("host", info.code, info.name, info.text.format(source=line.camera.text, error=exc))
            if losses == self.losses:  # else a tray lost with the PLC's tracking (and its number maybe given again)
                self.failed[capture_seq] = f"no picture: {exc}"
            return
        line.records.clear_alarms("host", host_alarm("CAMERA_LOST").code)
        try:
            classified = line.analyser.classify(frame.image_bgr, spec, config.cull, source=frame.source,
                                                roi=config.camera.roi)
        except UserError as exc:
            info = host_alarm("ANALYSIS_FAILED")
            line.records.raise_alarm("host", info.code, info.name, info.text.format(capture=capture_seq, error=exc))
            if losses == self.losses:
                self.failed[capture_seq] = f"picture not analysed: {exc}"
            return
        tray_id = line.records.new_tray(
            spec_name=spec.name, rows=spec.rows, cols=spec.cols, capture_seq=capture_seq, captured_t_s=frame.t_s,
            method=classified.analysis.method, path_order=config.cull.path_order,
            moisture_pct=config.pick.substrate_moisture_pct,
        )
        raw_id, raw_path = line.images.save(frame.image_bgr, f"t{tray_id:06d}-r0-capture", t_s=frame.t_s)
        view_id, view_path = line.images.save(classified.analysis.rectified, f"t{tray_id:06d}-r0-rectified", t_s=frame.t_s)
        line.records.record_round(tray_id, 0, cell_records(classified), image_path=str(raw_path), purpose="capture",
                                  t_s=frame.t_s)
        pending = Pending(tray_id, capture_seq, spec, classified.decisions, classified)
        numbered_before = self.lost_upto is not None and captures_after(self.lost_upto, capture_seq) < 0x8000
        if losses != self.losses or numbered_before:
            # pictured before the PLC restarted, analysed after: the PLC's tracking of it is gone with the restart
            self.close(pending, self.lost_reason)
            if numbered_before:  # a PLC that kept its numbering: that capture may still reach the station, let through
                line.jobs.handled.append(capture_seq)
            return
        with line.lock:
            self.pending[capture_seq] = pending
            self.latest = analysis_dict(classified, image_id=view_id, raw_image_id=raw_id, capture_seq=capture_seq,
                                        tray_id=tray_id, t_s=frame.t_s)
        line.review.record(tray_id, classified, self.latest, view_path)  # review (issue 13): verdict, view, alarm
        line.models.record_tray(tray_id)  # review (issue 13): which model classified the tray
        line.on_change()

    # ---- handing trays over -----------------------------------------------------------------------
    def close_passed(self, seq: int) -> None:
        """Trays pictured before the one now at the station never reached it (lifted off the belt, say)."""
        for other in [s for s in self.pending if 0 < captures_after(seq, s) < 0x8000]:
            self.close(self.pending.pop(other), f"never reached the work station (capture {seq} came first)",
                       status="lost track")

    def close(self, pending: Pending, reason: str, *, status: str = "lost track") -> None:
        """A pictured tray the host will not work: by default its fate is unknown (`lost track`), with the reason."""
        self.line.records.close_tray(pending.tray_id, unworked_summary(pending), status=status, reason=reason)

    def lose_all(self, capture_seq: int, reason: str = LOST_AT_RESTART) -> None:
        """The PLC's tracking of the belt was lost at `capture_seq` (a restart, or a conveyor alarm's reset, after which
        the conveyor runs the trays on the belt out unworked): the trays pictured up to it, on the belt or still being
        analysed, are ones whose fate the host no longer knows: `lost track`, with the reason. Their captures count
        as handled: one that still reaches the station is let through, never recorded twice."""
        self.lost_upto = capture_seq
        self.lost_reason = reason
        self.losses += 1
        for pending in list(self.pending.values()):
            self.close(pending, reason)
            self.line.jobs.handled.append(pending.capture_seq)
        self.pending.clear()


def grab(camera: CameraLink, capture_seq: int, stop: threading.Event) -> Frame:
    """A frame of this capture. A camera that holds its triggered frames (a {capture_seq} source) is asked again
    after a failure - the tray waits at the station for its picture - a live one is not: later it shows another scene."""
    for _ in range((GRAB_ATTEMPTS if camera.per_capture else 1) - 1):
        try:
            return camera.grab(capture_seq)
        except UserError:
            if stop.is_set():
                raise
    return camera.grab(capture_seq)
