"""The API for a person's part in the classification: trays held for review, cell corrections, model switching.

Reads are GETs for any login; every change is a POST for the operator, with the session's CSRF
token (web/access.py checks both before the view runs). A bad field is a 400 whose one line
names it. Registered under /api beside web/api.py (documented in docs/api.md and docs/dashboard.md).
"""

from __future__ import annotations

from flask import Blueprint

from core.config import CLASSES
from web import access
from web.api import BadRequest, _json_object, _whole
from web.app import dashboard

review = Blueprint("review", __name__)


@review.get("/trays/<int:tray_id>/view")
@access.viewer
def tray_view(tray_id: int):
    return {"ok": True, "analysis": dashboard().service.review.tray_view(tray_id)}


@review.post("/corrections")
@access.operator
def correct():
    body = _json_object()
    tray_id, index = _whole(body, "tray_id"), _whole(body, "index")
    cls = body.get("class")
    if cls not in CLASSES:
        raise BadRequest(f"class must be one of {', '.join(CLASSES)}, got {cls!r}")
    answer = dashboard().service.review.correct_cell(tray_id, index, cls, user=access.user_name())
    return {"ok": True} | answer


@review.post("/reviews/decide")
@access.operator
def decide():
    body = _json_object()
    tray_id = _whole(body, "tray_id")
    decision = body.get("decision")
    if decision not in ("cull", "pass"):
        raise BadRequest(f"decision must be cull or pass, got {decision!r}")
    return {"ok": True, "review": dashboard().service.review.decide_review(tray_id, decision, user=access.user_name())}


@review.get("/models")
@access.viewer
def models():
    return {"ok": True} | dashboard().service.review.models()


@review.post("/models/switch")
@access.operator
def switch_model():
    body = _json_object()
    name = body.get("model")
    if not isinstance(name, str) or not name:
        raise BadRequest('model must be a checkpoint file name from GET /api/models, or "previous"')
    return {"ok": True, "models": dashboard().service.review.switch_model(name, user=access.user_name())}
