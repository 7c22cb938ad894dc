"""`cullreplant conveyor --rules`: the conveyor's rule tables, for the integrator who ports or checks them."""

from __future__ import annotations

import argparse
import json
import textwrap

from cullreplant.commands.common import add_config_option, config_from


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--rules", action="store_true", help="print the rule tables (the default)")
    parser.add_argument("--format", choices=("text", "markdown", "json"), default="text")
    add_config_option(parser)


def run(args: argparse.Namespace) -> int:
    from conveyor.controller import ConveyorController
    from conveyor.rules import table_rows

    config = config_from(args)
    geo = ConveyorController.for_machine(config).geo
    figures = {
        "sensor1_mm": geo.s1_mm,
        "sensor2_mm": geo.s2_mm,
        "tray_length_mm": geo.tray_length_mm,
        "stop_lead_edge_mm": geo.target_lead_mm,
        "creep_from_mm": round(geo.creep_from_mm, 1) if geo.creep_speed_mm_s else None,
        "jam_margin_mm": geo.margin_mm,
        "power_up_window_mm": geo.power_up_window_mm,
    }
    rows = table_rows()
    if args.format == "json":
        print(json.dumps({"figures": figures, "rules": rows}, indent=1))
        return 0
    if args.format == "markdown":
        print("| table | id | when | then | alarm |\n|---|---|---|---|---|")
        for r in rows:
            print(f"| {r['table']} | `{r['id']}` | {r['when']} | {r['then']} | {r['alarm']} |")
        return 0
    print("conveyor rules: every event rule whose condition holds fires, in order; then the first motion rule sets the belt")
    print("in force: " + ", ".join(f"{k} {v:g}" for k, v in figures.items() if v is not None))
    for table in ("event", "motion"):
        print(f"\n{table.upper()} RULES")
        for r in (r for r in rows if r["table"] == table):
            print(f"  {r['id']}" + (f"  -> {r['alarm']}" if r["alarm"] else ""))
            print(textwrap.fill(f"when {r['when']}", 110, initial_indent="      ", subsequent_indent="        "))
            print(textwrap.fill(f"then {r['then']}", 110, initial_indent="      ", subsequent_indent="        "))
    return 0
