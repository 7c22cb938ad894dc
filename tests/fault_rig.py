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
