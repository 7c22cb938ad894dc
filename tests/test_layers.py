"""Imports flow one way: web -> host -> (classifier, bus clients, contract); core is the base.

scene (the bench renderer) serves the classifier's data sets and the bench camera.

plc_emulator and conveyor are the machine side and must never reach the host or the
dashboard, nor the host reach into the emulator: on a real line they are different boxes.
"""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ["core", "scene", "classifier", "plc_emulator", "conveyor", "host", "web", "cullreplant"]
ALLOWED = {
    "core": set(),
    "scene": {"core"},
    "classifier": {"core", "scene"},
    "conveyor": {"core", "scene"},
    "plc_emulator": {"core", "conveyor"},
    "host": {"core", "classifier"},
    "web": {"core", "host"},
    "cullreplant": set(PACKAGES),
}


def imported_packages(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.add(node.module.split(".")[0])
    return found & set(PACKAGES)


def test_imports_flow_one_way():
    problems = []
    for package in PACKAGES:
        for path in (ROOT / package).rglob("*.py"):
            for target in imported_packages(path) - {package}:
                if target not in ALLOWED[package]:
                    problems.append(f"{path.relative_to(ROOT)} imports {target}")
    assert not problems, "\n".join(problems)
