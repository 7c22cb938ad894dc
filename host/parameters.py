"""The parameters an operator may change while the line runs: desired by the host, applied by the PLC.

Each is a key of the machine configuration, so a change is checked by exactly the rules of
the configuration file (range, choices, the layout check) and refused with the same message.
Working parameters the PLC uses (speeds, depth, safe height, moisture) are desired here and
applied when the PLC accepts them (it refuses them while a job runs), so the operator sees
both; the host's own (tray spec, cull policy, verification, path order, camera) take effect
with the next tray. Every change is recorded (who, when, old, new), and the desired values
survive a host restart.
"""

from __future__ import annotations

import json
import threading
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from core.config import MachineConfig, options
from core.contract.points import point
from core.errors import UserError
from core.typedconfig import build, to_dict
from host.records import Records


@dataclass(frozen=True)
class Parameter:
    key: str  # dotted configuration key
    plc: str | None = None  # the PLC's parameter (its point's engineering name) if the PLC applies it


def _on_plc(key: str, point_name: str) -> Parameter:
    return Parameter(key, point(point_name).engineering_name)


PARAMETERS: tuple[Parameter, ...] = (
    _on_plc("axes.x.working_speed_mm_s", "x_speed"),
    _on_plc("axes.y.working_speed_mm_s", "y_speed"),
    _on_plc("axes.z.working_speed_mm_s", "z_speed"),
    _on_plc("pick.picking_depth_mm", "picking_depth"),
    _on_plc("pick.safe_height_mm", "safe_height"),
    _on_plc("pick.substrate_moisture_pct", "substrate_moisture"),
    Parameter("tray.spec"),
    Parameter("cull.classes"),
    Parameter("cull.confidence_min"),
    Parameter("cull.unsure_action"),
    Parameter("cull.verify_rounds"),
    Parameter("cull.path_order"),
    Parameter("classifier.weak_area_mm2"),
    Parameter("classifier.healthy_area_mm2"),
    Parameter("camera.source"),
    Parameter("camera.roi"),
)
BY_KEY = {p.key: p for p in PARAMETERS}
BY_PLC = {p.plc: p for p in PARAMETERS if p.plc}
STATE_KEY = "desired_parameters"
PARAMETER_TOLERANCE = 0.051  # a parameter read back within this of the desired value is in force (register scale 0.1)
WAITING = "waiting for the job to end"  # why a PLC parameter is not in force yet: the PLC takes them between jobs


class ParameterError(UserError):
    """A parameter that is not adjustable at run time."""


class Parameters:
    def __init__(self, base: MachineConfig, records: Records):
        self._lock = threading.Lock()
        self._base = base
        self._records = records
        stored = json.loads(records.get_state(STATE_KEY, "{}"))
        self._overrides: dict[str, Any] = {}
        try:
            self._config = build(MachineConfig, _nest(stored), base=base) if stored else base
            self._overrides = dict(stored)
        except UserError:
            # a stored value the current configuration no longer allows: start from the file
            self._config = base

    @property
    def config(self) -> MachineConfig:
        return self._config

    def desired(self) -> dict[str, Any]:
        flat = _flatten(to_dict(self._config))
        return {p.key: flat[p.key] for p in PARAMETERS}

    def schema(self) -> dict[str, dict]:
        infos = {o.key: o for o in options()}
        out = {}
        for p in PARAMETERS:
            info = infos[p.key]
            out[p.key] = {
                "type": info.type_name, "min": info.min, "max": info.max, "unit": info.unit,
                "choices": list(info.choices) if info.choices else None, "doc": info.doc,
                "applied_by": "plc" if p.plc else "host",
            }
        return out

    def set(self, changes: Mapping[str, Any], *, user: str) -> dict[str, tuple[Any, Any]]:
        """Check and apply; returns {key: (old, new)} of what changed. Nothing changes if any key is refused."""
        if not isinstance(changes, Mapping) or not changes:
            raise ParameterError("give the parameters to change as {key: value}")
        for key in changes:
            if key not in BY_KEY:
                raise ParameterError(f"unknown parameter '{key}'; adjustable: {', '.join(BY_KEY)}")
        with self._lock:
            before = self.desired()
            config = build(MachineConfig, _nest(changes), base=self._config)
            self._config = config
            after = self.desired()
            changed = {k: (before[k], after[k]) for k in changes if before[k] != after[k]}
            self._overrides.update({k: after[k] for k in changed})
            self._records.set_state(STATE_KEY, json.dumps(self._overrides))
        for key, (old, new) in changed.items():
            self._records.record_parameter_change(key, old, new, user=user)
        return changed

    def plc_desired(self) -> dict[str, float]:
        """The PLC's parameter names with the values the host wants in force."""
        desired = self.desired()
        return {p.plc: float(desired[p.key]) for p in PARAMETERS if p.plc}

    def applied(self, plc_parameters: Mapping[str, float] | None) -> dict[str, Any]:
        """What is in force: the PLC's report for its parameters (None while unknown), the desired value for the host's."""
        desired = self.desired()
        out = {}
        for p in PARAMETERS:
            if p.plc:
                value = (plc_parameters or {}).get(p.plc)
                out[p.key] = None if value is None else round(float(value), 3)
            else:
                out[p.key] = desired[p.key]
        return out


    def pending(self, plc_parameters: Mapping[str, float] | None) -> dict[str, dict]:
        """The PLC's parameters desired but not in force yet (the PLC takes them between jobs): never dropped, the
        host writes them at the next point the PLC accepts them."""
        desired = self.desired()
        out = {}
        for p in PARAMETERS:
            value = (plc_parameters or {}).get(p.plc) if p.plc else None
            if value is not None and abs(float(value) - float(desired[p.key])) > PARAMETER_TOLERANCE:
                out[p.key] = {"desired": desired[p.key], "in_force": round(float(value), 3), "status": WAITING}
        return out


def _nest(flat: Mapping[str, Any]) -> dict:
    nested: dict = {}
    for key, value in flat.items():
        node = nested
        *parents, leaf = key.split(".")
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = list(value) if isinstance(value, tuple) else value
    return nested


def _flatten(tree: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out = {}
    for key, value in tree.items():
        if isinstance(value, Mapping):
            out.update(_flatten(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out
