"""`cullreplant bench`: run the benchmarks of the `bench` package and print their figures.

The package is installed with the product (a wheel carries it), so no source checkout is needed.

Speed and memory targets are measured here, never asserted in tests: the machines are shared.
"""

from __future__ import annotations

import argparse
import importlib
import inspect
import json
import sys
import time
from pathlib import Path

from core.errors import UserError


def bench_dir() -> Path:
    """Where the installed `bench` package lies."""
    try:
        package = importlib.import_module("bench")
    except ImportError as exc:
        raise UserError(f"the bench package is not installed ({exc}): reinstall cullreplant") from None
    return Path(package.__file__).resolve().parent


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("names", nargs="*", metavar="NAME", help="benchmarks to run (default: all); see --list")
    parser.add_argument("--list", action="store_true", help="list the benchmarks")
    parser.add_argument("--quick", action="store_true", help="fewer repetitions (a smoke run)")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    parser.add_argument("--trays", type=int, default=None, metavar="N", help="trays to run (benchmarks that take it: chaos)")
    parser.add_argument("--seed", type=int, default=None, metavar="S", help="random seed (benchmarks that take it: chaos)")


def discover() -> dict[str, Path]:
    return {p.stem.removeprefix("bench_"): p for p in sorted(bench_dir().glob("bench_*.py"))}


def run(args: argparse.Namespace) -> int:
    found = discover()
    if args.list:
        for name, path in found.items():
            print(f"{name:24} bench/{path.name}")
        return 0
    names = args.names or list(found)
    unknown = [n for n in names if n not in found]
    if unknown:
        raise UserError(f"unknown benchmark {unknown[0]!r}; known: {', '.join(found) or 'none yet'}")
    results = {}
    failed = False
    for name in names:
        module = importlib.import_module(f"bench.bench_{name}")
        started = time.perf_counter()
        accepted = inspect.signature(module.run).parameters
        options = {k: v for k in ("trays", "seed") if (v := getattr(args, k, None)) is not None and k in accepted}
        figures = module.run(quick=args.quick, **options)
        failed |= figures.get("ok") is False  # a benchmark with checks (chaos) says whether they held
        figures["wall_s"] = round(time.perf_counter() - started, 3)
        results[name] = figures
        if not args.json:
            print(f"== {name}")
            for key, value in figures.items():
                print(f"  {key}: {value}")
            sys.stdout.flush()
    if args.json:
        print(json.dumps(results, indent=1))
    return 1 if failed else 0
