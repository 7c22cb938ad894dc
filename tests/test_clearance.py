"""The blend rules (core.clearance) over thousands of random moves: whenever a rule lets a move start,
the jaw and its load stay inside the envelope along the whole of both profiles (sampled every
0.5 ms), and the rule is tight: the time solved for (the cycle model's) is when the per-scan
predicate (the gantry's interlock) first says yes."""

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from core.clearance import Clearances, Underway, Zone, xy_start_after_s, xy_start_problem, z_start_after_s, z_start_problem
from core.motion import MotionProfile

DT_S = 0.0005
MANY = settings(max_examples=2000, deadline=None)


@st.composite
def setups(draw):
    top = draw(st.floats(200.0, 320.0))
    clearances = Clearances(top, draw(st.floats(0.0, 30.0)), draw(st.floats(0.0, 15.0)), draw(st.floats(0.0, 40.0)))
    carrying = draw(st.booleans())
    half = draw(st.floats(5.0, 40.0))
    zone = Zone(draw(st.floats(200.0, 1200.0)), draw(st.floats(50.0, 450.0)), half, half, top + draw(st.floats(0.0, 10.0)))
    envelope = clearances.envelope(carrying, (zone,))
    accel = (draw(st.floats(500.0, 10000.0)), draw(st.floats(500.0, 10000.0)), draw(st.floats(500.0, 8000.0)))
    speeds = (draw(st.floats(50.0, 1500.0)), draw(st.floats(50.0, 1500.0)), draw(st.floats(50.0, 500.0)))
    offset = (draw(st.floats(-half, half)), draw(st.floats(-half, half)))
    far = (draw(st.floats(-600.0, 600.0)), draw(st.floats(-300.0, 300.0)))
    return envelope, zone, accel, speeds, offset, far


def sampled_ok(envelope, z_of, xy_of, moving, end_s) -> bool:
    for k in range(int(end_s / DT_S) + 2):
        t = k * DT_S
        x, y = xy_of(t)
        if not envelope.allows(x, y, z_of(t), moving(t)):
            return False
    return True


@MANY
@given(setups(), st.floats(0.0, 1.0))
def test_xy_may_start_while_z_rises_only_where_the_envelope_holds(setup, depth_share):
    envelope, zone, accel, speeds, offset, far = setup
    bottom = zone.top_z_mm - envelope.hang_mm + 5.0 + depth_share * 50.0  # the load still in the cell
    travel = min(envelope.floor_z_mm, zone.top_z_mm - envelope.hang_mm) - 2.0
    z = MotionProfile.trapezoid(bottom, travel, speeds[2], accel[2])
    x0, y0 = zone.x_mm + offset[0], zone.y_mm + offset[1]
    x = MotionProfile.trapezoid(x0, x0 + far[0], speeds[0], accel[0]) if far[0] else MotionProfile([], 0.0, x0)
    y = MotionProfile.trapezoid(y0, y0 + far[1], speeds[1], accel[1]) if far[1] else MotionProfile([], 0.0, y0)
    d = xy_start_after_s(envelope, z, x, y, zone)
    moving_s = max(x.duration_s, y.duration_s)
    assert sampled_ok(envelope, z.position, lambda t: (x.position(t - d), y.position(t - d)),
                      lambda t: d <= t < d + moving_s, d + moving_s)
    # the gantry's predicate agrees: yes at d (to within a step of the sampling), no a scan before
    if d < z.duration_s:
        assert xy_start_problem(envelope, Underway(z.position(d + 1e-6), z, d + 1e-6), x, y, zone) is None
    if d > 0.01:
        assert xy_start_problem(envelope, Underway(z.position(d - 0.01), z, d - 0.01), x, y, zone) is not None


@MANY
@given(setups(), st.floats(0.0, 1.0))
def test_z_may_start_down_before_xy_stops_only_where_the_envelope_holds(setup, depth_share):
    envelope, zone, accel, speeds, offset, far = setup
    travel = min(envelope.floor_z_mm, zone.top_z_mm - envelope.hang_mm) - 2.0
    bottom = zone.top_z_mm - envelope.hang_mm + 5.0 + depth_share * 50.0
    z = MotionProfile.trapezoid(travel, bottom, speeds[2], accel[2])
    x1, y1 = zone.x_mm + offset[0], zone.y_mm + offset[1]
    x = MotionProfile.trapezoid(x1 - far[0], x1, speeds[0], accel[0]) if far[0] else MotionProfile([], 0.0, x1)
    y = MotionProfile.trapezoid(y1 - far[1], y1, speeds[1], accel[1]) if far[1] else MotionProfile([], 0.0, y1)
    d = z_start_after_s(envelope, z, x, y, zone)
    moving_s = max(x.duration_s, y.duration_s)
    assert sampled_ok(envelope, lambda t: z.position(t - d) if t >= d else travel,
                      lambda t: (x.position(t), y.position(t)), lambda t: t < moving_s, moving_s + 0.01)
    if d < moving_s:
        at = d + 1e-6
        ux, uy = Underway(x.position(at), x, at), Underway(y.position(at), y, at)
        assert z_start_problem(envelope, z, ux, uy, zone) is None
    if d > 0.01:
        at = d - 0.01
        ux, uy = Underway(x.position(at), x, at), Underway(y.position(at), y, at)
        assert z_start_problem(envelope, z, ux, uy, zone) is not None


@MANY
@given(st.floats(-500, 500), st.floats(-500, 500), st.floats(1, 3000), st.floats(10, 20000), st.floats(0, 1))
def test_time_at_inverts_the_profile(start, distance, speed, accel, share):
    p = MotionProfile.trapezoid(start, start + distance, speed, accel)
    target = start + share * distance
    t = p.time_at(target)
    assert math.isfinite(t) and 0 <= t <= p.duration_s + 1e-9
    assert abs(p.position(t) - target) < 1e-6 * max(1.0, abs(distance))
    if t > 1e-3:
        before = p.position(t - 1e-3)
        assert (before - target) * (p.end_mm - p.start_mm) <= 1e-9  # not reached earlier
