"""`cullreplant demo` outlives its controller (issue 14): the emulator process killed mid-run is reported in words and
started again on the same ports (a "PLC power cycle"); the host reconnects by itself and the run goes on; the summary
says the trays of the lost bench world are not in it. Also: the dashboard's session secret is kept in the work folder."""

from __future__ import annotations

import os
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cullreplant.commands.demo import session_secret

ROOT = Path(__file__).resolve().parents[1]


def _children(pid: int) -> list[int]:
    path = Path(f"/proc/{pid}/task/{pid}/children")
    return [int(p) for p in path.read_text().split()] if path.exists() else []


def test_the_session_secret_is_made_once_per_work_folder_and_kept_private(tmp_path):
    first = session_secret(tmp_path)
    assert len(first) >= 32 and session_secret(tmp_path) == first  # a restarted demo keeps its logins
    assert stat.S_IMODE((tmp_path / "dashboard.secret").stat().st_mode) == 0o600


@pytest.mark.slow
def test_a_killed_emulator_is_restarted_and_the_demo_goes_on(tmp_path):
    demo = subprocess.Popen([sys.executable, "-m", "cullreplant", "demo", "--headless", "--trays", "2", "--tray", "21",
                             "--speed-factor", "0", "--seed", "3", "--workdir", str(tmp_path)],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    try:
        for line in demo.stdout:
            lines.append(line.rstrip())
            if "homed; auto on" in line:
                break
        (emulator,) = _children(demo.pid)
        time.sleep(1.0)  # a tray under way
        os.kill(emulator, signal.SIGKILL)
        out, _ = demo.communicate(timeout=600)
    finally:
        if demo.poll() is None:
            demo.kill()
    lines += out.splitlines()
    text = "\n".join(lines)
    assert demo.returncode == 0, text[-3000:]
    assert "the emulator process stopped (exit -9): the machine's controller is gone" in text
    assert "the bench world (trays on the belt, supply, their truth) was lost with the process" in text
    assert sum("homed; auto on" in line for line in lines) == 2  # the headless demo homes and starts the new one
    assert "PLC power cycle at" in text and "trays by status: done 2" in text, text[-2500:]
    assert "Traceback" not in text
