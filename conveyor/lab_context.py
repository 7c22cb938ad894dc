"""The LabServer a request of the lab's blueprints is served by (kept in the Flask app's extensions)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from flask import current_app, request

from core.errors import UserError

if TYPE_CHECKING:
    from conveyor.lab_server import LabServer

EXTENSION = "cullreplant_lab"


def lab() -> LabServer:
    return current_app.extensions[EXTENSION]


def json_body() -> dict:
    body = request.get_json(silent=True)
    if not isinstance(body, dict):
        raise UserError("expected a JSON object in the request body")
    return body
