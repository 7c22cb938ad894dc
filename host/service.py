"""HostService: the dashboard's only way into the host (web imports host, never the reverse).

Everything it returns is JSON-able (dicts, lists, numbers, strings, None). It composes the
host's parts: the records, the PLC link (heartbeat and status at >= 10 Hz), the cameras, the
classifier and the line that runs the trays. A publisher thread turns every PLC reading and
every change of the line into a new `snapshot()` and bumps `version` when anything in it
changed, so `changes()` can feed Server-Sent Events without polling.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from typing import Any

from classifier.photo_spec import picture_spec
from core.config import MachineConfig
from core.contract.vocabulary import ALARM_BY_CODE, State
from core.errors import UserError
from host.alarms import HOST_ALARMS
from host.analysis import Analyser, analysis_dict
from host.camera import CameraLink
from host.images import ImageStore
from host.line import Line
from host.operator_commands import CommandReply, OperatorCommands
from host.parameters import Parameters
from host.plc_link import PlcLink
from host.records import Records
from host.review_service import ReviewService
from host.snapshot_publisher import SnapshotPublisher
from host.work import name_of

HISTORY_KEYS = ("Q1_pct", "Q2_pct", "Q_pct", "Q_verified_pct", "H_pct", "M_pct", "cycle_s_mean", "tray_s",
                "failed_cells", "culled", "replanted")


class HostService:
    def __init__(self, config: MachineConfig, *, plc_url: str, camera_source: str | None = None,
                 model_path: str | None = None, db_path: str | None = None, verify_camera_source: str | None = None,
                 image_dir: str | None = None, on_round=None):
        from core.typedconfig import build

        # what the service was started with is what the operator sees as configured (and may change)
        self.camera_source = camera_source or config.camera.source
        self.verify_camera_source = config.host.verify_camera if verify_camera_source is None else verify_camera_source
        self.base_config = build(MachineConfig, {"camera": {"source": self.camera_source},
                                                 "host": {"verify_camera": self.verify_camera_source}}, base=config)
        self.plc_url = plc_url
        self.model_path = model_path
        self.db_path = db_path or config.host.db_path
        self.image_dir = image_dir or config.host.image_dir
        self._on_round = on_round
        self.publisher = SnapshotPublisher(self._build_snapshot)
        self.started_t_s: float | None = None
        self.records: Records | None = None
        self.camera: CameraLink | None = None
        self.verify_camera: CameraLink | None = None
        self.plc: PlcLink | None = None
        self.line: Line | None = None
        self.review: ReviewService | None = None  # review (issue 13): reviews, corrections, model switching

    # --- lifetime ---------------------------------------------------------------------------
    def start(self) -> HostService:
        from host.bus import parse_url

        parse_url(self.plc_url)  # a URL no transport speaks is the user's to fix now, not a link that never comes up
        self.records = Records(self.db_path)
        self.params = Parameters(self.base_config, self.records)
        config = self.params.config
        self.analyser = Analyser(config.classifier, model_path=self.model_path, roi=config.camera.roi)
        self.images = ImageStore(self.image_dir)
        self.camera = CameraLink(self.camera_source, timeout_s=config.camera.timeout_s,
                                 reconnect_max_s=config.host.reconnect_max_s, lens=config.camera.lens)
        self.verify_camera = (
            CameraLink(self.verify_camera_source, name="verify_camera", timeout_s=config.camera.timeout_s,
                       reconnect_max_s=config.host.reconnect_max_s)
            if self.verify_camera_source else None
        )
        self.plc = PlcLink(self.plc_url, self.records, status_rate_hz=config.bus.status_rate_hz,
                           reconnect_max_s=config.host.reconnect_max_s)
        self.line = Line(params=self.params, records=self.records, plc=self.plc, camera=self.camera,
                         verify_camera=self.verify_camera, analyser=self.analyser, images=self.images,
                         on_round=self._on_round, on_change=self._poke)
        self.commands = OperatorCommands(self.plc, self.line, self.records)
        self.review = ReviewService(self.line, self.params, self._poke)  # review (issue 13)
        self.started_t_s = time.time()
        self.plc.start()
        self.line.start()
        self.publisher.start()
        return self

    def stop(self) -> None:
        self.publisher.stop()
        for part in (self.line, self.plc):  # None where start() failed before making them
            if part is not None:
                part.stop()
        for camera in (self.camera, self.verify_camera):
            if camera is not None:
                camera.close()
        if self.records is not None:
            self.records.close()

    def __enter__(self) -> HostService:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # --- live state -------------------------------------------------------------------------
    def snapshot(self) -> dict:
        return self.publisher.snapshot()

    def changes(self, since_version: int, timeout_s: float = 15.0) -> tuple[int, dict]:
        """Blocks until the snapshot's version passes since_version (or timeout_s); returns (version, snapshot)."""
        return self.publisher.changes(since_version, timeout_s)

    def _poke(self) -> None:
        self.publisher.poke()

    def _build_snapshot(self) -> dict:
        view = self.plc.view
        return {
            "t_s": time.time(),
            "machine": _machine(view) if view is not None else None,
            "links": {
                "plc": self.plc.health.to_dict() | {"reads_per_s": round(self.plc.reads_per_s, 1)},
                "camera": self.camera.health.to_dict(),
                "verify_camera": self.verify_camera.health.to_dict() if self.verify_camera else None,
            },
            "tray": self.line.tray_in_hand(),
            "queued": self.line.queued(),
            "latest_analysis": _analysis_brief(self.line.latest),
            "parameters": {"desired": self.params.desired(),
                           "applied": self.params.applied(view.parameters if view else None),
                           "pending": self.params.pending(view.parameters if view else None)},
            "alarms": self.alarms(active_only=True),
            "totals": self.records.statistics(start_t_s=self.started_t_s)["totals"],
            "trays_done": self.line.trays_done,
            "classifier": {"method": self.analyser.method, "note": self.analyser.note},
            "review": self.review.state(),  # review (issue 13)
            "features": {"verification_rounds": self.params.config.cull.verify_rounds,
                         "verify_camera": self.verify_camera is not None},
        }

    # --- commands ---------------------------------------------------------------------------
    def command(self, name: str, args: Mapping | None = None, *, user: str) -> CommandReply:
        """An operator's command by its dashboard name (host/operator_commands.py), recorded with the user."""
        reply = self.commands.run(name, args, user=user)
        self._poke()
        return reply

    # --- parameters -------------------------------------------------------------------------
    def parameters(self) -> dict:
        view = self.plc.view
        return {"desired": self.params.desired(), "applied": self.params.applied(view.parameters if view else None),
                "pending": self.params.pending(view.parameters if view else None), "schema": self.params.schema()}

    def set_parameters(self, changes: Mapping[str, Any], *, user: str) -> dict:
        changed = self.params.set(changes, user=user)
        self.line.parameters_changed()
        self._poke()
        return {key: {"old": old, "new": new} for key, (old, new) in changed.items()}

    # --- pictures ---------------------------------------------------------------------------
    def latest_analysis(self) -> dict | None:
        return self.line.latest

    def image_jpeg(self, image_id: str) -> bytes:
        return self.images.jpeg(image_id)

    def classify_image(self, image_bytes: bytes, *, tray_spec: str | None = None, roi: str | None = None,
                       method: str | None = None) -> dict:
        """The 'algorithm test': classify an uploaded photograph (nothing is recorded, nothing is sent)."""
        from classifier.images import decode_image

        image = decode_image(image_bytes, "uploaded image")
        return self._classify_test(image, "uploaded image", tray_spec, roi, method)

    def grab_and_classify(self, *, tray_spec: str | None = None, roi: str | None = None) -> dict:
        """The 'picture test': a frame from the camera now, classified (nothing recorded, nothing sent)."""
        view = self.plc.view
        frame = self.camera.grab(view.status.capture_seq if view else None)
        return self._classify_test(frame.image_bgr, frame.source, tray_spec, roi, None)

    def _classify_test(self, image, source: str, tray_spec, roi, method) -> dict:
        config = self.params.config
        roi = roi or self.analyser.roi  # the analyser's region, which the spec's aspect must be taken from too
        spec = picture_spec(tray_spec or None, config.tray, roi, image_shape=image.shape)
        classified = self.analyser.classify(image, spec, config.cull, source=source, roi=roi, method=method)
        image_id = self.images.keep_test(classified.analysis.rectified)
        return analysis_dict(classified, image_id=image_id, t_s=time.time())

    # --- records ----------------------------------------------------------------------------
    def statistics(self, start_t_s: float | None = None, end_t_s: float | None = None) -> dict:
        return self.records.statistics(start_t_s, end_t_s)

    def history(self, start_t_s: float | None = None, end_t_s: float | None = None,
                keys: tuple[str, ...] = HISTORY_KEYS) -> dict:
        unknown = [k for k in keys if k not in HISTORY_KEYS]
        if unknown:
            raise UserError(f"unknown history key {unknown[0]!r}; keys: {', '.join(HISTORY_KEYS)}")
        rows = self.records.tray_rows(start_t_s, end_t_s)
        out = {"tray_id": [r["tray_id"] for r in rows], "t_s": [r["captured_t_s"] for r in rows]}
        for key in keys:
            out[key] = [r[key] for r in rows]
        return out

    def record_survival(self, tray_id: int, alive: int, *, user: str) -> dict:
        self.records.record_survival(tray_id, alive, user=user)
        self._poke()
        return next(r for r in self.records.tray_rows() if r["tray_id"] == tray_id)

    def record_breakage(self, tray_id: int, mass_before_g: float, mass_after_g: float, *, user: str) -> dict:
        """The replanted plugs of a finished tray weighed before and after (the paper's H, which the machine cannot
        measure itself); answers the tray's row with H_pct filled in."""
        row = next((r for r in self.records.tray_rows() if r["tray_id"] == tray_id), None)
        if row is None:
            raise UserError(f"no tray {tray_id} in the records")
        if row["status"] != "done":
            raise UserError(f"tray {tray_id} is {row['status']}, not finished: only a finished tray's replanted plugs "
                            "are weighed for H")
        if mass_after_g > mass_before_g:
            raise UserError(f"mass_after_g ({mass_after_g:g} g) is more than mass_before_g ({mass_before_g:g} g): "
                            "the plugs cannot gain substrate in handling; weigh them again")
        self.records.record_breakage(tray_id, mass_before_g, mass_after_g, user=user)
        self._poke()
        return next(r for r in self.records.tray_rows() if r["tray_id"] == tray_id)

    def export_csv(self, start_t_s: float | None = None, end_t_s: float | None = None) -> str:
        return self.records.export_csv(start_t_s, end_t_s)

    def alarms(self, active_only: bool = False) -> list[dict]:
        out = []
        for row in self.records.alarms(active_only):
            info = ALARM_BY_CODE.get(row["code"]) if row["source"] == "plc" else _HOST_ALARMS.get(row["code"])
            out.append(row | {"clear": info.clear if info else "", "active": row["cleared_t_s"] is None})
        return out

    def acknowledge_alarm(self, alarm_id: int, *, user: str) -> dict:
        row = self.records.acknowledge_alarm(int(alarm_id), user=user)
        self._poke()
        return row

    def predict_pick(self, x_speed_mm_s: float, z_speed_mm_s: float, depth_mm: float, moisture_pct: float) -> dict:
        from core.pick_model import predicted_success_pct

        values = {"x_speed_mm_s": x_speed_mm_s, "z_speed_mm_s": z_speed_mm_s, "depth_mm": depth_mm,
                  "moisture_pct": moisture_pct}
        for key, value in values.items():
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise UserError(f"{key} must be a finite number, got {value!r}")
        prediction = predicted_success_pct(**{k: float(v) for k, v in values.items()})
        return {"success_pct": round(prediction.success_pct, 2), "clamped": list(prediction.clamped), "inputs": values}


_HOST_ALARMS = {a.code: a for a in HOST_ALARMS}


def _machine(view) -> dict:
    status = view.status
    alarm = ALARM_BY_CODE.get(status.alarm_code)
    cells = view.cells
    return {
        "state": name_of(status.state),
        "auto": isinstance(status.state, State) and status.state.is_auto,
        # the bus has no homed flag: BOOT and HOMING are unhomed, and so is an alarm that lost the position
        "homed": status.state not in (State.BOOT, State.HOMING, State.ESTOP) and (alarm is None or alarm.position_trusted),
        "alarm": {"code": status.alarm_code, "name": alarm.name if alarm else f"UNKNOWN_{status.alarm_code}",
                  "text": alarm.text if alarm else "", "clear": alarm.clear if alarm else ""},
        "x_mm": round(status.x_mm, 2), "y_mm": round(status.y_mm, 2), "z_mm": round(status.z_mm, 2),
        "job_id_active": status.job_id_active,
        "cells_done": status.cells_done,
        "culled_ok": status.culled_ok, "cull_failed": status.cull_failed,
        "replanted_ok": status.replanted_ok, "replant_failed": status.replant_failed,
        "supply_remaining": status.supply_remaining,
        "capture_seq": status.capture_seq, "station_capture_seq": status.station_capture_seq,
        "command_ack_seq": status.command_ack_seq,
        "command_result": name_of(status.command_result),
        "cells": {
            "done": sorted(cells.done), "cull_failed": sorted(cells.cull_failed),
            "replant_failed": sorted(cells.replant_failed),
        } if cells is not None else None,
        "inputs": dict(view.inputs),
        "estop_coil": view.estop_coil,
        "read_t_s": view.t_s,
    }


def _analysis_brief(latest: dict | None) -> dict | None:
    if latest is None:
        return None
    return {k: latest[k] for k in ("image_id", "tray_id", "capture_seq", "round", "t_s", "counts", "cull", "flagged",
                                   "method")}
