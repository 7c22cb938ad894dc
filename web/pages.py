"""The two HTML pages: the login form and the dashboard (one page; its panels are drawn by the JS)."""

from __future__ import annotations

from flask import Blueprint, make_response, redirect, render_template, request, session, url_for

from web import access
from web.app import dashboard
from web.controls import LABELS

pages = Blueprint("pages", __name__)


@pages.get("/")
@access.viewer
def index():
    return render_template("index.html", csrf_token=access.csrf_token(), role=access.current_role(),
                           user=access.user_name(), labels=LABELS)


@pages.get("/login")
@access.public
def login():
    if access.current_role() is not None:
        return redirect(url_for("pages.index"))
    message = "Your login has expired. Please log in again." if request.args.get("expired") == "1" else ""
    return _login_page(message, 200)


@pages.post("/login")
@access.public
def login_submit():
    board = dashboard()
    address = request.remote_addr or "?"
    wait_s = board.limiter.retry_after_s(address)
    if wait_s > 0:
        response = _login_page(f"Too many wrong passwords. Try again in {int(wait_s) + 1} s.", 429)
        response.headers["Retry-After"] = str(int(wait_s) + 1)
        return response
    role = board.passwords.role_for(request.form.get("password", ""))
    if role is None:
        board.limiter.failed(address)
        return _login_page("Wrong password.", 401)
    board.limiter.succeeded(address)
    access.log_in(role, board.web.session_timeout_s)
    return redirect(_safe_next(request.form.get("next", "")), code=303)


@pages.post("/logout")
@access.public
def logout():
    session.clear()
    return redirect(url_for("pages.login"), code=303)


def _login_page(message: str, status: int):
    board = dashboard()
    page = render_template(
        "login.html", csrf_token=access.csrf_token(), message=message,
        next=_safe_next(request.values.get("next", "")), token_login=board.passwords.token is not None,
        viewer_password="viewer" in board.passwords.roles_with_password,
    )
    return make_response(page, status)


def _safe_next(target: str) -> str:
    """Only a path on this site (no //host, no scheme): a login link cannot send the operator elsewhere."""
    if target.startswith("/") and not target.startswith("//") and "\\" not in target and not target.startswith("/api/"):
        return target
    return url_for("pages.index")
