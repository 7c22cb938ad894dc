"""Axes: trapezoidal and triangular profiles, steps and mm, soft limits, homing, faults."""

import math

import pytest

from core.config import load_config
from core.motion import MotionProfile
from plc_emulator.axis import SEARCH_STROKES, Axis, AxisRefused
from plc_emulator.drive import BeltModule
from plc_emulator.gantry import Gantry, InterlockRefused

SCAN_S = 0.01


def make_axis(name="x", start_mm=300.0, **changes):
    cfg = getattr(load_config(overrides={"axes": {name: changes}} if changes else None).axes, name)
    return Axis(name, cfg, BeltModule(name, cfg, start_mm))


def run(axis, t0=0.0, limit_s=200.0):
    """Scan until the axis is idle or alarms; returns (time, alarm)."""
    t = t0
    while t < t0 + limit_s:
        t += SCAN_S
        alarm = axis.update(t)
        if alarm or not axis.busy:
            return t, alarm
    raise AssertionError("axis never settled")


def home(axis):
    axis.start_homing(0.0)
    t, alarm = run(axis)
    assert alarm is None and axis.homed
    return t


def test_trapezoid_cruises_and_short_moves_are_triangular():
    long = MotionProfile.trapezoid(0.0, 500.0, 200.0, 1000.0)
    assert long.duration_s == pytest.approx(500 / 200 + 200 / 1000)
    assert long.velocity(1.0) == pytest.approx(200.0) and long.peak_speed_mm_s == pytest.approx(200.0)
    short = MotionProfile.trapezoid(10.0, 0.0, 200.0, 1000.0)  # 10 mm cannot reach 200 mm/s
    assert short.duration_s == pytest.approx(2 * math.sqrt(10 / 1000))
    assert short.peak_speed_mm_s == pytest.approx(math.sqrt(10 * 1000)) and short.peak_speed_mm_s < 200
    for profile, start, end in ((long, 0.0, 500.0), (short, 10.0, 0.0)):
        ts = [profile.duration_s * k / 200 for k in range(201)]
        xs = [profile.position(t) for t in ts]
        assert xs[0] == start and xs[-1] == end
        steps = [b - a for a, b in zip(xs, xs[1:], strict=False)]
        assert all(s * (end - start) >= 0 for s in steps)  # monotone, no overshoot
        assert max(abs(s) for s in steps) <= profile.peak_speed_mm_s * profile.duration_s / 200 + 1e-9


def test_stop_decelerates_from_any_speed():
    stop = MotionProfile.stop(100.0, -300.0, 3000.0)
    assert stop.duration_s == pytest.approx(0.1)
    assert stop.end_mm == pytest.approx(100.0 - 300 * 0.1 / 2)


def test_position_is_counted_in_steps_of_the_configured_drive():
    axis = make_axis("x", microsteps=8, mm_per_rev=40.0)
    assert axis.steps_per_mm == pytest.approx(200 * 8 / 40)
    home(axis)
    axis.move_to(123.456, 500.0, 100.0)
    run(axis, 100.0)
    assert axis.steps == round(123.456 * 40)
    assert axis.mm == pytest.approx(axis.steps / 40)
    assert axis.drive.true_mm == pytest.approx(axis.mm, abs=0.1)


def test_soft_limits_refuse_before_any_pulse():
    axis = make_axis("y")
    home(axis)
    before = axis.drive.true_mm
    for target in (-0.5, 500.5):
        with pytest.raises(AxisRefused, match="outside the stroke 0 .. 500"):
            axis.move_to(target, 100.0, 50.0)
    assert not axis.busy and axis.drive.true_mm == before and axis.alarm is None


def test_moves_need_homing():
    axis = make_axis("x")
    with pytest.raises(AxisRefused, match="not homed"):
        axis.move_to(10.0, 100.0, 0.0)


@pytest.mark.parametrize("start_mm", [0.0, 3.0, 250.0, 449.0])
def test_homing_finds_the_switch_and_zeroes_there(start_mm):
    axis = make_axis("z", start_mm=start_mm)
    home(axis)
    assert axis.steps == 0
    # the zero is the switch's trip point to within one scan of slow re-approach
    assert -axis.cfg.home_slow_speed_mm_s * SCAN_S - 0.01 <= axis.drive.true_mm <= 0.0
    assert axis.drive.home_switch


def test_homing_fails_after_one_and_a_half_strokes_with_a_dead_switch():
    axis = make_axis("x", start_mm=1600.0)
    axis.drive.home_switch_fault = False
    axis.start_homing(0.0)
    t, alarm = run(axis, limit_s=100)
    assert alarm == "X_HOMING_FAILED" and not axis.homed
    # the search was bounded: 1.5 x stroke at home speed plus its ramps, not more
    assert t <= SEARCH_STROKES * axis.cfg.stroke_mm / axis.cfg.home_speed_mm_s + 1.0


def test_homing_fails_with_a_stuck_switch():
    axis = make_axis("y", start_mm=100.0)
    axis.drive.home_switch_fault = True
    axis.start_homing(0.0)
    _t, alarm = run(axis)
    assert alarm == "Y_HOMING_FAILED"


def test_a_stalled_carriage_times_out_and_loses_its_home():
    axis = make_axis("x", start_mm=10.0)
    t0 = home(axis)
    axis.drive.stalled = True
    axis.move_to(200.0, 600.0, t0)
    t, alarm = run(axis, t0)
    assert alarm == "X_MOVE_TIMEOUT" and not axis.homed
    planned = MotionProfile.trapezoid(0, 200, 600, axis.cfg.accel_mm_s2).duration_s
    assert t == pytest.approx(t0 + planned + axis.cfg.move_timeout_s, abs=2 * SCAN_S)


def test_missed_steps_trip_the_closed_loop_driver():
    axis = make_axis("y", start_mm=10.0)
    t0 = home(axis)
    axis.drive.inject_missed_steps(400)
    axis.move_to(300.0, 600.0, t0)
    _t, alarm = run(axis, t0)
    assert alarm == "Y_MISSED_STEPS" and not axis.homed
    axis.reset()
    assert axis.alarm is None and not axis.homed


def test_hard_limit_switch_stops_the_axis():
    axis = make_axis("z", start_mm=10.0)
    t0 = home(axis)
    axis.drive.limit_switch_fault = True  # a switch reading 'hit' (or a carriage past the stroke)
    axis.move_to(100.0, 300.0, t0)
    _t, alarm = run(axis, t0)
    assert alarm == "Z_HARD_LIMIT" and not axis.homed and not axis.busy


def test_one_axis_class_three_configurations():
    cfg = load_config()
    g = Gantry(cfg.axes, cfg.jaw, {"x": 1.0, "y": 1.0, "z": 1.0})
    assert {type(a) for a in g.axes.values()} == {Axis}
    assert [a.cfg.stroke_mm for a in g.axes.values()] == [1700, 500, 450]
    assert g.z.steps_per_mm == pytest.approx(200 * 16 / 40) and g.x.steps_per_mm == pytest.approx(200 * 16 / 60)


def test_gantry_refuses_xy_below_the_travel_plane():
    cfg = load_config()
    g = Gantry(cfg.axes, cfg.jaw, {"x": 1.0, "y": 1.0, "z": 1.0})
    t = 0.0
    g.start_homing_z(t)
    while g.busy:
        t += SCAN_S
        g.update(t)
    g.start_homing_xy(t)
    while g.busy:
        t += SCAN_S
        g.update(t)
    g.move_z(200.0, 300.0, t)
    with pytest.raises(InterlockRefused, match="still moving"):
        g.move_xy(100.0, 100.0, (500.0, 500.0), 150.0, t)
    while g.busy:
        t += SCAN_S
        g.update(t)
    with pytest.raises(InterlockRefused, match="below the travel plane 150.00"):
        g.move_xy(100.0, 100.0, (500.0, 500.0), 150.0, t)
    assert (g.x.mm, g.y.mm) == (0.0, 0.0)
    g.move_xy(100.0, 100.0, (500.0, 500.0), 250.0, t)
    assert g.x.busy and g.y.busy
