"""The service's part for reviews, corrections and model switching (the dashboard's way in to them).

HostService composes one as `service.review` (so the service itself stays within issue 16's size) while
these parts live in their own modules: host/review_hold.py (trays held for a person), host/corrections.py
(a person's cell classes), host/models.py (switching checkpoints between trays). It uses the line's
`review` desk and `models` shelf, the parameters in force and the service's poke; it reads the records
only through those modules.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

from host.work import Phase

if TYPE_CHECKING:
    from host.line import Line
    from host.parameters import Parameters


class ReviewService:
    def __init__(self, line: Line, params: Parameters, poke: Callable[[], None]) -> None:
        self.line = line
        self.params = params
        self._poke = poke

    def state(self) -> dict:
        """For the snapshot: the trays waiting for a person and the model in use."""
        return {"waiting": [_brief(r) for r in self.line.review.waiting()], "model": self.line.models.state(),
                "review_action": self.params.config.cull.review_action}

    def tray_view(self, tray_id: int) -> dict:
        """A tray's picture as analysed, with its corrections, review verdict and decision, and the model used."""
        view = self.line.review.corrections.view(tray_id)
        return view | {"review_record": self.line.review.review(tray_id), "model": self.line.models.model_of(tray_id),
                       "tray_status": self.line.review.corrections.tray_status(tray_id), "in_hand": self._in_hand(tray_id)}

    def correct_cell(self, tray_id: int, index: int, cls: str, *, user: str) -> dict:
        """Record a person's class for one cell; a tray still waiting for its job gets it in that job."""
        correction = self.line.review.corrections.add(tray_id, index, cls, user=user)
        status = self.line.review.corrections.tray_status(tray_id)
        tray = self.line.tray_in_hand() or {}
        if status != "open":
            used = f"recorded for training; the tray is {status}"
        elif tray.get("tray_id") == tray_id and tray.get("phase") == Phase.HELD.value:
            used = "held tray: 'Cull as corrected' uses it"
        elif tray.get("tray_id") == tray_id:
            used = "recorded for training; this tray's job was already sent"
        else:
            used = "the tray's job will use it when the tray reaches the work station"
        self._poke()
        return {"correction": correction.__dict__, "used": used}

    def decide_review(self, tray_id: int, decision: str, *, user: str) -> dict:
        """'cull' (as corrected) or 'pass' (uncut) for a tray whose review was needed."""
        review = self.line.review.decide(tray_id, decision, user=user)
        self._poke()
        return review

    def models(self) -> dict:
        shelf = self.line.models
        return shelf.state() | {"available": shelf.available(), "switches": shelf.switches()}

    def switch_model(self, name: str, *, user: str) -> dict:
        state = self.line.models.request(name, user=user)
        self._poke()
        return state

    def _in_hand(self, tray_id: int) -> bool:
        tray = self.line.tray_in_hand()
        return bool(tray) and tray["tray_id"] == tray_id


def _brief(review: dict) -> dict:
    return {k: review[k] for k in ("tray_id", "reason", "image_id", "grid_mode", "t_s")} | {
        "doubtful": len(review["doubtful"])}
