"""Server-Sent Events: the whole snapshot on connect, then only the parts that changed.

The host publishes a new snapshot version whenever anything in it changes (at up to 10 Hz
while the head moves), and `changes()` blocks until then, so the page is told of a PLC
state change within one publish period plus the bus reading, without polling. Each event
carries the top-level keys that differ from the last one sent; a `ping` every few seconds
when nothing changes lets the page tell a quiet machine from a dead link. The stream ends
with an `expired` event when the login runs out, and whenever the server stops.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator

from web.jsonout import dumps

KEEPALIVE_S = 2.0
RETRY_MS = 1000


def sse(event: str, data, *, event_id: int | None = None) -> bytes:
    lines = [f"event: {event}"]
    if event_id is not None:
        lines.append(f"id: {event_id}")
    lines.extend(f"data: {line}" for line in dumps(data).splitlines())
    return ("\n".join(lines) + "\n\n").encode()


def stream(service, *, decorate: Callable[[dict], dict], expires_t_s: float, stop: threading.Event,
           keepalive_s: float = KEEPALIVE_S) -> Iterator[bytes]:
    yield f"retry: {RETRY_MS}\n\n".encode()
    sent = decorate(service.snapshot())
    version = int(sent.get("version", 0))
    yield sse("snapshot", sent, event_id=version)
    while not stop.is_set():
        if time.time() >= expires_t_s:
            yield sse("expired", {"message": "your login has expired: log in again"})
            return
        new_version, snapshot = service.changes(version, timeout_s=min(keepalive_s, max(0.05, expires_t_s - time.time())))
        if stop.is_set():
            return
        if new_version == version:
            yield sse("ping", {"t_s": time.time(), "version": version})
            continue
        version = new_version
        snapshot = decorate(snapshot)
        delta = {key: value for key, value in snapshot.items() if sent.get(key) != value}
        delta.update(version=version, t_s=snapshot.get("t_s"))
        sent = snapshot
        yield sse("delta", delta, event_id=version)
