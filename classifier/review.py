"""Whether a tray's classes can be acted on without a person looking first.

The CNN is trained on rendered trays; on a real tray of a look it never saw it can be wrong
everywhere at once and still sound sure. The host must not cull such a tray blindly, so the
analysis carries a verdict built from signals that need no truth (CNN/evidence disagreement,
low confidence, unusual class shares, out-of-distribution features, a grid taken on trust).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field


@dataclass(frozen=True)
class TrayReview:
    needed: bool
    reason: str = ""  # one sentence for the operator; empty when no review is needed
    figures: Mapping[str, float] = field(default_factory=dict)  # the signals the verdict was drawn from

    def to_dict(self) -> dict:
        return {"needed": self.needed, "reason": self.reason,
                **{k: round(v, 4) if isinstance(v, float) else v for k, v in self.figures.items()}}


NO_REVIEW = TrayReview(needed=False)
