"""A WSGI app served on a socket in a daemon thread, for the bench's lab server and the dashboard.

We bind the socket ourselves: werkzeug's own bind prints a paragraph and calls sys.exit() when
the port is taken, where our commands want one line naming the address and the option to change.
Per-request log lines are off (pages stream and poll all day); errors are still logged.

    server = ThreadedHttpServer(app, "127.0.0.1", 8081, name="lab-http", what="lab HTTP",
                                hint="set plc.lab_http or --lab-http to another").start()
    ...
    server.stop()
"""

from __future__ import annotations

import errno
import socket
import threading

from werkzeug.serving import WSGIRequestHandler, make_server

from core.errors import UserError


class HttpBindError(UserError):
    """The server cannot listen; the message names the address (and what to change, when given)."""


class QuietRequestHandler(WSGIRequestHandler):
    def log_request(self, code="-", size="-") -> None:
        pass


class ThreadedHttpServer:
    def __init__(self, app, host: str, port: int, *, name: str, what: str, hint: str = "",
                 poll_interval_s: float = 0.05) -> None:
        self.app, self.host, self.requested_port = app, host, port
        self.name, self.what, self.hint = name, what, hint
        self.poll_interval_s = poll_interval_s
        self._server = None
        self._thread: threading.Thread | None = None

    @property
    def port(self) -> int:
        return self._server.socket.getsockname()[1] if self._server else self.requested_port

    def start(self) -> ThreadedHttpServer:
        listener = socket.socket(socket.AF_INET6 if ":" in self.host else socket.AF_INET, socket.SOCK_STREAM)
        try:
            listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            listener.bind((self.host, self.requested_port))
            listener.listen(64)
        except OSError as exc:
            listener.close()
            where = f"{self.what} {self.host}:{self.requested_port}"
            hint = f" ({self.hint})" if self.hint else ""
            if exc.errno == errno.EADDRINUSE:
                raise HttpBindError(f"{where}: port already in use{hint}") from None
            raise HttpBindError(f"{where}: cannot listen: {exc.strerror or exc}{hint}") from None
        try:
            self._server = make_server(self.host, listener.getsockname()[1], self.app, threaded=True,
                                       request_handler=QuietRequestHandler, fd=listener.fileno())
        finally:
            listener.close()  # the server holds its own duplicate
        self._server.daemon_threads = True
        server, poll_s = self._server, self.poll_interval_s
        self._thread = threading.Thread(target=lambda: server.serve_forever(poll_interval=poll_s), name=self.name,
                                        daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        if self._server is not None:
            self._server.shutdown()
            self._server.server_close()
            self._server = None
        if self._thread is not None:
            self._thread.join(5)
            self._thread = None
