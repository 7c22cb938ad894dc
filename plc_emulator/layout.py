"""Where the sequencer goes for one tray size: cells at both stations, the discard box, the Z levels.

Z counts down from the home switch at the top. The travel plane is where XY moves happen:
the jaw tip at least safe_height above the highest tray top and, while carrying, the plug's
bottom (it hangs cell depth - picking depth below the tip) at least plug_clearance above it.
The pick level is picking depth below a station's cell tops. A job is refused before it
starts if any of this falls outside the strokes or the picking depth exceeds the cells' depth.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from core.config import MachineConfig, in_xy_strokes, strokes_exceeded
from core.teach import TeachError, TrayFrame
from core.tray import TraySpec, TraySpecError


@dataclass(frozen=True)
class Layout:
    spec: TraySpec
    work: TrayFrame
    supply: TrayFrame
    travel_z_mm: float
    work_pick_z_mm: float
    supply_pick_z_mm: float
    discard_xy_mm: tuple[float, float]
    drop_z_mm: float  # where the jaw opens over the discard box (never below the travel plane's reach)
    park_mm: tuple[float, float, float]

    @classmethod
    def for_tray(cls, config: MachineConfig, spec: TraySpec, *, picking_depth_mm: float, safe_height_mm: float) -> Layout:
        """The layout, or LayoutError naming what does not fit."""
        if picking_depth_mm > spec.depth_mm:
            raise LayoutError(f"picking depth {picking_depth_mm:g} mm exceeds the {spec.depth_mm:g} mm deep cells of tray "
                              f"{spec.name}: the jaw would hit the tray bottom (set a smaller picking depth)")
        try:
            work = config.work_station.frame(spec, config.tray)
            supply = config.supply.frame(spec, config.tray)
        except (TeachError, TraySpecError) as exc:
            raise LayoutError(f"tray {spec.name}: {exc}") from None
        for name, frame in (("work station", work), ("supply", supply)):
            outside = strokes_exceeded(config.axes, frame.bounds_mm())
            if outside:
                raise LayoutError(f"tray {spec.name} at the {name}: {outside}")
        top = min(config.work_station.z_top_mm, config.supply.z_top_mm)
        lift = max(safe_height_mm, spec.depth_mm - picking_depth_mm + config.pick.plug_clearance_mm)
        travel = top - lift
        if travel < 0:
            raise LayoutError(f"tray {spec.name}: the travel plane ({lift:g} mm above the tray tops) is above Z home")
        work_pick = config.work_station.z_top_mm + picking_depth_mm
        supply_pick = config.supply.z_top_mm + picking_depth_mm
        if max(work_pick, supply_pick) > config.axes.z.stroke_mm:
            raise LayoutError(f"picking depth {picking_depth_mm:g} mm puts the jaw below the Z stroke "
                              f"({config.axes.z.stroke_mm:g} mm)")
        d = config.discard
        if not in_xy_strokes(config.axes, d.x_mm, d.y_mm):
            raise LayoutError("the discard box lies outside the X/Y strokes")
        park = (config.axes.park_x_mm, config.axes.park_y_mm, 0.0)
        return cls(spec, work, supply, travel, work_pick, supply_pick, (d.x_mm, d.y_mm), max(travel, d.z_open_mm), park)


class LayoutError(ValueError):
    """A tray this machine cannot work with the parameters in force; the message says what does not fit."""


class Layouts:
    """The layouts of the trays worked so far, per working parameters in force (a START_JOB, a jog and parking
    ask for them; computing one checks every cell against the strokes)."""

    def __init__(self, config: MachineConfig, params: Mapping[str, float]) -> None:
        self.config = config
        self.params = params
        self._cache: dict[tuple, Layout] = {}

    def for_tray(self, spec: TraySpec) -> Layout:
        key = (spec, self.params["picking_depth_mm"], self.params["safe_height_mm"])
        layout = self._cache.get(key)
        if layout is None:
            layout = Layout.for_tray(self.config, spec, picking_depth_mm=key[1], safe_height_mm=key[2])
            self._cache[key] = layout
        return layout

    def travel_z(self, job_layout: Layout | None) -> float:
        """The travel plane of the job in hand, else of the line's default tray."""
        if job_layout is not None:
            return job_layout.travel_z_mm
        try:
            return self.for_tray(self.config.tray.tray_spec()).travel_z_mm
        except LayoutError:
            return 0.0

    def travel_speeds(self) -> tuple[float, float, float]:
        axes = self.config.axes
        return (axes.x.travel_speed_mm_s, axes.y.travel_speed_mm_s, axes.z.travel_speed_mm_s)
