"""One axis as the PLC drives it: a step counter, trapezoidal moves, soft limits, homing, watchdogs.

X, Y and Z are three instances of this class with their own AxisConfig; nothing here knows
which axis it is beyond its name (used for alarm names: X_MOVE_TIMEOUT ...).

Homing (after grbl): if the home switch is already on, move off it first; fast search
towards home at home_speed for at most 1.5 x stroke; back off home_backoff_mm; re-approach
at home_slow_speed and take the trip point as zero. The switch is read once per scan, so
the zero is good to one scan of slow travel (0.05 mm at 5 mm/s and 10 ms).
"""

from __future__ import annotations

from core.clearance import Underway
from core.config import AxisConfig
from core.motion import MotionProfile
from plc_emulator.drive import BeltModule

SEARCH_STROKES = 1.5


class AxisRefused(Exception):
    """A move the axis will not start; the message says why (soft limit, not homed, busy)."""


class Axis:
    __slots__ = ("name", "cfg", "drive", "steps_per_mm", "steps", "homed", "alarm", "mode", "_profile", "_t0",
                 "_deadline_s", "moves_started", "ended_s", "_last_update_s")

    IDLE = "idle"
    MOVE = "move"
    STOPPING = "stopping"

    def __init__(self, name: str, cfg: AxisConfig, drive: BeltModule) -> None:
        self.name = name
        self.cfg = cfg
        self.drive = drive
        self.steps_per_mm = cfg.steps_per_mm
        self.steps = 0  # the PLC's step counter; meaningful only once homed
        self.homed = False
        self.alarm: str | None = None  # latched alarm name of this axis
        self.mode = self.IDLE  # idle, move, stopping, or a homing phase
        self._profile: MotionProfile | None = None
        self._t0 = 0.0
        self._deadline_s = 0.0
        self.moves_started = 0
        self.ended_s = 0.0  # when the last move ended: its profile's end, or the scan that found it in position later
        self._last_update_s = 0.0
        drive.sync_counter(self.steps)

    # ---- what the logic reads ------------------------------------------------------------
    @property
    def mm(self) -> float:
        return self.steps / self.steps_per_mm

    @property
    def busy(self) -> bool:
        return self.mode != self.IDLE

    def velocity(self, now_s: float) -> float:
        return self._profile.velocity(now_s - self._t0) if self._profile is not None else 0.0

    def underway(self, now_s: float) -> Underway:
        """The rest of the move in hand, seen from now (for the blend rules)."""
        if self._profile is None:
            return Underway(self.mm)
        return Underway(self.mm, self._profile, now_s - self._t0)

    def plan(self, target_mm: float, speed_mm_s: float) -> MotionProfile:
        """The profile move_to would run from here (move_to runs exactly this)."""
        speed = min(speed_mm_s, self.cfg.max_speed_mm_s)
        return MotionProfile.trapezoid(self.mm, target_mm, speed, self.cfg.accel_mm_s2)

    def target_problem(self, target_mm: float) -> str | None:
        """Why a move to target_mm would be refused (None: it would start)."""
        if self.alarm:
            return f"{self.name.upper()} axis alarm {self.alarm} is active"
        if not self.homed:
            return f"{self.name.upper()} axis is not homed"
        if not 0.0 <= target_mm <= self.cfg.stroke_mm:
            return f"{self.name.upper()} target {target_mm:.2f} mm is outside the stroke 0 .. {self.cfg.stroke_mm:g} mm"
        return None

    # ---- commands ------------------------------------------------------------------------
    def move_to(self, target_mm: float, speed_mm_s: float, now_s: float) -> None:
        """Start a move; refused before any pulse if outside the soft limits, not homed or already moving."""
        problem = self.target_problem(target_mm)
        if problem is None and self.busy:
            problem = f"{self.name.upper()} axis is still moving"
        if problem:
            raise AxisRefused(problem)
        if abs(target_mm - self.mm) < 0.5 / self.steps_per_mm:
            return  # already there: nothing to move
        self._start(self.plan(target_mm, speed_mm_s), self.MOVE, now_s)
        self.moves_started += 1

    def stop(self, now_s: float) -> None:
        """Controlled stop: decelerate from the present speed (watchdog, alarms, pause-by-stop)."""
        if self._profile is None:
            self.mode = self.IDLE
            return
        v = self.velocity(now_s)
        self._start(MotionProfile.stop(self.mm, v, self.cfg.accel_mm_s2), self.STOPPING, now_s)

    def halt(self) -> None:
        """Immediate stop (e-stop): no further pulse; the carriage stays where it is."""
        self._profile = None
        self.mode = self.IDLE

    def start_homing(self, now_s: float) -> None:
        self.alarm = None
        self.drive.clear_driver_alarm()
        self.homed = False
        self.steps = 0
        self.drive.sync_counter(0)
        if self.drive.home_switch:
            self._phase("home_clear", +2 * self.cfg.home_backoff_mm, self.cfg.home_speed_mm_s, now_s)
        else:
            self._phase("home_seek", -SEARCH_STROKES * self.cfg.stroke_mm, self.cfg.home_speed_mm_s, now_s)

    def reset(self) -> None:
        """Clear this axis' alarm after an operator reset (homing is still needed if position was lost)."""
        self.alarm = None
        self.drive.clear_driver_alarm()
        self.halt()

    # ---- the scan ------------------------------------------------------------------------
    def update(self, now_s: float) -> str | None:
        """Advance one scan; returns the name of an alarm raised in this scan, if any."""
        drive = self.drive
        if drive.driver_alarm and self.alarm is None:
            return self._fault("MISSED_STEPS")
        profile = self._profile
        if profile is None:
            return None
        t = now_s - self._t0
        last_update_s, self._last_update_s = self._last_update_s, now_s
        self.steps = round(profile.position(t) * self.steps_per_mm)
        drive.drive_to(self.steps)
        mode = self.mode
        if drive.limit_switch and mode in (self.MOVE, self.STOPPING):
            return self._fault("HARD_LIMIT")
        if mode.startswith("home_"):
            return self._homing(t, now_s)
        if t >= profile.duration_s:
            if drive.in_position:
                end_s = self._t0 + profile.duration_s
                self.ended_s = end_s if last_update_s < end_s else now_s
                self._profile = None
                self.mode = self.IDLE
            elif now_s > self._deadline_s:
                return self._fault("MOVE_TIMEOUT")
        return None

    # ---- homing phases ---------------------------------------------------------------------
    def _homing(self, t: float, now_s: float) -> str | None:
        drive = self.drive
        mode = self.mode
        finished = t >= self._profile.duration_s
        if mode == "home_clear":
            if not drive.home_switch:
                self._phase("home_seek", -SEARCH_STROKES * self.cfg.stroke_mm, self.cfg.home_speed_mm_s, now_s)
            elif finished:
                return self._fault("HOMING_FAILED")
        elif mode == "home_seek":
            if drive.home_switch:
                v = self.velocity(now_s)
                self._start(MotionProfile.stop(self.mm, v, self.cfg.accel_mm_s2), "home_seek_stop", now_s)
            elif finished:
                return self._fault("HOMING_FAILED")
        elif mode == "home_seek_stop":
            if finished:
                self._phase("home_backoff", +self.cfg.home_backoff_mm, self.cfg.home_speed_mm_s, now_s)
        elif mode == "home_backoff":
            if finished:
                if drive.home_switch:  # still on after backing off: stuck switch
                    return self._fault("HOMING_FAILED")
                self._phase("home_approach", -2 * self.cfg.home_backoff_mm, self.cfg.home_slow_speed_mm_s, now_s)
        elif mode == "home_approach":
            if drive.home_switch:
                self._profile = None
                self.mode = self.IDLE
                self.steps = 0
                drive.sync_counter(0)
                self.homed = True
            elif finished:
                return self._fault("HOMING_FAILED")
        return None

    def _phase(self, mode: str, distance_mm: float, speed_mm_s: float, now_s: float) -> None:
        self._start(MotionProfile.trapezoid(self.mm, self.mm + distance_mm, speed_mm_s, self.cfg.accel_mm_s2), mode, now_s)

    def _start(self, profile: MotionProfile, mode: str, now_s: float) -> None:
        self._profile = profile
        self._t0 = now_s
        self._deadline_s = now_s + profile.duration_s + self.cfg.move_timeout_s
        self.mode = mode

    def _fault(self, kind: str) -> str:
        self.alarm = f"{self.name.upper()}_{kind}"
        self.halt()
        if kind != "SOFT_LIMIT":
            self.homed = False
        return self.alarm
