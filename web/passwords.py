"""The dashboard's passwords: one per role, stored hashed (scrypt) in `web.password_file`.

The file holds lines `ROLE:HASH` (werkzeug's `scrypt:N:r:p$salt$hex`), so nothing in it can
be turned back into a password, and it is written to a temporary name with mode 0600 and
renamed, so a crash never leaves half a file. With no operator password set, the dashboard
makes a random token at start and prints it: the machine is never open to whoever finds it.
"""

from __future__ import annotations

import hmac
import os
import secrets
from pathlib import Path

from werkzeug.security import check_password_hash, generate_password_hash

from core.errors import UserError

ROLES = ("operator", "viewer")  # strongest first: a password that matches both logs in as operator
MIN_LENGTH = 8


class PasswordError(UserError):
    """A password file or a new password that cannot be used; the message says why."""


def read_hashes(path: str | Path) -> dict[str, str]:
    """{role: hash} from the file; {} if there is no file yet."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return {}
    except OSError as exc:
        raise PasswordError(f"password file {path}: cannot read: {exc.strerror}") from None
    hashes = {}
    for number, line in enumerate(text.splitlines(), 1):
        if not line.strip() or line.startswith("#"):
            continue
        role, sep, hashed = line.partition(":")
        if not sep or role not in ROLES or "$" not in hashed:
            raise PasswordError(f"password file {path}, line {number}: expected ROLE:HASH with ROLE one of {', '.join(ROLES)}")
        hashes[role] = hashed
    return hashes


def set_password(path: str | Path, role: str, password: str | None) -> None:
    """Store `role`'s password hashed (None removes it); the other role's line is kept."""
    if role not in ROLES:
        raise PasswordError(f"unknown role {role!r}; roles: {', '.join(ROLES)}")
    if password is not None:
        check_new_password(password)
    path = Path(path)
    hashes = read_hashes(path)
    if password is None:
        hashes.pop(role, None)
    else:
        hashes[role] = generate_password_hash(password, method="scrypt")
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_name(f".{path.name}.tmp{os.getpid()}")
    fd = os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w", encoding="utf-8") as handle:
        handle.write("# cullreplant dashboard passwords (scrypt hashes); set with `cullreplant passwd`\n")
        for name in ROLES:
            if name in hashes:
                handle.write(f"{name}:{hashes[name]}\n")
    os.replace(temporary, path)


def check_new_password(password: str) -> None:
    if not isinstance(password, str) or len(password) < MIN_LENGTH:
        raise PasswordError(f"a password needs at least {MIN_LENGTH} characters")
    if password != password.strip():
        raise PasswordError("a password must not start or end with spaces")


class Passwords:
    """What a login is checked against: the stored hashes, or the start-up token when no operator password is set."""

    def __init__(self, hashes: dict[str, str], *, token: str | None = None):
        self._hashes = dict(hashes)
        self.token = token if "operator" not in hashes else None

    @classmethod
    def from_file(cls, path: str | Path) -> Passwords:
        hashes = read_hashes(path)
        return cls(hashes, token=None if "operator" in hashes else new_token())

    @property
    def roles_with_password(self) -> tuple[str, ...]:
        return tuple(role for role in ROLES if role in self._hashes)

    def role_for(self, password: str) -> str | None:
        """The role this password opens, or None. Every stored hash is checked, so timing says nothing."""
        if not isinstance(password, str) or not password:
            return None
        found = None
        for role in ROLES:
            hashed = self._hashes.get(role)
            if hashed is not None and check_password_hash(hashed, password) and found is None:
                found = role
        if self.token is not None and hmac.compare_digest(self.token.encode(), password.encode()) and found is None:
            found = "operator"
            self.token = None  # one-time: spent by this login (the session it opens lasts; a password is for more)
        return found


def new_token() -> str:
    """Easy to type from a terminal onto a tablet: 4 groups of 4 lower-case letters and digits (~80 bits)."""
    alphabet = "abcdefghjkmnpqrstuvwxyz23456789"
    return "-".join("".join(secrets.choice(alphabet) for _ in range(4)) for _ in range(4))
