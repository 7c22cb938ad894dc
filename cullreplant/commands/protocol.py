"""`cullreplant protocol`: the bus contract (point map) as JSON, Markdown (docs/protocol.md) or a CANopen EDS."""

from __future__ import annotations

import argparse
import json

from cullreplant.commands.common import add_config_option, config_from


def add_arguments(parser: argparse.ArgumentParser) -> None:
    output = parser.add_mutually_exclusive_group(required=True)
    output.add_argument("--json", action="store_true", help="the point map as JSON (integrators' scripts read its keys)")
    output.add_argument("--markdown", action="store_true", help="the integrators' manual (docs/protocol.md)")
    output.add_argument("--eds", action="store_true", help="the CANopen EDS file (core/contract/cullreplant.eds)")
    add_config_option(parser)


def run(args: argparse.Namespace) -> int:
    if args.eds:
        from core.contract.eds import render_eds

        print(render_eds(), end="")
        return 0
    config = config_from(args)
    if args.markdown:
        from core.contract.docs import render_markdown

        print(render_markdown(config.bus), end="")
        return 0
    from core.contract.points import contract

    print(json.dumps(contract(config.bus.word_order, config.bus.unit_id), indent=1))
    return 0
