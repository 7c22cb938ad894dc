"""The picking jaw: a stepper that opens and closes in a configured time.

Its closed-loop driver stops on material, which the plant reports as the jaw_gripping input;
the jaw itself only knows whether its motion finished. A stuck jaw (bench fault) never
finishes and raises JAW_FAULT after three times its motion time.
"""

from __future__ import annotations

from core.config import JawConfig

TIMEOUT_FACTOR = 3.0


class Jaw:
    __slots__ = ("cfg", "closed", "moving", "_done_s", "_deadline_s", "stuck", "alarm")

    def __init__(self, cfg: JawConfig) -> None:
        self.cfg = cfg
        self.closed = False  # the commanded position (what the plant is told)
        self.moving = False
        self._done_s = 0.0
        self._deadline_s = 0.0
        self.stuck = False
        self.alarm: str | None = None

    def command(self, close: bool, now_s: float) -> None:
        if close == self.closed and not self.moving:
            return
        self.closed = close
        duration = self.cfg.close_time_s if close else self.cfg.open_time_s
        self.moving = True
        self._done_s = now_s + duration
        self._deadline_s = now_s + TIMEOUT_FACTOR * duration

    @property
    def ended_s(self) -> float:
        """When its last open or close was done (valid once it no longer moves)."""
        return self._done_s

    def halt(self) -> None:
        """E-stop: the jaw stays as it is (a stepper holds its place while powered; we keep the command)."""
        self.moving = False

    def update(self, now_s: float) -> str | None:
        if not self.moving:
            return None
        if self.stuck:
            if now_s >= self._deadline_s:
                self.moving = False
                self.alarm = "JAW_FAULT"
                return self.alarm
            return None
        if now_s >= self._done_s:
            self.moving = False
        return None

    def reset(self) -> None:
        self.alarm = None
        self.moving = False
