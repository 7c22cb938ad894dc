"""The JSON API under /api that the page itself uses (documented in docs/api.md).

Reads are GETs and change nothing; every action is a POST with a JSON body (a multipart
form for the picture upload), command-style like OctoPrint's: `POST /api/command
{"command": "home"}`. Answers are JSON with `ok`, and `error` saying what was wrong when not.
"""

from __future__ import annotations

import math
import time

from flask import Blueprint, Response, request, session, stream_with_context

from core.errors import UserError
from web import access
from web.app import dashboard
from web.controls import controls, state_text
from web.events import stream
from web.layout import machine_layout

api = Blueprint("api", __name__)


class BadRequest(UserError):
    """A request body or query that is not what the endpoint takes."""


# --- session ---------------------------------------------------------------------------------
@api.get("/session")
@access.public
def session_info():
    role = access.current_role()
    return {
        "ok": True,
        "authenticated": role is not None,
        "role": role,
        "user": access.user_name() if role else None,
        "expires_t_s": session.get("expires_t_s") if role else None,
        "csrf_token": access.csrf_token(),
        "token_login": dashboard().passwords.token is not None,
    }


# --- live state ------------------------------------------------------------------------------
def decorated(snapshot: dict) -> dict:
    """The host's snapshot plus what the page derives from it: button states and the state in words."""
    plc_ok = bool(((snapshot.get("links") or {}).get("plc") or {}).get("ok"))
    # the last state read says nothing once the controller stops answering (issue 14: no green "running" while offline)
    state = (snapshot.get("machine") or {}).get("state") if plc_ok else None
    return dict(snapshot, controls=controls(snapshot), state_text=state_text(state))


@api.get("/snapshot")
@access.viewer
def snapshot():
    return decorated(dashboard().service.snapshot())


@api.get("/events")
@access.viewer
def events():
    board = dashboard()
    body = stream(board.service, decorate=decorated, expires_t_s=float(session["expires_t_s"]), stop=board.stopping)
    return Response(stream_with_context(body), mimetype="text/event-stream",
                    headers={"Cache-Control": "no-store", "X-Accel-Buffering": "no"})


@api.get("/layout")
@access.viewer
def layout():
    return machine_layout(dashboard().config, request.args.get("spec") or _desired_spec())


def _desired_spec() -> str | None:
    desired = dashboard().service.parameters().get("desired", {})
    return desired.get("tray.spec")


# --- commands --------------------------------------------------------------------------------
@api.post("/command")
@access.operator
def command():
    body = _json_object()
    name = body.pop("command", None)
    if not isinstance(name, str) or not name:
        raise BadRequest('give the command as {"command": NAME, ...arguments}')
    return _send(name, body)


@api.post("/estop")
@access.stop
def estop():
    """Anyone logged in may stop the machine (a viewer too; only this): the body, if any, is ignored."""
    return _send("estop", {})


def _send(name: str, args: dict):
    """To the host (which records it with the user); a refusal is 409, an unknown name 400."""
    reply = dashboard().service.command(name, args, user=access.user_name())
    if reply.ok:
        return reply.to_dict()
    return reply.to_dict(), 400 if reply.result == "UNKNOWN_COMMAND" else 409


# --- parameters ------------------------------------------------------------------------------
@api.get("/parameters")
@access.viewer
def parameters():
    return dashboard().service.parameters()


@api.post("/parameters")
@access.operator
def set_parameters():
    body = _json_object()
    changes = body.get("changes")
    if not isinstance(changes, dict) or not changes:
        raise BadRequest('give the changes as {"changes": {"pick.picking_depth_mm": 40, ...}}')
    service = dashboard().service
    changed = service.set_parameters(changes, user=access.user_name())
    return {"ok": True, "changed": changed, "parameters": service.parameters()}


@api.get("/predict")
@access.viewer
def predict():
    names = {"x_speed_mm_s": "mm/s", "z_speed_mm_s": "mm/s", "depth_mm": "mm", "moisture_pct": "%"}
    values = {name: _query_number(name, unit, required=True) for name, unit in names.items()}
    answer = dashboard().service.predict_pick(**values)
    model = _operating_model(values["moisture_pct"])
    if model is not None:  # good replacements per hour at these values (core.operating_point)
        e = model.evaluate(values["x_speed_mm_s"], values["z_speed_mm_s"], values["depth_mm"])
        answer.update(tray=model.spec.name, good_per_hour=round(e.good_per_hour, 1), cycle_s=round(e.cycle_s, 3),
                      first_pass_q_pct=round(e.first_pass_q_pct, 2), verified_q_pct=round(e.verified_q_pct, 2))
    return answer


@api.get("/operating-point")
@access.viewer
def operating_point():
    """The speeds and depth with the most good replacements per hour for the tray and moisture (plan-speeds)."""
    model = _operating_model(_query_number("moisture_pct", "%"))
    if model is None:
        raise BadRequest(f"tray {request.args.get('tray')!r} cannot be planned")
    return {"ok": True, "plan": model.best().as_dict()}


def _operating_model(moisture_pct: float | None):
    from core.operating_point import OperatingPointModel
    from core.tray import TraySpecError

    config = dashboard().service.params.config
    try:
        spec = config.tray.tray_spec(request.args.get("tray") or None)
        return OperatingPointModel(config, spec, moisture_pct)
    except (TraySpecError, ValueError):
        return None


# --- pictures --------------------------------------------------------------------------------
@api.get("/analysis/latest")
@access.viewer
def latest_analysis():
    return {"ok": True, "analysis": dashboard().service.latest_analysis()}


@api.get("/images/<path:image_id>")
@access.viewer
def image(image_id: str):
    data = dashboard().service.image_jpeg(image_id)
    return Response(data, mimetype="image/jpeg", headers={"Cache-Control": "private, max-age=3600"})


@api.post("/classify")
@access.operator
def classify():
    upload = request.files.get("image")
    if upload is None or not upload.filename:
        raise BadRequest("choose a picture to upload (form field 'image')")
    data = upload.read()
    if not data:
        raise BadRequest(f"the uploaded file {upload.filename!r} is empty")
    options = {key: request.form.get(key) or None for key in ("tray_spec", "roi", "method")}
    analysis = dashboard().service.classify_image(data, **options)
    return {"ok": True, "analysis": analysis, "source": upload.filename}


@api.post("/picture_test")
@access.operator
def picture_test():
    body = _json_object(allow_empty=True)
    unknown = set(body) - {"tray_spec", "roi"}
    if unknown:
        raise BadRequest(f"picture_test takes tray_spec and roi, not {', '.join(sorted(unknown))}")
    analysis = dashboard().service.grab_and_classify(tray_spec=body.get("tray_spec") or None, roi=body.get("roi") or None)
    return {"ok": True, "analysis": analysis}


# --- statistics ------------------------------------------------------------------------------
@api.get("/statistics")
@access.viewer
def statistics():
    start, end = _period()
    return dashboard().service.statistics(start, end) | {"ok": True, "start_t_s": start, "end_t_s": end}


@api.get("/history")
@access.viewer
def history():
    start, end = _period()
    return dashboard().service.history(start, end)


@api.get("/statistics.csv")
@access.viewer
def statistics_csv():
    start, end = _period()
    text = dashboard().service.export_csv(start, end)
    name = f"cullreplant-trays-{_day(start, 'start')}-{_day(end, 'now')}.csv"
    return Response(text, mimetype="text/csv", headers={"Content-Disposition": f'attachment; filename="{name}"'})


@api.post("/survival")
@access.operator
def survival():
    body = _json_object()
    tray_id = _whole(body, "tray_id")
    alive = _whole(body, "alive")
    row = dashboard().service.record_survival(tray_id, alive, user=access.user_name())
    return {"ok": True, "tray": row}


@api.post("/breakage")
@access.operator
def breakage():
    body = _json_object()
    tray_id = _whole(body, "tray_id")
    before, after = _grams(body, "mass_before_g"), _grams(body, "mass_after_g")
    row = dashboard().service.record_breakage(tray_id, before, after, user=access.user_name())
    return {"ok": True, "tray": row}


# --- alarms ----------------------------------------------------------------------------------
@api.get("/alarms")
@access.viewer
def alarms():
    active_only = request.args.get("active_only", "0").lower() in ("1", "true", "yes")
    return {"ok": True, "alarms": dashboard().service.alarms(active_only=active_only)}


@api.post("/alarms/acknowledge")
@access.operator
def acknowledge_alarm():
    body = _json_object()
    row = dashboard().service.acknowledge_alarm(_whole(body, "alarm_id"), user=access.user_name())
    return {"ok": True, "alarm": row}


# --- request parsing -------------------------------------------------------------------------
def _json_object(*, allow_empty: bool = False) -> dict:
    if allow_empty and not request.get_data():
        return {}
    body = request.get_json(silent=True)
    if not isinstance(body, dict):
        raise BadRequest("the request body must be a JSON object (Content-Type: application/json)")
    return dict(body)


def _whole(body: dict, key: str) -> int:
    value = body.get(key)
    if isinstance(value, bool) or not isinstance(value, int):
        raise BadRequest(f"{key} must be a whole number, got {value!r}")
    return value


def _grams(body: dict, key: str) -> float:
    value = body.get(key)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise BadRequest(f"{key} must be a mass in g above 0, got {value!r}")
    return float(value)


def _query_number(name: str, unit: str, *, required: bool = False) -> float | None:
    text = request.args.get(name)
    if text is None or text == "":
        if required:
            raise BadRequest(f"give {name} ({unit}) in the query")
        return None
    try:
        value = float(text)
    except ValueError:
        raise BadRequest(f"{name} must be a number ({unit}), got {text!r}") from None
    if not math.isfinite(value):
        raise BadRequest(f"{name} must be a finite number ({unit}), got {text!r}")
    return value


def _period() -> tuple[float | None, float | None]:
    start = _query_number("start_t_s", "s since 1970")
    end = _query_number("end_t_s", "s since 1970")
    if start is not None and end is not None and end <= start:
        raise BadRequest("end_t_s must be later than start_t_s")
    return start, end


def _day(t_s: float | None, default: str) -> str:
    return time.strftime("%Y%m%d", time.localtime(t_s)) if t_s is not None else default
