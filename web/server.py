"""Run the dashboard on a socket, in a thread, around a started HostService.

    server = DashboardServer(service, config).start()   # binds config.web.bind:port
    print(server.url, server.login_hint)
    ...
    server.stop()

It binds 127.0.0.1 unless the configuration (or `bind=`) names another address, so a LAN
sees the machine only when someone asked for it. One thread per request (the live stream
holds one per open page), which is plenty for the few tablets by a machine.
"""

from __future__ import annotations

import sys
import threading

from core.config import MachineConfig
from core.http_thread import ThreadedHttpServer
from web.app import create_app
from web.passwords import Passwords

LOOPBACK = ("127.0.0.1", "::1", "localhost")


class DashboardServer:
    def __init__(self, service, config: MachineConfig, *, bind: str | None = None, port: int | None = None,
                 passwords: Passwords | None = None, secret_key: bytes | None = None, announce=None):
        self.bind = bind or config.web.bind
        self.port = config.web.port if port is None else port
        self.passwords = passwords or Passwords.from_file(config.web.password_file)
        self.app = create_app(service, config, passwords=self.passwords, secret_key=secret_key)
        self._announce = announce if announce is not None else (lambda line: print(line, file=sys.stderr, flush=True))
        self._server = ThreadedHttpServer(self.app, self.bind, self.port, name="dashboard", what="dashboard",
                                          hint="set web.port or --port to another", poll_interval_s=0.2)

    @property
    def url(self) -> str:
        host = f"[{self.bind}]" if ":" in self.bind else self.bind
        return f"http://{'127.0.0.1' if self.bind in ('0.0.0.0', '') else host}:{self.port}/"

    @property
    def token(self) -> str | None:
        """The start-up login token when no operator password is set (None otherwise)."""
        return self.passwords.token

    @property
    def login_hint(self) -> str:
        if self.token:
            return f"no operator password is set (cullreplant passwd): log in with the token {self.token}"
        return "log in with the operator password (cullreplant passwd)"

    def start(self) -> DashboardServer:
        self._server.start()
        self.port = self._server.port
        if self.bind not in LOOPBACK:
            self._announce(f"dashboard: listening on {self.bind}:{self.port}: reachable from the network, as asked")
        self._announce(f"dashboard: {self.url}  ({self.login_hint})")
        return self

    def stop(self) -> None:
        self.app.extensions["cullreplant"].stopping.set()  # ends the live streams
        self._server.stop()

    def __enter__(self) -> DashboardServer:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


def serve(service, config: MachineConfig, *, bind: str | None = None, port: int | None = None,
          stop: threading.Event | None = None) -> None:
    """Serve until `stop` is set (or KeyboardInterrupt)."""
    stop = stop or threading.Event()
    with DashboardServer(service, config, bind=bind, port=port):
        try:
            stop.wait()
        except KeyboardInterrupt:
            pass
