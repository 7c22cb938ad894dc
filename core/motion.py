"""The one move-time model: constant-acceleration segments, closed-form in time.

A move from rest to rest is trapezoidal (accelerate, cruise, decelerate) or, when too short
to reach the cruise speed, triangular. A stop decelerates from whatever speed the axis has.
Because every segment is closed-form, the position at any instant is exact however coarse
the scan, which keeps emulated moves identical at every speed factor.

The PLC's axes run these profiles; the host's path planner and the operating-point model
time their legs with `trapezoid_s`, the same formula as a profile's duration, so a plan and
the machine can never disagree on how long a move takes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


def trapezoid_s(distance_mm: float, speed_mm_s: float, accel_mm_s2: float) -> float:
    """Time of a point-to-point move that starts and ends at rest (MotionProfile.trapezoid's duration)."""
    d = abs(distance_mm)
    if d == 0:
        return 0.0
    if d <= speed_mm_s**2 / accel_mm_s2:
        return 2.0 * math.sqrt(d / accel_mm_s2)
    return d / speed_mm_s + speed_mm_s / accel_mm_s2


def xy_move_s(a: tuple[float, float], b: tuple[float, float], speeds_mm_s: tuple[float, float],
              accels_mm_s2: tuple[float, float]) -> float:
    """X and Y moving together from a to b, each its own trapezoid: the longer of the two."""
    return max(trapezoid_s(b[0] - a[0], speeds_mm_s[0], accels_mm_s2[0]), trapezoid_s(b[1] - a[1], speeds_mm_s[1], accels_mm_s2[1]))


@dataclass(frozen=True)
class Segment:
    t0_s: float  # start, relative to the profile's start
    x0_mm: float
    v0_mm_s: float
    a_mm_s2: float


class MotionProfile:
    """Position and velocity against time since the profile started; at rest after `duration_s`."""

    __slots__ = ("segments", "duration_s", "start_mm", "end_mm", "peak_speed_mm_s")

    def __init__(self, segments: list[Segment], duration_s: float, end_mm: float) -> None:
        self.segments = segments
        self.duration_s = duration_s
        self.start_mm = segments[0].x0_mm if segments else end_mm
        self.end_mm = end_mm
        self.peak_speed_mm_s = max((abs(s.v0_mm_s) for s in segments), default=0.0)
        if segments:
            last = segments[-1]
            dt = duration_s - last.t0_s
            self.peak_speed_mm_s = max(self.peak_speed_mm_s, abs(last.v0_mm_s + last.a_mm_s2 * dt))

    @classmethod
    def trapezoid(cls, start_mm: float, end_mm: float, speed_mm_s: float, accel_mm_s2: float) -> MotionProfile:
        if speed_mm_s <= 0 or accel_mm_s2 <= 0:
            raise ValueError("speed and acceleration must be > 0")
        distance = end_mm - start_mm
        d = abs(distance)
        if d == 0:
            return cls([], 0.0, end_mm)
        sign = 1.0 if distance > 0 else -1.0
        ramp_d = speed_mm_s * speed_mm_s / accel_mm_s2  # accelerate plus decelerate
        if d >= ramp_d:
            v = speed_mm_s
            t_ramp = v / accel_mm_s2
            t_cruise = (d - ramp_d) / v
        else:  # triangular: the peak speed is never reached
            v = math.sqrt(d * accel_mm_s2)
            t_ramp = v / accel_mm_s2
            t_cruise = 0.0
        a = sign * accel_mm_s2
        x1 = start_mm + 0.5 * a * t_ramp * t_ramp
        x2 = x1 + sign * v * t_cruise
        segments = [Segment(0.0, start_mm, 0.0, a)]
        if t_cruise > 0:
            segments.append(Segment(t_ramp, x1, sign * v, 0.0))
        segments.append(Segment(t_ramp + t_cruise, x2, sign * v, -a))
        return cls(segments, 2 * t_ramp + t_cruise, end_mm)

    @classmethod
    def stop(cls, start_mm: float, speed_mm_s: float, accel_mm_s2: float) -> MotionProfile:
        """Decelerate from speed_mm_s (signed) to rest."""
        if speed_mm_s == 0:
            return cls([], 0.0, start_mm)
        t = abs(speed_mm_s) / accel_mm_s2
        a = -accel_mm_s2 if speed_mm_s > 0 else accel_mm_s2
        end = start_mm + speed_mm_s * t + 0.5 * a * t * t
        return cls([Segment(0.0, start_mm, speed_mm_s, a)], t, end)

    def _segment(self, t_s: float) -> Segment:
        segments = self.segments
        k = len(segments) - 1
        while k > 0 and t_s < segments[k].t0_s:
            k -= 1
        return segments[k]

    def position(self, t_s: float) -> float:
        if t_s >= self.duration_s or not self.segments:
            return self.end_mm
        if t_s <= 0:
            return self.start_mm
        s = self._segment(t_s)
        dt = t_s - s.t0_s
        return s.x0_mm + s.v0_mm_s * dt + 0.5 * s.a_mm_s2 * dt * dt

    def time_at(self, position_mm: float) -> float:
        """First time the profile reaches position_mm: 0 if it starts there or beyond (in its
        direction of travel), inf if it never gets there. Exact for the monotone moves the
        sequencer issues (a trapezoid or a stop)."""
        sign = 1.0 if self.end_mm >= self.start_mm else -1.0
        if sign * (position_mm - self.start_mm) <= 0:
            return 0.0
        if sign * (position_mm - self.end_mm) > 1e-9:
            return math.inf
        for k, s in enumerate(self.segments):
            t1 = self.segments[k + 1].t0_s if k + 1 < len(self.segments) else self.duration_s
            dt = t1 - s.t0_s
            x1 = s.x0_mm + s.v0_mm_s * dt + 0.5 * s.a_mm_s2 * dt * dt
            if sign * (position_mm - x1) <= 1e-9:
                return s.t0_s + _time_to_cover(position_mm - s.x0_mm, s.v0_mm_s, s.a_mm_s2, dt)
        return self.duration_s

    def velocity(self, t_s: float) -> float:
        if t_s >= self.duration_s or t_s < 0 or not self.segments:
            return 0.0
        s = self._segment(t_s)
        return s.v0_mm_s + s.a_mm_s2 * (t_s - s.t0_s)


def _time_to_cover(d_mm: float, v0_mm_s: float, a_mm_s2: float, limit_s: float) -> float:
    """Least t in 0 .. limit_s with v0 t + a t^2 / 2 = d (the segment does reach d)."""
    if abs(a_mm_s2) < 1e-12:
        return min(limit_s, d_mm / v0_mm_s) if v0_mm_s else limit_s
    disc = v0_mm_s * v0_mm_s + 2.0 * a_mm_s2 * d_mm
    root = math.sqrt(max(0.0, disc))
    candidates = [t for t in ((-v0_mm_s + root) / a_mm_s2, (-v0_mm_s - root) / a_mm_s2) if -1e-12 <= t <= limit_s + 1e-9]
    return max(0.0, min(candidates)) if candidates else limit_s
