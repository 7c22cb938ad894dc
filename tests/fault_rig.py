"""The bench of the fault tests (issue 14): tests/test_host_line.py's PLC runtime over Modbus TCP, and a host on it."""

from __future__ import annotations

import pytest
from test_host_line import Bench

from host.service import HostService


@pytest.fixture(name="rig")
def fault_bench(tmp_path):
    made: list[Bench] = []

    def make(**kw):
        made.append(Bench(tmp_path, **kw))
        return made[-1]

    yield make
    for b in made:
        b.stop()


def host_on(b: Bench, tmp_path) -> HostService:
    return HostService(b.config, plc_url=b.url, camera_source=str(b.image), verify_camera_source="",
                       db_path=str(tmp_path / "r.db"), image_dir=str(tmp_path / "img")).start()


def on_first_call(service: HostService, what: str, before):
    """The host's first `what` request to the PLC runs `before()` first (the fault made at the moment a chaos run met
    it); `before` returns a CommandResult to answer in the PLC's place, or None to send the request on. Returns the
    list the interceptions are counted in."""
    link = service.plc
    real_call = link.call
    met: list[str] = []

    def call(name, function):
        if name == what and not met:
            met.append(name)
            answer = before()
            if answer is not None:
                return answer
        return real_call(name, function)

    link.call = call
    return met
