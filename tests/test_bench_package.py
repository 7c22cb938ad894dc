"""`cullreplant bench` needs no source checkout: the benchmarks are a package of the product and import only it."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _python(code: str, cwd: Path) -> subprocess.CompletedProcess:
    """Python with only the product on its path (not tests/, not the current directory's checkout)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-c", code], cwd=cwd, env=env, capture_output=True, text=True, timeout=120)


def test_every_benchmark_imports_without_the_tests_folder(tmp_path):
    names = sorted(p.stem for p in (ROOT / "bench").glob("bench_*.py"))
    code = ("import sys, importlib\n"
            f"for name in {names!r}:\n"
            "    importlib.import_module('bench.' + name)\n"
            "assert not any(p.rstrip('/').endswith('tests') for p in sys.path), sys.path\n"
            "assert 'plc_rig' not in sys.modules and 'web_rig' not in sys.modules\n"
            "print('ok')\n")
    done = _python(code, tmp_path)
    assert done.returncode == 0 and done.stdout.strip() == "ok", done.stderr


def test_bench_lists_the_package_s_benchmarks(tmp_path):
    done = _python("from cullreplant.cli import main; raise SystemExit(main(['bench', '--list']))", tmp_path)
    assert done.returncode == 0, done.stderr
    listed = {line.split()[0] for line in done.stdout.splitlines() if line.strip()}
    assert {"plc", "host", "web", "bus"} <= listed
