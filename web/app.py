"""The dashboard's app factory: one Flask app around one HostService.

`create_app(service, config)` is all another part needs (the demo, `cullreplant host`, the
tests); `web.server` runs it on a socket. The app holds no machine state of its own: every
page and API call goes to the HostService, the only way into the host.
"""

from __future__ import annotations

import logging
import secrets
import threading
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from flask import Flask, current_app, request
from werkzeug.exceptions import HTTPException

from core.config import MachineConfig, WebConfig
from core.errors import UserError
from web import access
from web.jsonout import StrictJSONProvider
from web.passwords import Passwords
from web.ratelimit import LoginLimiter

if TYPE_CHECKING:
    from host.service import HostService

log = logging.getLogger(__name__)
MAX_UPLOAD_MB = 25
CONTENT_SECURITY_POLICY = (
    "default-src 'self'; script-src 'self'; style-src 'self'; img-src 'self' data: blob:; connect-src 'self'; "
    "frame-ancestors 'none'; base-uri 'none'; form-action 'self'; object-src 'none'"
)


@dataclass
class Dashboard:
    """What every request handler reaches through `dashboard()`."""

    service: HostService
    config: MachineConfig
    passwords: Passwords
    limiter: LoginLimiter
    stopping: threading.Event = field(default_factory=threading.Event)

    @property
    def web(self) -> WebConfig:
        return self.config.web


def create_app(service, config: MachineConfig, *, passwords: Passwords | None = None,
               secret_key: bytes | None = None) -> Flask:
    """The dashboard around a started HostService. Without `passwords`, they are read from
    `config.web.password_file` (a start-up token when no operator password is set)."""
    from web.api import api
    from web.pages import pages
    from web.review import review

    app = Flask(__name__, static_folder="static", template_folder="templates")
    app.json = StrictJSONProvider(app)
    app.config.update(
        SECRET_KEY=secret_key or secrets.token_bytes(32),  # a restart logs everybody out
        SESSION_COOKIE_NAME="cullreplant_session",
        SESSION_COOKIE_HTTPONLY=True,
        SESSION_COOKIE_SAMESITE="Strict",
        MAX_CONTENT_LENGTH=MAX_UPLOAD_MB * 1024 * 1024,
        SEND_FILE_MAX_AGE_DEFAULT=300,
    )
    app.extensions["cullreplant"] = Dashboard(
        service=service,
        config=config,
        passwords=passwords or Passwords.from_file(config.web.password_file),
        limiter=LoginLimiter(config.web.login_max_failures, config.web.login_lockout_s),
    )
    app.register_blueprint(pages)
    app.register_blueprint(api, url_prefix="/api")
    app.register_blueprint(review, url_prefix="/api")  # review (issue 13): reviews, corrections, models
    app.before_request(access.check_request)
    app.after_request(_security_headers)
    app.register_error_handler(UserError, _user_error)
    app.register_error_handler(HTTPException, _http_error)
    app.register_error_handler(Exception, _unexpected_error)
    return app


def dashboard() -> Dashboard:
    return current_app.extensions["cullreplant"]


def _security_headers(response):
    response.headers.setdefault("Content-Security-Policy", CONTENT_SECURITY_POLICY)
    response.headers.setdefault("X-Content-Type-Options", "nosniff")
    response.headers.setdefault("X-Frame-Options", "DENY")
    response.headers.setdefault("Referrer-Policy", "same-origin")
    if request.path.startswith("/api/") and "Cache-Control" not in response.headers:
        response.headers["Cache-Control"] = "no-store"
    return response


# error kinds by class name, so web need not import every part that defines one
_STATUS_BY_ERROR = {"ImageNotFound": 404, "PlcUnavailable": 503, "CameraUnavailable": 503}


def _user_error(exc: UserError):
    status = next((code for cls in type(exc).__mro__ if (code := _STATUS_BY_ERROR.get(cls.__name__))), 400)
    return {"ok": False, "error": str(exc)}, status


def _http_error(exc: HTTPException):
    if not request.path.startswith("/api/"):
        return exc
    messages = {
        404: f"no such API endpoint: {request.method} {request.path} (see docs/api.md)",
        405: f"{request.method} is not allowed on {request.path}",
        413: f"the upload is larger than {MAX_UPLOAD_MB} MB",
    }
    return {"ok": False, "error": messages.get(exc.code, exc.description)}, exc.code


def _unexpected_error(exc: Exception):
    log.exception("dashboard request %s %s failed", request.method, request.path)
    return {"ok": False, "error": f"the dashboard failed on this request ({type(exc).__name__}: {exc})"}, 500
