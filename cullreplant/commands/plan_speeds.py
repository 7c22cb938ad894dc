"""`cullreplant plan-speeds`: the X/Z speeds and picking depth with the most good replacements per hour,
beside the paper's optimum (core.operating_point: eq. 1, the cycle-time model, the retry loop).

Figures are predictions of the model for this machine's configuration (motion, supply order,
verify rounds); `cullreplant demo` and bench/bench_speed.py measure them on the emulator.
"""

from __future__ import annotations

import argparse
import json
import math

from core.errors import UserError

COLUMNS = (
    ("x_speed_mm_s", "X speed mm/s", "{:.0f}"),
    ("z_speed_mm_s", "Z speed mm/s", "{:.0f}"),
    ("depth_mm", "depth mm", "{:.0f}"),
    ("success_pct", "pick success % (eq. 1)", "{:.2f}"),
    ("cycle_s", "cycle s", "{:.2f}"),
    ("first_pass_q_pct", "first-pass Q %", "{:.2f}"),
    ("verified_q_pct", "Q after verification %", "{:.2f}"),
    ("good_per_hour", "good replacements / h", "{:.0f}"),
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from cullreplant.commands.common import add_config_option

    parser.add_argument("--tray", required=True, metavar="SPEC", help="tray spec: preset hole count or ROWSxCOLS")
    parser.add_argument("--moisture", type=float, metavar="PCT", help="substrate moisture, %% (default pick.substrate_moisture_pct)")
    parser.add_argument("--q-floor", type=float, metavar="PCT",
                        help="least first-pass Q, %% (default: the paper's machine's Q at its optimum, one pick per "
                             "plug and per seedling, less 2 points)")
    parser.add_argument("--reimage-s", type=float, default=None, metavar="S", help="seconds of one re-image (default 1.5)")
    add_config_option(parser)
    parser.add_argument("--json", action="store_true", help="print JSON")


def run(args: argparse.Namespace) -> int:
    from core.operating_point import DEFAULT_REIMAGE_S, OperatingPointModel
    from core.tray import TraySpecError
    from cullreplant.commands.common import config_from

    config = config_from(args)
    try:
        spec = config.tray.tray_spec(args.tray)
    except TraySpecError as exc:
        raise UserError(f"--tray {args.tray}: {exc}") from None
    if args.moisture is not None and not (math.isfinite(args.moisture) and 0 <= args.moisture <= 100):
        raise UserError(f"--moisture must lie in 0 .. 100 %, got {args.moisture:g}")
    if args.q_floor is not None and not 0 <= args.q_floor <= 100:
        raise UserError(f"--q-floor must lie in 0 .. 100 %, got {args.q_floor:g}")
    reimage = DEFAULT_REIMAGE_S if args.reimage_s is None else args.reimage_s
    if not (math.isfinite(reimage) and reimage >= 0):
        raise UserError(f"--reimage-s must be >= 0, got {reimage:g}")
    plan = OperatingPointModel(config, spec, args.moisture, reimage_s=reimage).best(args.q_floor)
    if args.json:
        print(json.dumps(plan.as_dict(), indent=1))
        return 0
    print(f"tray {plan.spec}, moisture {plan.best.moisture_pct:g} %, motion {config.plc.motion}, "
          f"supply {config.cull.supply_order}, {config.cull.verify_rounds} verify rounds, "
          f"first-pass Q floor {plan.q_floor_pct:.2f} %")
    print(f"  the floor: {plan.q_floor_basis}")
    print(f"{'':26s}{'paper optimum':>15s}{'best':>12s}")
    for key, label, fmt in COLUMNS:
        print(f"{label:26s}{fmt.format(getattr(plan.paper, key)):>15s}{fmt.format(getattr(plan.best, key)):>12s}")
    print(f"good replacements per hour: {plan.gain:.3f} x the paper optimum's")
    if plan.at_range_edge:
        print(f"at the edge of the paper's measured range: {', '.join(plan.at_range_edge)} (the optimum may lie beyond)")
    for note in plan.notes:
        print(note)
    return 0
