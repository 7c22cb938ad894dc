"""Who may do what: every route declares its access level, and anything undeclared is refused.

Levels, weakest first: "public" (the login page, its assets), "viewer" (read-only: every GET
of the dashboard), "stop" (the e-stop alone: anyone logged in, viewer or operator, may stop
the machine, because stopping must never be harder than starting), "operator" (anything else
that changes something: always a POST). A view function gets its level from one of the
decorators below; the app's `before_request` looks the level up for the endpoint being called
and refuses the request unless the session holds a role that reaches it, has not expired, and
(for every state-changing method) carries the session's CSRF token and no foreign Origin. A
route someone forgets to mark is refused for everybody, so a new route cannot open a hole by
accident.
"""

from __future__ import annotations

import hmac
import secrets
import time
from collections.abc import Callable
from urllib.parse import urlsplit

from flask import Flask, current_app, g, jsonify, redirect, request, session, url_for

LEVELS = ("public", "viewer", "stop", "operator")
RANK = {"viewer": 1, "operator": 2}  # the roles a session holds
NEEDS = {"viewer": 1, "stop": 1, "operator": 2}  # the rank each level needs
SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})
CSRF_HEADER = "X-CSRF-Token"
CSRF_FIELD = "csrf_token"
ACCESS_ATTR = "_cullreplant_access"


def _mark(level: str) -> Callable:
    def decorate(view: Callable) -> Callable:
        setattr(view, ACCESS_ATTR, level)
        return view

    return decorate


public = _mark("public")
viewer = _mark("viewer")
stop = _mark("stop")
operator = _mark("operator")


def access_of(app: Flask, endpoint: str | None) -> str | None:
    """The declared level of an endpoint; None if it has none (refused)."""
    if endpoint is None:
        return None
    if endpoint == "static" or endpoint.endswith(".static"):
        return "public"
    view = app.view_functions.get(endpoint)
    return getattr(view, ACCESS_ATTR, None)


def csrf_token() -> str:
    """The session's CSRF token (made on first use; a login keeps it)."""
    token = session.get("csrf")
    if not token:
        token = session["csrf"] = secrets.token_urlsafe(32)
    return token


def log_in(role: str, timeout_s: float) -> None:
    """A fresh session (new CSRF token too), so nothing planted before the login carries over."""
    session.clear()
    now = time.time()
    session.update(role=role, login_t_s=now, expires_t_s=now + timeout_s, csrf=secrets.token_urlsafe(32))


def current_role() -> str | None:
    """The session's role if its login is still valid."""
    role = session.get("role")
    if role not in RANK:
        return None
    if time.time() >= float(session.get("expires_t_s", 0)):
        return None
    return role


def user_name() -> str:
    """Who did it, for the records: the role and the client's address."""
    return f"{current_role() or 'nobody'}@{request.remote_addr or '?'}"


def check_request():
    """before_request: the whole access policy in one place."""
    level = access_of(current_app, request.endpoint)
    if request.endpoint is None:
        return None  # 404/405 from routing: nothing to protect
    if level is None:
        return _refuse(500, "this route declares no access level and is refused (a bug: mark it public, viewer or operator)")
    if request.method not in SAFE_METHODS:
        problem = _cross_site_problem()
        if problem:
            return _refuse(403, problem)
    if level == "public":
        return None
    role = current_role()
    if role is None:
        expired = session.get("role") in RANK
        message = "your login has expired: log in again" if expired else "log in first"
        if _wants_html():
            return redirect(url_for("pages.login", next=request.path, expired=int(expired)))
        return _refuse(401, message)
    if RANK[role] < NEEDS[level]:
        return _refuse(403, f"this needs the operator's login; you are logged in as {role} (read-only; "
                            "anyone logged in may send the e-stop: POST /api/estop)")
    g.role = role
    return None


def _cross_site_problem() -> str | None:
    origin = request.headers.get("Origin")
    if origin and origin != "null":
        parts = urlsplit(origin)
        if f"{parts.scheme}://{parts.netloc}" != request.host_url.rstrip("/"):
            return f"refused: the request comes from another site ({origin})"
    sent = request.headers.get(CSRF_HEADER) or request.form.get(CSRF_FIELD, "")
    expected = session.get("csrf")
    if not expected or not sent or not hmac.compare_digest(str(sent), str(expected)):
        return "refused: missing or wrong CSRF token (reload the page)"
    return None


def _wants_html() -> bool:
    return request.method == "GET" and not request.path.startswith("/api/")


def _refuse(status: int, message: str):
    response = jsonify({"ok": False, "error": message})
    response.status_code = status
    return response
