"""The belt drive's speed ramp, shared by the world's belt and the controller's dead reckoning.

A conveyor drive (VFD or stepper driver) ramps to the commanded speed at a set acceleration.
The PLC knows that setting, so it can reckon how far the belt has run since a sensor edge
from its own commands alone; the world moves the real belt by the same law (times its own
small speed error). One function serves both so they cannot drift apart in form.
"""

from __future__ import annotations


def ramp_step(v_mm_s: float, target_mm_s: float, accel_mm_s2: float, dt_s: float) -> tuple[float, float]:
    """Speed after dt_s ramping from v towards target at accel, and the distance run meanwhile (exact)."""
    if dt_s <= 0:
        return v_mm_s, 0.0
    change = target_mm_s - v_mm_s
    reach_s = abs(change) / accel_mm_s2
    if reach_s <= dt_s:
        distance = (v_mm_s + target_mm_s) / 2 * reach_s + target_mm_s * (dt_s - reach_s)
        return target_mm_s, distance
    v_end = v_mm_s + (accel_mm_s2 * dt_s if change > 0 else -accel_mm_s2 * dt_s)
    return v_end, (v_mm_s + v_end) / 2 * dt_s


def stopping_distance_mm(v_mm_s: float, accel_mm_s2: float) -> float:
    return v_mm_s * v_mm_s / (2 * accel_mm_s2)
