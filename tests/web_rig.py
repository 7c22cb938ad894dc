"""The dashboard's tests run against a real host: the virtual line (cullreplant/virtual_line.py: the emulator
in this process on free loopback ports and a HostService connected to it over the bus); here only the
test passwords.
"""

from __future__ import annotations

from cullreplant.virtual_line import LiveHost, line_config
from web.passwords import Passwords

__all__ = ["OPERATOR_PASSWORD", "VIEWER_PASSWORD", "LiveHost", "dashboard_app", "line_config", "passwords"]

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
