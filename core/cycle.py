"""The cull-discard-replant cycle as a step table (Du, Gao & Si 2023, section II): one table that the
PLC's sequencer walks and the cycle-time model (core.cycle_model) times, so the two cannot drift.

Speeds: "travel" = the axis' travel speed, "working" = the working parameters in force (the paper's
X and Z speeds), "cull_carry" = pick.cull_carry's choice of the two.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["CYCLE", "RELEASE", "STEP_INDEX", "Step"]


@dataclass(frozen=True)
class Step:
    name: str
    action: str  # "xy" | "z" | "close" | "open"
    target: str = ""  # xy: cell | discard | supply;  z: pick | travel | drop
    speed: str = ""  # travel | working | cull_carry
    check: str = ""  # grip check once the step has finished: cull | supply | carry
    phase: str = ""  # cull | discard | fetch | place


CYCLE: tuple[Step, ...] = (
    Step("to_cell", "xy", "cell", "travel", phase="cull"),
    Step("descend_cull", "z", "pick", "travel", phase="cull"),
    Step("close_cull", "close", phase="cull"),
    Step("lift_cull", "z", "travel", "working", check="cull", phase="cull"),
    Step("to_discard", "xy", "discard", "cull_carry", phase="discard"),
    Step("lower_discard", "z", "drop", "travel", phase="discard"),
    Step("open_discard", "open", phase="discard"),
    Step("raise_discard", "z", "travel", "travel", phase="discard"),
    Step("to_supply", "xy", "supply", "travel", phase="fetch"),
    Step("descend_supply", "z", "pick", "travel", phase="fetch"),
    Step("close_supply", "close", phase="fetch"),
    Step("lift_supply", "z", "travel", "working", check="supply", phase="fetch"),
    Step("to_cell_replant", "xy", "cell", "working", check="carry", phase="place"),
    Step("descend_replant", "z", "pick", "working", phase="place"),
    Step("open_replant", "open", phase="place"),
    Step("lift_replant", "z", "travel", "travel", phase="place"),
)
RELEASE = Step("release", "open")  # open an empty jaw after a failed grip
STEP_INDEX = {s.name: i for i, s in enumerate(CYCLE)}
