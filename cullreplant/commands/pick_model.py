"""`cullreplant pick-model`: the predicted pick success from the paper's response surface (eq. 1).

Speeds are given in m/s as in the paper's tables; the model itself works in mm/s.
"""

from __future__ import annotations

import argparse
import json
import math

from core.errors import UserError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--x-speed", type=float, default=0.23, metavar="M_S", help="X speed while carrying, m/s (default 0.23)")
    parser.add_argument("--z-speed", type=float, default=0.13, metavar="M_S", help="Z speed of the pick, m/s (default 0.13)")
    parser.add_argument("--depth", type=float, default=40.0, metavar="MM", help="picking depth, mm (default 40)")
    parser.add_argument("--moisture", type=float, default=61.0, metavar="PCT", help="substrate moisture, %% (default 61)")
    parser.add_argument("--tray", metavar="SPEC", help="also the emulated machine's cull and replant success for this tray")
    parser.add_argument("--fit", action="store_true", help="print the model's residuals against the paper's Table 4")
    parser.add_argument("--json", action="store_true", help="print JSON")


def _check(name: str, value: float) -> float:
    if not math.isfinite(value) or value <= 0:
        raise UserError(f"{name} must be a positive number, got {value:g}")
    return value


def run(args: argparse.Namespace) -> int:
    from core.pick_model import FACTORS, fit_report, predicted_success_pct

    x_mm_s = _check("--x-speed", args.x_speed) * 1000.0
    z_mm_s = _check("--z-speed", args.z_speed) * 1000.0
    depth = _check("--depth", args.depth)
    if not 0 <= args.moisture <= 100:
        raise UserError(f"--moisture must lie in 0 .. 100 %, got {args.moisture:g}")
    prediction = predicted_success_pct(x_mm_s, z_mm_s, depth, args.moisture)
    result: dict = {
        "x_speed_m_s": args.x_speed,
        "z_speed_m_s": args.z_speed,
        "depth_mm": depth,
        "moisture_pct": args.moisture,
        "success_pct": round(prediction.success_pct, 2),
        "clamped": list(prediction.clamped),
    }
    if args.tray:
        result["tray"] = _tray_figures(args.tray, x_mm_s, z_mm_s, depth, args.moisture)
    if args.fit:
        rows, rms = fit_report()
        result["fit"] = {
            "rms_pct": round(rms, 3),
            "runs": [
                {"run": r.run, "x_speed_m_s": r.x_speed_mm_s / 1000, "z_speed_m_s": r.z_speed_mm_s / 1000, "depth_mm": r.depth_mm,
                 "moisture_pct": r.moisture_pct, "measured_pct": r.measured_pct, "predicted_pct": round(r.predicted_pct, 2),
                 "residual_pct": round(r.residual_pct, 2)}
                for r in rows
            ],
        }
    if args.json:
        print(json.dumps(result, indent=1))
        return 0
    print(f"predicted pick success: {prediction.success_pct:.1f}%  (X {args.x_speed:g} m/s, Z {args.z_speed:g} m/s, "
          f"depth {depth:g} mm, moisture {args.moisture:g} %)")
    ranges = {f.name: f for f in FACTORS}
    for name in prediction.clamped:
        f = ranges[name]
        scale, unit = (1000.0, "m/s") if f.unit == "mm/s" else (1.0, f.unit)
        print(f"note: {name} outside the fitted range {f.low / scale:g} .. {f.high / scale:g} {unit}: clamped to its edge")
    if args.tray:
        t = result["tray"]
        print(f"tray {t['tray']}: cull success {t['cull_pct']:.1f}%, replant success {t['replant_pct']:.1f}%, "
              f"mean substrate breakage {t['breakage_pct']:.1f}% (cell-size factors {t['cull_factor']:.3f} / "
              f"{t['replant_factor']:.3f}{', extrapolated' if t['extrapolated'] else ''})")
    if args.fit:
        print(f"{'run':>3} {'X m/s':>6} {'Z m/s':>6} {'depth':>6} {'moist':>6} {'S meas':>7} {'S model':>8} {'resid':>6}")
        for r in result["fit"]["runs"]:
            print(f"{r['run']:>3} {r['x_speed_m_s']:>6.2f} {r['z_speed_m_s']:>6.2f} {r['depth_mm']:>6.1f} {r['moisture_pct']:>6.1f} "
                  f"{r['measured_pct']:>7.2f} {r['predicted_pct']:>8.2f} {r['residual_pct']:>+6.2f}")
        print(f"RMS residual: {result['fit']['rms_pct']:.2f} points over {len(result['fit']['runs'])} runs of Table 4")
    return 0


def _tray_figures(text: str, x_mm_s: float, z_mm_s: float, depth: float, moisture: float) -> dict:
    from core.pick_model import PickPhysics
    from core.tray import parse_tray_spec

    spec = parse_tray_spec(text)
    physics = PickPhysics(0)
    factors = physics.factors(spec)
    cull = physics.cull_probability(spec, x_mm_s, z_mm_s, depth, moisture)
    replant = physics.replant_probability(spec, x_mm_s, z_mm_s, depth, moisture)
    return {
        "tray": spec.name,
        "cull_pct": round(100 * cull, 2),
        "replant_pct": round(100 * replant, 2),
        "expected_q1_pct": round(100 * cull, 2),
        "expected_q2_pct": round(100 * (1 - cull * (1 - replant)), 2),
        "expected_q_pct": round(100 * cull * replant, 2),
        "breakage_pct": round(factors.breakage_pct, 2),
        "cull_factor": round(factors.cull, 4),
        "replant_factor": round(factors.replant, 4),
        "extrapolated": factors.extrapolated,
    }
