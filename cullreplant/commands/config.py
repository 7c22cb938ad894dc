"""`cullreplant config`: the effective configuration, or a check of one file."""

from __future__ import annotations

import argparse
import json

from core.config import load_config, options
from core.typedconfig import to_dict


def add_arguments(parser: argparse.ArgumentParser) -> None:
    action = parser.add_mutually_exclusive_group(required=True)
    action.add_argument("--show", action="store_true", help="print the effective configuration (defaults + --config FILE)")
    action.add_argument("--check", metavar="FILE", help="validate FILE; exit 0 if it can be used")
    action.add_argument("--options", action="store_true", help="list every option with unit, range and meaning")
    action.add_argument("--markdown", action="store_true", help="print the option reference (docs/configuration.md)")
    parser.add_argument("--config", metavar="FILE", help="with --show: TOML file over the built-in defaults")
    parser.add_argument("--json", action="store_true", help="print JSON instead of TOML")


def run(args: argparse.Namespace) -> int:
    if args.check:
        load_config(args.check)
        print(f"config {args.check}: ok")
        return 0
    if args.markdown:
        from core.config_docs import render_markdown

        print(render_markdown(), end="")
        return 0
    if args.options:
        rows = [info.__dict__ for info in options()]
        if args.json:
            print(json.dumps(rows, indent=1))
            return 0
        for info in options():
            limits = ""
            if info.choices:
                limits = "one of " + ", ".join(str(c) for c in info.choices)
            elif info.min is not None or info.max is not None:
                limits = f"{info.min:g} .. {info.max:g}" if info.min is not None and info.max is not None else ""
            unit = f" {info.unit}" if info.unit else ""
            print(f"{info.key} = {info.default!r}{unit}  [{info.type_name}{'; ' + limits if limits else ''}]  {info.doc}")
        return 0
    config = load_config(args.config)
    print(json.dumps(to_dict(config), indent=1) if args.json else config.to_toml(), end="" if not args.json else "\n")
    return 0
