"""The dashboard's tests run against a real host: the virtual line (cullreplant/virtual_line.py: the emulator
in this process on free loopback ports and a HostService connected to it over the bus); here only the
test passwords.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager

from cullreplant.virtual_line import LiveHost, line_config
from web.passwords import Passwords

__all__ = ["CHROMIUM", "CHROMIUM_ARGS", "OPERATOR_PASSWORD", "VIEWER_PASSWORD", "LiveHost", "browser_page", "dashboard_app",
           "demo_loop", "line_config", "passwords"]

CHROMIUM = "/usr/bin/chromium"  # Debian's (make test installs it)
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--no-first-run"]


@contextmanager
def browser_page(viewport: dict) -> Iterator:
    """A page in headless chromium (Playwright); no script error on it may go unseen: they fail the module at the end.
    bypass_csp lets Playwright evaluate its wait conditions; the page itself runs under the real policy."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        page = browser.new_context(viewport=viewport, bypass_csp=True).new_page()
        errors: list[str] = []
        page.on("pageerror", lambda exc: errors.append(str(exc)))
        page.errors = errors
        page.browser_ = browser
        yield page
        browser.close()
    assert not errors, errors


@contextmanager
def demo_loop(demo, *chores: Callable[[], None], period_s: float) -> Iterator[None]:
    """The demo's own loop beside the test, as `cullreplant demo` runs it (the person by the machine: a fresh supply tray
    when the PLC asks; a dead emulator started again): each chore every `period_s`; then the dashboard and the demo stop."""
    stop = threading.Event()

    def loop():
        while not stop.wait(period_s):
            try:
                for chore in chores:
                    chore()
            except Exception:  # noqa: BLE001 - a lab call failing while the line stops is no test result
                pass

    threading.Thread(target=loop, name="demo-loop", daemon=True).start()
    try:
        yield
    finally:
        stop.set()
        demo.server.stop()
        demo.stop()


OPERATOR_PASSWORD = "grow-more-seedlings"
VIEWER_PASSWORD = "just-looking-here"
_HASHES: dict[str, str] = {}


def passwords(*, token: str | None = None) -> Passwords:
    """Operator and viewer passwords, hashed once per test session (scrypt is slow on purpose)."""
    from werkzeug.security import generate_password_hash

    if not _HASHES:
        _HASHES["operator"] = generate_password_hash(OPERATOR_PASSWORD, method="scrypt")
        _HASHES["viewer"] = generate_password_hash(VIEWER_PASSWORD, method="scrypt")
    if token:
        return Passwords({"viewer": _HASHES["viewer"]}, token=token)
    return Passwords(dict(_HASHES))


def dashboard_app(live: LiveHost):
    """The dashboard around a live host, with the test passwords, for Flask's test client."""
    from web.app import create_app

    app = create_app(live.service, live.config, passwords=passwords())
    app.testing = True
    return app
