"""Real transports for the bus tests: pseudo-terminal pairs through socat, free TCP ports."""

from __future__ import annotations

import contextlib
import os
import shutil
import socket
import subprocess
import time

import pytest


@contextlib.contextmanager
def pty_pair(folder):
    """Two linked serial devices (socat pty pair): a null-modem cable in software."""
    if shutil.which("socat") is None:
        pytest.skip("socat is not installed (make test installs it)")
    a, b = str(folder / "ttyA"), str(folder / "ttyB")
    proc = subprocess.Popen(["socat", f"pty,raw,echo=0,link={a}", f"pty,raw,echo=0,link={b}"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 5
        while not (os.path.exists(a) and os.path.exists(b)):
            if time.monotonic() > deadline:
                raise RuntimeError("socat did not create the pty pair")
            time.sleep(0.02)
        yield a, b
    finally:
        proc.terminate()
        proc.wait(5)


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]
