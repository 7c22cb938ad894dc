"""`cullreplant bench`: run the benchmarks under bench/ (from a source checkout) and print their figures.

Speed and memory targets are measured here, never asserted in tests: the machines are shared.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
import time
from pathlib import Path

from core.errors import UserError

BENCH_DIR = Path(__file__).resolve().parents[2] / "bench"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("names", nargs="*", metavar="NAME", help="benchmarks to run (default: all); see --list")
    parser.add_argument("--list", action="store_true", help="list the benchmarks")
    parser.add_argument("--quick", action="store_true", help="fewer repetitions (a smoke run)")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")


def discover() -> dict[str, Path]:
    if not BENCH_DIR.is_dir():
        raise UserError(f"no bench/ folder at {BENCH_DIR}: benchmarks run from a source checkout")
    return {p.stem.removeprefix("bench_"): p for p in sorted(BENCH_DIR.glob("bench_*.py"))}


def run(args: argparse.Namespace) -> int:
    found = discover()
    if args.list:
        for name, path in found.items():
            print(f"{name:24} {path.relative_to(BENCH_DIR.parent)}")
        return 0
    names = args.names or list(found)
    unknown = [n for n in names if n not in found]
    if unknown:
        raise UserError(f"unknown benchmark {unknown[0]!r}; known: {', '.join(found) or 'none yet'}")
    results = {}
    for name in names:
        spec = importlib.util.spec_from_file_location(f"bench_{name}", found[name])
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        started = time.perf_counter()
        figures = module.run(quick=args.quick)
        figures["wall_s"] = round(time.perf_counter() - started, 3)
        results[name] = figures
        if not args.json:
            print(f"== {name}")
            for key, value in figures.items():
                print(f"  {key}: {value}")
            sys.stdout.flush()
    if args.json:
        print(json.dumps(results, indent=1))
    return 0
