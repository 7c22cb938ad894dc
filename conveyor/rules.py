"""The conveyor's rules as data: condition -> action, read top to bottom every scan.

After Du, Gao & Si (IEEE Access 2023): a tray seen by sensor 1 triggers the camera while the
belt keeps running; sensor 2 stops the belt with the tray at the work station; when the job
is done the belt runs, the tray leaves and the next one follows. Around that the table adds
what a line needs to be left alone: jams (a sensor not reached or not cleared after the belt
has run the expected distance plus a margin), sensors stuck on or dead, and power-up with
trays already on the belt (they were never imaged, so they run out unworked).

Two tables. EVENT_RULES: every row whose condition holds fires, in order, updating the
controller's memory (conveyor/tracking.py). MOTION_RULES: the first row that holds sets the
belt command. `cullreplant conveyor --rules` prints both; an integrator porting this to a
real PLC reads them as the program. While an alarm is latched no event rule runs: the belt
stays off until the alarm is reset, and the reset re-syncs as at power-up.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from conveyor.tracking import FLOOR_SPEED_MM_S, PROFILE_DECEL_SHARE, Memory, ScanContext, Track

Condition = Callable[[Memory, ScanContext], bool]
Action = Callable[[Memory, ScanContext], None]


@dataclass(frozen=True)
class Rule:
    id: str
    when: str
    then: str
    alarm: str | None
    condition: Condition
    action: Action


@dataclass(frozen=True)
class MotionRule:
    id: str
    when: str
    then: str
    condition: Condition
    command: Callable[[Memory, ScanContext], float]  # belt speed; 0 = belt off


# --- conditions -------------------------------------------------------------------------

def _not_synced(m: Memory, c: ScanContext) -> bool:
    return not m.synced


def _s1_rose(m: Memory, c: ScanContext) -> bool:
    return c.rose(1)


def _s1_fell_tracked(m: Memory, c: ScanContext) -> bool:
    return c.fell(1) and any(not t.s1_cleared for t in m.between)


def _head_due(m: Memory, c: ScanContext) -> bool:
    """Sensor 2 rose and the head tray is where a tray meeting sensor 2 should be."""
    head = m.head
    return (
        c.rose(2)
        and m.station is None
        and head is not None
        and head.lead_mm(c.odo_mm) >= c.geo.s2_mm - c.geo.arrival_tolerance_mm
    )


def _head_due_with_s1_held(m: Memory, c: ScanContext) -> bool:
    return _head_due(m, c) and not m.head.s1_cleared and c.s1_on and c.geo.sensor1_check_possible


def _unknown_at_s2(m: Memory, c: ScanContext) -> bool:
    return c.rose(2) and m.station is None and not _head_due(m, c)


def _unknown_at_s2_in_window(m: Memory, c: ScanContext) -> bool:
    return _unknown_at_s2(m, c) and c.odo_mm <= m.window_end_odo_mm


def _unknown_at_s2_after_window(m: Memory, c: ScanContext) -> bool:
    return _unknown_at_s2(m, c) and c.odo_mm > m.window_end_odo_mm


def _phase(*phases: str) -> Condition:
    def condition(m: Memory, c: ScanContext) -> bool:
        return m.station is not None and m.station.phase in phases

    return condition


def _stopped_at_target(m: Memory, c: ScanContext) -> bool:
    return _phase("stopping")(m, c) and m.stop_commanded and c.belt.v_mm_s <= 1e-9


def _job_done_low_at_station(m: Memory, c: ScanContext) -> bool:
    return _phase("at_station")(m, c) and not c.job_done


def _job_done_armed(m: Memory, c: ScanContext) -> bool:
    return _phase("at_station")(m, c) and m.job_done_armed and c.job_done


def _s2_fell_in(*phases: str) -> Condition:
    def condition(m: Memory, c: ScanContext) -> bool:
        return c.fell(2) and _phase(*phases)(m, c)

    return condition


def _s2_fell_after_suspect(m: Memory, c: ScanContext) -> bool:
    return _s2_fell_in("purging")(m, c) and m.station.suspect


def _head_overdue(m: Memory, c: ScanContext) -> bool:
    head = m.head
    return head is not None and head.lead_mm(c.odo_mm) > c.geo.s2_mm + c.geo.margin_mm


def _not_cleared(*phases: str) -> Condition:
    """The tray at sensor 2 should have cleared it: its reckoned trailing edge is a margin past the beam."""

    def condition(m: Memory, c: ScanContext) -> bool:
        if not (c.s2_on and _phase(*phases)(m, c)):
            return False
        return m.station.lead_mm(c.odo_mm) - c.geo.tray_length_mm > c.geo.s2_mm + c.geo.margin_mm

    return condition


def _stalled(m: Memory, c: ScanContext) -> bool:
    return m.stall_since_s is not None and c.now_s - m.stall_since_s >= c.geo.stall_timeout_s


# --- actions ----------------------------------------------------------------------------

def _sync(m: Memory, c: ScanContext) -> None:
    m.synced = True
    m.between.clear()
    m.station = None
    m.window_end_odo_mm = c.odo_mm + c.geo.power_up_window_mm
    if m.first_power_up:
        m.first_power_up = False
        m.startup_until_s = c.now_s + c.geo.startup_run_s
    if c.s2_on:
        # A tray already at sensor 2: its lead may be anywhere up to a tray length past the beam.
        m.station = Track(0, c.geo.s2_mm, c.odo_mm, s1_cleared=True, phase="purging")


def _track_new_tray(m: Memory, c: ScanContext) -> None:
    m.captures += 1
    m.between.append(Track(m.captures, c.edge_lead_mm(1), c.odo_mm))
    m.capture = True


def _mark_s1_cleared(m: Memory, c: ScanContext) -> None:
    next(t for t in m.between if not t.s1_cleared).s1_cleared = True


def _alarm(name: str, detail: str | Callable[[Memory, ScanContext], str]) -> Action:
    def action(m: Memory, c: ScanContext) -> None:
        m.raise_alarm(name, detail(m, c) if callable(detail) else detail)

    return action


def _start_stopping(m: Memory, c: ScanContext) -> None:
    track = m.between.pop(0)
    track.anchor(c.edge_lead_mm(2), c.odo_mm)
    track.phase = "stopping"
    m.station = track
    m.stop_commanded = False


def _start_purge(suspect: bool) -> Action:
    def action(m: Memory, c: ScanContext) -> None:
        m.station = Track(0, c.edge_lead_mm(2), c.odo_mm, s1_cleared=True, phase="purging", suspect=suspect)

    return action


def _arrive(m: Memory, c: ScanContext) -> None:
    m.station.phase = "at_station"
    m.job_done_armed = False


def _arm(m: Memory, c: ScanContext) -> None:
    m.job_done_armed = True


def _release(m: Memory, c: ScanContext) -> None:
    m.station.phase = "releasing"


def _released(m: Memory, c: ScanContext) -> None:
    m.station = None
    m.released += 1
    m.tray_released = True


def _purged(m: Memory, c: ScanContext) -> None:
    m.station = None
    m.purged += 1


def _jam_detail(m: Memory, c: ScanContext) -> str:
    head = m.head
    if head is not None and not head.s1_cleared and c.s1_on:
        return f"tray of capture {head.capture_no} did not clear sensor 1 (jammed at sensor 1, or sensor 1 stuck on)"
    return f"tray of capture {head.capture_no} did not reach sensor 2 (jammed between the sensors, or sensor 2 dead)"


def _purge_not_cleared_alarm(m: Memory, c: ScanContext) -> None:
    if m.station.suspect:
        m.raise_alarm("SENSOR2_STUCK", "sensor 2 came on where no tray was expected and does not clear: stuck on")
    else:
        m.raise_alarm("CONVEYOR_JAM", "a tray found on the belt at power-up did not clear sensor 2")


# --- the tables -------------------------------------------------------------------------

EVENT_RULES: tuple[Rule, ...] = (
    Rule("SYNC", "first scan after power-up, or after an alarm reset",
         "forget all tracking; a tray already at sensor 2 is run out unworked (purge); open the power-up window "
         "(belt travel sensor1->sensor2 + margin); at power-up only: run the belt for startup_run_s",
         None, _not_synced, _sync),
    Rule("S1_ON", "sensor 1 rises (filtered)",
         "track a new tray from sensor 1; trigger one image capture; the belt keeps running",
         None, _s1_rose, _track_new_tray),
    Rule("S1_OFF", "sensor 1 falls",
         "the last tray seen by sensor 1 has passed it", None, _s1_fell_tracked, _mark_s1_cleared),
    Rule("S1_HELD", "sensor 2 rises for the next tracked tray while sensor 1 has stayed on since that tray's edge",
         "alarm: sensor 1 stuck on (no tray can block both beams)",
         "SENSOR1_STUCK", _head_due_with_s1_held, _alarm("SENSOR1_STUCK", "sensor 1 stayed on while its tray went on to sensor 2")),
    Rule("S2_TRACKED", "sensor 2 rises and the next tracked tray is due there",
         "re-anchor that tray's position on the sensor 2 edge; approach the work position and stop",
         None, _head_due, _start_stopping),
    Rule("S2_POWER_UP", "sensor 2 rises, no tracked tray is due, inside the power-up window",
         "a tray that was on the belt at power-up: never imaged, run it out unworked (purge)",
         None, _unknown_at_s2_in_window, _start_purge(suspect=False)),
    Rule("S2_UNKNOWN", "sensor 2 rises, no tracked tray is due, after the power-up window",
         "run it out (purge) and watch: judged when sensor 2 clears or fails to",
         None, _unknown_at_s2_after_window, _start_purge(suspect=True)),
    Rule("AT_STATION", "approaching the work position and the belt has stopped",
         "tray at the work station: the job may start", None, _stopped_at_target, _arrive),
    Rule("ARM", "tray at the work station and job_done is low",
         "arm the release (a job_done left high from the last tray cannot release this one)", None, _job_done_low_at_station, _arm),
    Rule("RELEASE", "tray at the work station, armed, job_done high",
         "run the belt: the tray leaves the work station", None, _job_done_armed, _release),
    Rule("RELEASED", "releasing and sensor 2 falls",
         "the tray has left the work station (one-scan pulse); the next tray may follow",
         None, _s2_fell_in("releasing"), _released),
    Rule("S1_DEAD", "a purged tray clears sensor 2 after the power-up window",
         "alarm: a tray passed sensor 2 that sensor 1 never saw (sensor 1 dead)",
         "SENSOR1_STUCK", _s2_fell_after_suspect,
         _alarm("SENSOR1_STUCK", "a tray reached sensor 2 that sensor 1 never saw: sensor 1 dead")),
    Rule("PURGED", "purging and sensor 2 falls", "the unworked tray has passed", None, _s2_fell_in("purging"), _purged),
    Rule("S2_LOST", "sensor 2 falls while a tray approaches or sits at the work station",
         "alarm: sensor 2 lost the tray (sensor dead, or the tray was lifted off)",
         "SENSOR2_STUCK", _s2_fell_in("stopping", "at_station"),
         _alarm("SENSOR2_STUCK", "sensor 2 went off while a tray was held at the work station")),
    Rule("JAM_NOT_REACHED", "the next tracked tray is reckoned a margin past sensor 2 and sensor 2 has not risen",
         "alarm: conveyor jam (tray stuck, or sensor 1 stuck on, or sensor 2 dead)",
         "CONVEYOR_JAM", _head_overdue, _alarm("CONVEYOR_JAM", _jam_detail)),
    Rule("JAM_NOT_CLEARED", "releasing and the tray's trailing edge is reckoned a margin past sensor 2, sensor 2 still on",
         "alarm: conveyor jam (the tray did not leave the work station)",
         "CONVEYOR_JAM", _not_cleared("releasing"), _alarm("CONVEYOR_JAM", "the released tray did not clear sensor 2")),
    Rule("PURGE_NOT_CLEARED", "purging and the tray is reckoned a margin past clearing sensor 2, sensor 2 still on",
         "alarm: sensor 2 stuck on if no tray was expected, else conveyor jam",
         "SENSOR2_STUCK / CONVEYOR_JAM", _not_cleared("purging"), _purge_not_cleared_alarm),
    Rule("STALL", "belt commanded to run and not moving for stall_timeout_s",
         "alarm: conveyor jam (belt or drive blocked)", "CONVEYOR_JAM", _stalled,
         _alarm("CONVEYOR_JAM", "belt commanded to run but not moving")),
)


def _off(m: Memory, c: ScanContext) -> float:
    return 0.0


def _alarm_or_stop(m: Memory, c: ScanContext) -> bool:
    return m.alarm is not None or c.stop


def _may_run(m: Memory, c: ScanContext) -> bool:
    return c.auto_on or c.now_s < m.startup_until_s


def _approaching(m: Memory, c: ScanContext) -> bool:
    return _phase("stopping")(m, c) and _may_run(m, c)


def _approach_speed(m: Memory, c: ScanContext) -> float:
    """Follow the braking curve v = sqrt(2 a' d) to the stop position; stop outright once that lands closer."""
    track: Track = m.station
    if c.must_stop_now(track):
        m.stop_commanded = True
        return 0.0
    m.stop_commanded = False
    remaining = max(c.remaining_mm(track), 0.0)
    curve = math.sqrt(2 * PROFILE_DECEL_SHARE * c.geo.accel_mm_s2 * remaining)
    return max(min(c.geo.approach_speed_mm_s, curve), min(FLOOR_SPEED_MM_S, c.geo.approach_speed_mm_s))


def _running_speed(m: Memory, c: ScanContext) -> float:
    head = m.head
    if c.geo.creep_speed_mm_s and head is not None and head.lead_mm(c.odo_mm) >= c.geo.creep_from_mm:
        return c.geo.creep_speed_mm_s
    return c.geo.speed_mm_s


MOTION_RULES: tuple[MotionRule, ...] = (
    MotionRule("OFF_ALARM", "an alarm is latched, or the PLC asks to stop", "belt off", _alarm_or_stop, _off),
    MotionRule("HOLD", "a tray is at the work station (until released)", "belt off", _phase("at_station"), _off),
    MotionRule("APPROACH", "a tray is approaching the work position (auto or startup run)",
               "speed along the braking curve to the work position, at most the creep speed; then off",
               _approaching, _approach_speed),
    MotionRule("RUN", "auto is on, or the startup run lasts",
               "belt at speed; at creep speed once the next tracked tray is near sensor 2", _may_run, _running_speed),
    MotionRule("IDLE", "otherwise", "belt off", lambda m, c: True, _off),
)


def table_rows() -> list[dict]:
    """Both tables as plain rows (for `cullreplant conveyor --rules` and docs/conveyor.md)."""
    rows = [{"table": "event", "id": r.id, "when": r.when, "then": r.then, "alarm": r.alarm or ""} for r in EVENT_RULES]
    rows += [{"table": "motion", "id": r.id, "when": r.when, "then": r.then, "alarm": ""} for r in MOTION_RULES]
    return rows
