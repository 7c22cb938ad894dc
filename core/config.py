"""The one machine configuration shared by host, PLC emulator, conveyor, classifier and dashboard.

Built-in defaults describe the IEEE Access 2023 machine (strokes, the paper's optimum
working speeds, its tray sizes); a TOML file overrides any part of it. Everything is in
metric/SI units named in the key (`_mm`, `_mm_s`, `_s`, `_pct`), validated on load by
`core.typedconfig`, so a wrong value is refused before any axis moves.
"""

from __future__ import annotations

import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import tomli_w

from core.teach import TeachError, TrayFrame
from core.tray import TraySpec, TraySpecError, parse_tray_spec
from core.typedconfig import ConfigError, build, describe, opt, section, to_dict

# The paper's machine (sequential moves, row-major cells and supply, the paper's optimum speeds), shipped in the package
# so that benches and tests run from an installed wheel; examples/paper-2023.toml links to it.
PAPER_PROFILE_TOML = Path(__file__).resolve().parent / "profiles" / "paper-2023.toml"

CLASSES = ("empty", "weak", "healthy")
MICROSTEP_CHOICES = (1, 2, 4, 8, 16, 32, 64, 128, 256)


def _tray_text(value: str) -> str | None:
    try:
        parse_tray_spec(value)
    except TraySpecError as exc:
        return str(exc)
    return None


def _host_port(value: str) -> str | None:
    if value == "":
        return None
    host, sep, port = value.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        return "expected HOST:PORT with a port 1..65535 (or \"\" for off)"
    return None


def _teach_points(value: tuple) -> str | None:
    if len(value) not in (0, 3):
        return "give no points (use the nominal origin) or exactly three [x, y] points: cells (1,1), (1,N), (M,1)"
    return None


def _cull_classes(value: tuple) -> str | None:
    unknown = [c for c in value if c not in CLASSES]
    if unknown:
        return f"unknown class {unknown[0]!r}; classes are {', '.join(CLASSES)}"
    if "healthy" in value:
        return "culling 'healthy' would discard the seedlings the machine is meant to keep"
    return None


@dataclass(frozen=True)
class AxisConfig:
    """One synchronous-belt module driven by a closed-loop stepper."""

    stroke_mm: float = opt(1700.0, min=10, max=5000, unit="mm", doc="usable travel from the home switch")
    max_speed_mm_s: float = opt(3000.0, min=1, max=3000, unit="mm/s", doc="hard limit of the module")
    accel_mm_s2: float = opt(3000.0, min=10, max=50000, unit="mm/s^2", doc="acceleration and deceleration of every move")
    working_speed_mm_s: float = opt(230.0, min=1, max=3000, unit="mm/s", doc="cruise speed while the jaw carries a seedling")
    travel_speed_mm_s: float = opt(600.0, min=1, max=3000, unit="mm/s", doc="cruise speed with an empty jaw")
    step_angle_deg: float = opt(1.8, choices=(0.9, 1.8), unit="deg", doc="full-step angle of the motor")
    microsteps: int = opt(16, choices=MICROSTEP_CHOICES, doc="driver microstepping")
    mm_per_rev: float = opt(60.0, min=1, max=500, unit="mm", doc="belt travel per motor revolution (pulley teeth x belt pitch)")
    home_speed_mm_s: float = opt(50.0, min=1, max=500, unit="mm/s", doc="fast search towards the home switch")
    home_slow_speed_mm_s: float = opt(5.0, min=0.1, max=100, unit="mm/s", doc="slow re-approach of the home switch")
    home_backoff_mm: float = opt(5.0, min=0.5, max=50, unit="mm", doc="back-off after the fast search")
    move_timeout_s: float = opt(
        2.0, min=0.1, max=120, unit="s", doc="a move not in position this long after its planned end raises MOVE_TIMEOUT"
    )

    def validate(self) -> str | None:
        for key in ("working_speed_mm_s", "travel_speed_mm_s", "home_speed_mm_s"):
            if getattr(self, key) > self.max_speed_mm_s:
                return f"{key} {getattr(self, key):g} exceeds max_speed_mm_s {self.max_speed_mm_s:g}"
        if self.home_slow_speed_mm_s > self.home_speed_mm_s:
            return "home_slow_speed_mm_s must not exceed home_speed_mm_s"
        if self.home_backoff_mm >= self.stroke_mm:
            return "home_backoff_mm must be shorter than stroke_mm"
        return None

    @property
    def steps_per_mm(self) -> float:
        return (360.0 / self.step_angle_deg) * self.microsteps / self.mm_per_rev


@dataclass(frozen=True)
class AxesConfig:
    """The X, Y and Z belt modules: one axis class configured three times.

    Working speeds: `cullreplant plan-speeds --tray 50` (the most good replacements per hour inside the paper's
    measured range; its first-pass Q floor, the paper's machine's at its optimum less 2 points, does not bind there;
    the paper's 230 / 230 / 130 mm/s stay in examples/paper-2023.toml)."""

    x: AxisConfig = section(
        AxisConfig, stroke_mm=1700.0, working_speed_mm_s=340.0, travel_speed_mm_s=1500.0, accel_mm_s2=8000.0, home_speed_mm_s=100.0
    )
    y: AxisConfig = section(
        AxisConfig, stroke_mm=500.0, working_speed_mm_s=340.0, travel_speed_mm_s=1500.0, accel_mm_s2=8000.0, home_speed_mm_s=100.0
    )
    z: AxisConfig = section(
        AxisConfig, stroke_mm=450.0, working_speed_mm_s=210.0, travel_speed_mm_s=500.0, accel_mm_s2=5000.0, mm_per_rev=40.0,
        home_speed_mm_s=50.0,
    )
    park_x_mm: float = opt(655.0, min=0, max=5000, unit="mm", doc="X the head waits at while the belt runs (off the belt)")
    park_y_mm: float = opt(250.0, min=0, max=5000, unit="mm", doc="Y the head waits at while the belt runs")

    def validate(self) -> str | None:
        if self.park_x_mm > self.x.stroke_mm or self.park_y_mm > self.y.stroke_mm:
            return f"park position ({self.park_x_mm:g}, {self.park_y_mm:g}) mm lies outside the X/Y strokes"
        return None


@dataclass(frozen=True)
class JawConfig:
    """The picking jaw (a 1.8 deg stepper in the paper)."""

    open_time_s: float = opt(0.1, min=0.01, max=5, unit="s")
    close_time_s: float = opt(0.1, min=0.01, max=5, unit="s")


@dataclass(frozen=True)
class PickConfig:
    """How deep the jaw goes into a cell and how high it travels between stations."""

    picking_depth_mm: float = opt(41.0, min=5, max=100, unit="mm", 
                              doc="insertion below the cell top (plan-speeds' best for 50 holes; paper optimum 40)")
    safe_height_mm: float = opt(15.0, min=0, max=300, unit="mm", doc="jaw tip clearance above the tray tops for XY travel")
    substrate_moisture_pct: float = opt(61.0, min=0, max=100, unit="%", doc="substrate water content for the pick model")
    plug_clearance_mm: float = opt(
        5.0, min=0, max=100, unit="mm",
        doc="least gap under a carried plug (it hangs cell depth - picking depth below the jaw tip): lifts higher than safe_height on deep cells",
    )
    cull_carry: str = opt(
        "travel", choices=("travel", "working"),
        doc="speeds of the carry to the discard box: the culled plug is waste, so travel speed (working = the seedling carry speeds)",
    )
    cull_retries: int = opt(1, min=0, max=5, doc="new attempts, in the same job, at a plug that stayed in its cell (the jaw's grip "
                            "input tells at once; 0: the paper's single pass, examples/paper-2023.toml)")
    replant_retries: int = opt(1, min=0, max=5, doc="new seedlings fetched, in the same job, for one the jaw lost on the way "
                               "(0: the paper's single pass)")


@dataclass(frozen=True)
class TrayConfig:
    """The tray the line works by default; the host may send another spec per job."""

    spec: str = opt("50", check=_tray_text, doc="preset hole count (21 32 50 72 105 128 200 288) or ROWSxCOLS")
    outer_x_mm: float = opt(540.0, min=50, max=1500, unit="mm")
    outer_y_mm: float = opt(280.0, min=50, max=1000, unit="mm")
    rim_mm: float = opt(10.0, min=0, max=100, unit="mm", doc="border between the outer edge and the first cell wall")

    def tray_spec(self, text: str | None = None) -> TraySpec:
        base = parse_tray_spec(text or self.spec)
        return TraySpec.grid(
            base.rows, base.cols, outer_x_mm=self.outer_x_mm, outer_y_mm=self.outer_y_mm, rim_mm=self.rim_mm, name=base.name
        )

    def validate(self) -> str | None:
        try:
            self.tray_spec()
        except TraySpecError as exc:
            return str(exc)
        return None


@dataclass(frozen=True)
class StationConfig:
    """Where a tray sits in machine coordinates: nominal outer corner, or three taught cells."""

    origin_x_mm: float = opt(700.0, min=-100, max=5000, unit="mm", doc="machine X of the tray's outer top-left corner")
    origin_y_mm: float = opt(110.0, min=-100, max=5000, unit="mm", doc="machine Y of the tray's outer top-left corner")
    rotation_deg: float = opt(
        0.0, min=-180, max=180, unit="deg", doc="rows turned from machine +X by this angle (90: rows along +Y, row 1 at the high-X edge)"
    )
    z_top_mm: float = opt(300.0, min=0, max=5000, unit="mm", doc="Z (down from home) where the jaw tip meets the cell tops")
    teach: tuple[tuple[float, float], ...] = opt(
        (), unit="mm", check=_teach_points, doc="taught machine X,Y of cells (1,1), (1,N), (M,1); empty = nominal"
    )
    teach_tray: str = opt("", doc="tray spec the points were taught on (default: the line's tray)")

    def frame(self, spec: TraySpec, tray: TrayConfig) -> TrayFrame:
        """Machine X/Y of `spec`'s cells at this station (taught pose carried over to other specs)."""
        if not self.teach:
            return TrayFrame.nominal(spec, (self.origin_x_mm, self.origin_y_mm), self.rotation_deg)
        taught_spec = tray.tray_spec(self.teach_tray or None)
        taught = TrayFrame.taught(taught_spec, *self.teach)
        return taught.for_spec(spec)


@dataclass(frozen=True)
class DiscardConfig:
    """The discard box the culled plugs drop into."""

    x_mm: float = opt(655.0, min=-100, max=5000, unit="mm", doc="centre of the box, between the supply table and the belt")
    y_mm: float = opt(250.0, min=-100, max=5000, unit="mm")
    z_open_mm: float = opt(
        250.0, min=0, max=5000, unit="mm", doc="Z at which the jaw opens over the box (it opens at the travel plane when that is lower)"
    )
    size_x_mm: float = opt(70.0, min=10, max=2000, unit="mm")
    size_y_mm: float = opt(260.0, min=10, max=2000, unit="mm")


@dataclass(frozen=True)
class BenchWorldConfig:
    """The emulated bench (conveyor.world): where trays come from and how the real line departs from nominal."""

    trays: int = opt(0, min=0, max=100000, doc="trays the seeded source feeds (0 = no end)")
    scenario: str = opt("", doc="scenario TOML scripting trays, faults and timings (\"\" = the seeded source)")
    tray_spec: str = opt("", check=lambda v: _tray_text(v) if v else None, doc="spec of the fed and supply trays (\"\" = tray.spec)")
    unqualified_pct: float = opt(15.0, min=0, max=100, unit="%", doc="share of empty or weak cells in a fed tray (the paper's ~15 %)")
    crossing_rate: float = opt(0.05, min=0, max=1, doc="share of healthy seedlings whose leaves reach into a neighbour cell")
    stage_days_min: float = opt(12.0, min=1, max=120, unit="d", doc="youngest tray (days after sowing)")
    stage_days_max: float = opt(24.0, min=1, max=120, unit="d", doc="oldest tray")
    moisture_pct: float = opt(61.0, min=0, max=100, unit="%", doc="mean substrate moisture of a fed tray")
    moisture_sd_pct: float = opt(2.0, min=0, max=30, unit="%", doc="tray-to-tray spread of the moisture")
    material: str = opt("black_plastic", choices=("black_plastic", "white_foam"), doc="tray material (what the camera sees)")
    feed_interval_s: float = opt(0.0, min=0, max=3600, unit="s", doc="least time between trays at the infeed (0 = whenever there is room)")
    supply_replace_s: float = opt(20.0, min=0, max=3600, unit="s",
                                  doc="an emptied supply tray is swapped for a full one after this (0 = only from the lab interface)")
    grip_depth_min_mm: float = opt(10.0, min=1, max=100, unit="mm", doc="the jaw must be this deep in a cell to take hold of the plug")
    centring_tolerance: float = opt(0.3, min=0.05, max=0.5, doc="the jaw tip must be within this share of the opening from a cell's centre")
    substrate_density_g_cm3: float = opt(0.45, min=0.05, max=2, unit="g/cm^3", doc="wet substrate, for the plug masses behind H")
    speed_error_pct: float = opt(0.3, min=0, max=10, unit="%", doc="belt drive speed against its setting (drawn within +-)")
    edge_jitter_mm: float = opt(0.15, min=0, max=5, unit="mm", doc="repeatability of a sensor's switching point on a tray edge")
    chatter_mm: float = opt(0.3, min=0, max=5, unit="mm", doc="travel over which a beam flickers at an edge")
    rail_clearance_mm: float = opt(1.0, min=0, max=20, unit="mm", doc="play between tray and guide rails: bounds offset and skew")

    def validate(self) -> str | None:
        if self.stage_days_min > self.stage_days_max:
            return "stage_days_min must not exceed stage_days_max"
        return None


@dataclass(frozen=True)
class BenchCameraConfig:
    """The bench camera over the camera station: the tray under it, rendered from the world's truth (scene)."""

    tray_px: float = opt(2548.0, min=256, max=8000, unit="px", doc="tray length in the image (the paper's 2548 px across 540 mm)")
    margin_mm: float = opt(40.0, min=0, max=500, unit="mm", doc="view beyond the tray's edges, when centred")
    rotation_deg: float = opt(0.0, min=-180, max=180, unit="deg", doc="camera turned about its axis")
    tilt_x_deg: float = opt(0.0, min=-25, max=25, unit="deg", doc="camera tilt (perspective across the rows)")
    tilt_y_deg: float = opt(0.0, min=-25, max=25, unit="deg", doc="camera tilt (perspective along the rows)")
    background: str = opt("belt_grey", choices=("belt_grey", "belt_black", "belt_green", "belt_white", "bench_steel"))
    light_gradient: float = opt(0.15, min=0, max=0.8, doc="brightness change across the image (share)")
    vignetting: float = opt(0.25, min=0, max=0.8, doc="brightness loss in the corners (share)")
    exposure: float = opt(1.0, min=0.2, max=3, doc="1 = nominal")
    blur_px: float = opt(0.6, min=0, max=20, unit="px", doc="optics blur (Gaussian sigma)")
    noise_sigma: float = opt(2.0, min=0, max=40, doc="sensor noise, grey levels")
    jpeg_quality: int = opt(90, min=1, max=100)
    stream_fps: float = opt(2.0, min=0.1, max=30, unit="Hz", doc="MJPEG stream rate (the latest capture, repeated)")
    keep_captures: int = opt(20, min=1, max=1000, doc="captures kept for /captures/N.jpg")


@dataclass(frozen=True)
class ConveyorConfig:
    """The belt that carries trays past the camera (sensor 1) to the work station (sensor 2), along machine Y.

    Belt positions are mm from the infeed end in the direction of travel. A tray's leading edge
    is the first to meet a sensor; the cell grid starts `tray.rim_mm` behind it."""

    length_mm: float = opt(2500.0, min=500, max=20000, unit="mm")
    speed_mm_s: float = opt(150.0, min=1, max=1000, unit="mm/s", doc="running speed")
    accel_mm_s2: float = opt(300.0, min=10, max=10000, unit="mm/s^2", doc="start and stop ramps (drive setting)")
    creep_speed_mm_s: float = opt(
        50.0, min=0, max=1000, unit="mm/s", doc="approach speed into sensor 2 for a precise stop (0 = stop from full speed)"
    )
    creep_before_mm: float = opt(
        30.0, min=0, max=2000, unit="mm", doc="slow to creep speed this far before a tracked tray is due at sensor 2"
    )
    min_gap_mm: float = opt(100.0, min=20, max=2000, unit="mm", doc="least gap between trays fed at the infeed (sensors need a gap)")
    sensor1_mm: float = opt(700.0, min=0, max=20000, unit="mm", doc="camera-station beam, from the infeed end")
    sensor2_mm: float = opt(1680.0, min=0, max=20000, unit="mm", doc="work-station beam, from the infeed end")
    camera_mm: float = opt(560.0, min=0, max=20000, unit="mm", doc="centre of the camera's view along the belt")
    work_stop_mm: float = opt(1700.0, min=0, max=20000, unit="mm", doc="belt position the tray's leading grid edge stops at")
    direction: str = opt("+y", choices=("+y", "-y"), doc="machine direction the belt carries trays in")
    debounce_s: float = opt(0.02, min=0, max=1, unit="s", doc="PLC input filter on both sensors")
    jam_margin_mm: float = opt(
        150.0, min=5, max=5000, unit="mm", doc="belt travel beyond the expected before a sensor not reached or cleared is a jam"
    )
    stall_timeout_s: float = opt(1.0, min=0.05, max=60, unit="s", doc="belt commanded to run but not moving this long is a jam")
    startup_run_s: float = opt(2.0, min=0, max=60, unit="s", doc="belt run at power-up (the paper's 2 s)")
    bench: BenchWorldConfig = section(BenchWorldConfig)
    camera: BenchCameraConfig = section(BenchCameraConfig)

    def validate(self) -> str | None:
        for key in ("sensor1_mm", "sensor2_mm", "camera_mm", "work_stop_mm"):
            if getattr(self, key) >= self.length_mm:
                return f"{key} {getattr(self, key):g} must lie on the belt (< length_mm {self.length_mm:g})"
        if self.sensor1_mm >= self.sensor2_mm:
            return "sensor1_mm (camera station) must come before sensor2_mm (work station)"
        if self.creep_speed_mm_s > self.speed_mm_s:
            return f"creep_speed_mm_s {self.creep_speed_mm_s:g} exceeds speed_mm_s {self.speed_mm_s:g}"
        needed = self.stop_distance_mm()
        if self.work_stop_mm - self.sensor2_mm < needed:
            approach = self.creep_speed_mm_s or self.speed_mm_s
            return (
                f"sensor2_mm {self.sensor2_mm:g} is {self.work_stop_mm - self.sensor2_mm:g} mm before work_stop_mm "
                f"{self.work_stop_mm:g}; a stop from {approach:g} mm/s needs {needed:.1f} mm "
                "(move sensor 2 upstream, or lower creep_speed_mm_s)"
            )
        return None

    def stop_distance_mm(self, scan_s: float = 0.05) -> float:
        """Belt travel from the sensor 2 beam to standstill: input filter, a scan's latency, the ramp (at 80 %)."""
        approach = self.creep_speed_mm_s or self.speed_mm_s
        return approach * approach / (2 * 0.8 * self.accel_mm_s2) + approach * (self.debounce_s + scan_s)


@dataclass(frozen=True)
class BusConfig:
    """How host and PLC talk: Modbus TCP, Modbus RTU, CANopen."""

    unit_id: int = opt(1, min=1, max=247, doc="Modbus unit (slave) id")
    word_order: str = opt("big", choices=("big", "little"), doc="32-bit values: high word first (big) or low word first")
    modbus_tcp: str = opt("127.0.0.1:5020", check=_host_port, doc="HOST:PORT of the Modbus TCP server, \"\" for off")
    rtu_device: str = opt("", doc="serial device of the Modbus RTU server, \"\" for off")
    rtu_baudrate: int = opt(19200, choices=(1200, 2400, 4800, 9600, 19200, 38400, 57600, 115200))
    rtu_parity: str = opt("E", choices=("N", "E", "O"))
    canopen_interface: str = opt("", doc="python-can interface (socketcan, remote, serial, virtual), \"\" for off")
    canopen_channel: str = opt("", doc="python-can channel for the interface")
    canopen_node: int = opt(5, min=1, max=127)
    timeout_s: float = opt(0.5, min=0.01, max=30, unit="s", doc="client request timeout")
    retries: int = opt(2, min=0, max=10, doc="client retries for reads (writes are never repeated)")
    host_heartbeat_timeout_s: float = opt(2.0, min=0.1, max=60, unit="s", doc="PLC watchdog on the host's heartbeat")
    status_rate_hz: float = opt(20.0, min=1, max=200, unit="Hz", doc="how often the host reads the PLC's status")


@dataclass(frozen=True)
class PlcConfig:
    """The PLC-emulating controller's runtime."""

    scan_s: float = opt(0.01, min=0.001, max=0.5, unit="s", doc="fixed scan cycle")
    speed_factor: float = opt(1.0, min=0, max=1000, doc="1 real time, N faster, 0 as fast as possible")
    seed: int = opt(0, min=0, max=2**31 - 1, doc="seed of the emulated pick physics and bench world")
    lab_http: str = opt("127.0.0.1:8081", check=_host_port, doc="bench camera and lab interface, \"\" for off")
    overrun_alarm_scans: int = opt(
        100, min=0, max=100000, doc="in real time (factor 1): this many scans in a row over their cycle raise SCAN_OVERRUN (0 off)"
    )
    motion: str = opt(
        "blended", choices=("sequential", "blended"),
        doc="sequential: each move waits for the last (the paper); blended: Z and XY overlap where the clearances allow",
    )
    hold_tray_after_job: bool = opt(
        False, doc="after a job the tray stays at the work station (AUTO_WAIT_JOB) for the host's re-image and retry job; "
        "an empty job releases it (false: released at once, the paper's open loop)"
    )


@dataclass(frozen=True)
class LensConfig:
    """The camera's lens calibration (OpenCV's pinhole model with radial and tangential distortion), as `cullreplant
    camera calibrate` prints it: every frame is undistorted where it enters, so the region, the cells, the records and
    the dashboard all see straight walls. width_px 0: no correction."""

    width_px: int = opt(0, min=0, max=20000, unit="px", doc="width of the pictures the calibration was made on (0 = no lens correction)")
    height_px: int = opt(0, min=0, max=20000, unit="px", doc="their height")
    fx_px: float = opt(0.0, min=0, max=1e6, unit="px", doc="focal length along x, in pixels of those pictures")
    fy_px: float = opt(0.0, min=0, max=1e6, unit="px", doc="focal length along y")
    cx_px: float = opt(0.0, min=0, max=20000, unit="px", doc="principal point x")
    cy_px: float = opt(0.0, min=0, max=20000, unit="px", doc="principal point y")
    k1: float = opt(0.0, min=-100, max=100, doc="radial distortion, r^2 term (negative: barrel)")
    k2: float = opt(0.0, min=-1000, max=1000, doc="radial distortion, r^4 term")
    k3: float = opt(0.0, min=-10000, max=10000, doc="radial distortion, r^6 term")
    p1: float = opt(0.0, min=-1, max=1, doc="tangential distortion p1")
    p2: float = opt(0.0, min=-1, max=1, doc="tangential distortion p2")

    @property
    def active(self) -> bool:
        return self.width_px > 0

    def validate(self) -> str | None:
        if not self.active:
            given = [f.name for f in fields(self) if f.name != "width_px" and getattr(self, f.name)]
            return f"{', '.join(given)} given but width_px is 0 (no lens correction): give width_px and height_px too" if given else None
        for name in ("height_px", "fx_px", "fy_px"):
            if getattr(self, name) <= 0:
                return f"{name} must be above 0 when width_px is given (a calibration has both sizes and both focal lengths)"
        if not (0 < self.cx_px < self.width_px and 0 < self.cy_px < self.height_px):
            return (f"the principal point ({self.cx_px:g}, {self.cy_px:g}) lies outside the {self.width_px}x{self.height_px} "
                    "picture: cx_px and cy_px are pixels of the calibration pictures")
        return None


@dataclass(frozen=True)
class CameraConfig:
    """Where the host gets its frames."""

    source: str = opt("http://127.0.0.1:8081/snapshot.jpg", doc="image file, folder, camera index, RTSP/MJPEG URL or snapshot URL")
    timeout_s: float = opt(5.0, min=0.1, max=120, unit="s")
    roi: str = opt("auto", doc="auto, full, x0,y0,x1,y1 or four corners x,y,x,y,x,y,x,y (TL TR BR BL)")
    lens: LensConfig = section(LensConfig)


@dataclass(frozen=True)
class ClassifierConfig:
    """Which method classifies the cells and with what standard."""

    method: str = opt(
        "cnn", choices=("cnn", "threshold"),
        doc="cnn: the shipped EfficientNet-CBAM (model_path); threshold: leaf area against the standards below",
    )
    model_path: str = opt("classifier/models/shipped.json",
                          doc="checkpoint (.pt) or ensemble manifest (.json) of the CNN (relative to the package)")
    weak_area_fraction: float = opt(
        0.001, min=0, max=1, doc="threshold method: leaf area below this fraction of the cell opening is empty"
    )
    healthy_area_fraction: float = opt(0.035, min=0, max=1, doc="threshold method: leaf area at or above this is healthy")
    weak_area_mm2: float = opt(0.0, min=0, max=1e6, unit="mm^2", doc="operator's standard (0 = use the fraction)")
    healthy_area_mm2: float = opt(0.0, min=0, max=1e6, unit="mm^2", doc="operator's standard (0 = use the fraction)")
    cell_margin_pct: float = opt(0.0, min=-20, max=40, unit="%", doc="crop margin of each cell image")
    confidence_softness: float = opt(0.35, min=0.01, max=5, doc="threshold method: uncertain band around a standard (ln area)")
    leaf_exg_min: float = opt(30.0, min=0, max=255, doc="least excess green (2G-R-B) a leaf pixel has, floor under Otsu")
    pale_leaf_level: float = opt(
        0.5, min=0, max=1, doc="second look at cells below the healthy standard: ExG level as a share of Otsu's (1 = off)"
    )
    pale_leaf_green_min: float = opt(8.0, min=0, max=255, doc="a second-look blob is leaf if G exceeds R and B by this much")
    pale_leaf_min_mm2: float = opt(2.5, min=0, max=1e4, unit="mm^2", doc="... or if it is at least this large (not a speck)")
    moss_green_min: float = opt(10.0, min=0, max=255, doc="non-leaf pixels whose G exceeds R and B by this much are moss")
    opening_mm: float = opt(1.0, min=0, max=20, unit="mm", doc="side of the speck-removing opening (Agronomy 2022: 5x5 px)")
    rectified_px_per_mm: float = opt(0.0, min=0, max=50, unit="px/mm", doc="scale of the top view (0 = the photograph's own)")
    grid_refine_pitch: float = opt(0.3, min=0, max=0.45, doc="how far the cell grid may move to the walls, in pitches (0 = nominal)")
    min_grid_contrast: float = opt(
        0.8, min=0, max=100,
        doc="wall evidence below which no walls are found: auto-finding refuses; a region given by hand is split on its nominal grid",
    )
    min_nominal_contrast: float = opt(
        0.3, min=0, max=100, doc="below this even a region given by hand shows no cells at all (noise, bare soil) and is refused"
    )
    region_lock: bool = opt(
        True, doc="a region given by hand whose walls fit poorly is fitted to the tray's walls around it (up to 0.8 pitch off, 15 % "
        "stretch; a box: also the tray found inside it)",
    )
    box_turn_max_deg: float = opt(
        10.0, min=0, max=20, unit="deg",
        doc="a region given as an upright box x0,y0,x1,y1 whose walls fit poorly is searched for a tray turned up to this much inside it (0 = off)",
    )
    evidence_rule: bool = opt(
        True, doc="hold the CNN's class against the measured leaf (classifier/evidence.py): overrule or doubt where they disagree"
    )
    evidence_seedling_fraction: float = opt(
        0.002, min=0, max=1, doc="evidence rule: least share of the cell a leaf blob covers to count as a seedling"
    )
    evidence_faint_exg: float = opt(
        20.0, min=0, max=255,
        doc="evidence rule: excess green of a last look at cells the CNN calls empty where no leaf was found (finds weak at most)",
    )
    evidence_large_weak_multiple: float = opt(
        3.0, min=0, max=100,
        doc="evidence rule: a cell the CNN calls weak that holds a compact centred plant of at least this multiple of the "
            "healthy leaf-area standard is doubted: weak, unsure (healthy, unsure on untrained leaf colours: "
            "evidence_untrained_large_weak_healthy; 0 = never doubted)",
    )
    evidence_untrained_large_weak_healthy: bool = opt(
        True,
        doc="evidence rule: on a tray whose leaves lie outside the trained colour range, a cell the CNN calls weak that "
            "holds a compact centred plant of at least evidence_large_weak_multiple x the healthy standard is healthy, "
            "unsure (the operator's rule for unsure cells decides, as for a weak one); false: weak, unsure there too",
    )
    evidence_doubt_confidence: float = opt(
        0.5, min=0, max=1, doc="evidence rule: confidence of a doubted cell (below cull.confidence_min it is unsure)"
    )
    evidence_untrained_empty_p: float = opt(
        0.7, min=0, max=1,
        doc="evidence rule: on a tray whose leaves lie outside the trained colour range, an empty call of the CNN below this "
            "p is weak, unsure (culled and replanted as empty is; 0 = off)",
    )
    evidence_doubt_healthy_leaf: bool = opt(
        True,
        doc="evidence rule: on a tray whose leaves lie in the trained colour range, a leaf measured as healthy against the "
            "CNN's empty call is healthy but unsure at any p (the operator's rule for unsure cells decides), not kept on "
            "the leaf mask alone; false: only from evidence_sure_empty_p",
    )
    evidence_sure_empty_p: float = opt(
        0.7, min=0, max=1,
        doc="evidence rule: the CNN's p(empty) from which its empty call stands against unclear leaf evidence (empty, unsure, "
            "not weak) and a leaf measured as healthy against it is healthy but unsure, not kept on trust; only on trays whose "
            "leaves lie in the trained colour range (0 = off; the shipped models' p tops out near 0.93, label smoothing 0.1; "
            "below 0.7 an empty call stays weak, unsure against such evidence: the real failure of issue 13 was p 0.6)",
    )

    def validate(self) -> str | None:
        if self.weak_area_fraction > self.healthy_area_fraction:
            return "weak_area_fraction must not exceed healthy_area_fraction"
        if self.weak_area_mm2 and self.healthy_area_mm2 and self.weak_area_mm2 > self.healthy_area_mm2:
            return "weak_area_mm2 must not exceed healthy_area_mm2"
        if self.min_nominal_contrast > self.min_grid_contrast:
            return "min_nominal_contrast must not exceed min_grid_contrast"
        return None


@dataclass(frozen=True)
class CullConfig:
    """What the host culls and how it checks the work."""

    classes: tuple[str, ...] = opt(("empty", "weak"), check=_cull_classes, doc="classes that are culled and replanted")
    confidence_min: float = opt(0.6, min=0, max=1, doc="below this the classification is unsure and flagged for review")
    unsure_action: str = opt("cull", choices=("cull", "keep"), doc="what to do with an unsure cell")
    verify_rounds: int = opt(2, min=0, max=5, doc="re-image and retry rounds after a job (0 = the paper's open loop)")
    path_order: str = opt("optimized", choices=("row-major", "optimized"),
                          doc="row-major: the paper's order; optimized: the quickest tour by the PLC's cycle times")
    supply_order: str = opt(
        "nearest", choices=("row-major", "nearest"),
        doc="which supply seedling the PLC takes: the next row-major cell (the paper) or the quickest to fetch and carry",
    )
    review_action: str = opt(
        "hold", choices=("hold", "pass"),
        doc="a tray whose classes need a person's review (the analysis says why): hold it at the work station until "
        "the operator decides on the dashboard, or let it pass uncut (recorded 'passed' with the reason)",
    )


@dataclass(frozen=True)
class HostConfig:
    """The industrial computer's process."""

    db_path: str = opt("var/cullreplant.db", doc="SQLite records (WAL)")
    image_dir: str = opt("var/images", doc="where tray images are kept")
    reconnect_max_s: float = opt(10.0, min=0.1, max=600, unit="s", doc="longest backoff between reconnection attempts")
    verify_camera: str = opt(
        "", doc="work-station camera for the re-image after each job ({capture_seq} allowed); \"\" = none: "
        "verification then has only the PLC's per-cell results"
    )
    reset_watchdog: bool = opt(
        True, doc="reset the PLC's HOST_WATCHDOG alarm once the host beats again, so the job resumes (false: the operator resets)"
    )
    models_dir: str = opt(
        "var/models", doc="checkpoints the dashboard may switch the host to (*.pt, with <name>.metrics.json beside)"
    )


@dataclass(frozen=True)
class WebConfig:
    """The operator's dashboard."""

    bind: str = opt("127.0.0.1", doc="address to listen on; a LAN address (or 0.0.0.0) only when asked")
    port: int = opt(8080, min=0, max=65535, doc="TCP port (0 = any free port, printed at start)")
    session_timeout_s: float = opt(8 * 3600.0, min=60, max=7 * 86400, unit="s", doc="a login lasts this long, then asks again")
    password_file: str = opt("var/web_password", doc="hashed operator and viewer passwords (cullreplant passwd)")
    login_max_failures: int = opt(5, min=1, max=1000, doc="wrong passwords from one address before it must wait")
    login_lockout_s: float = opt(60.0, min=1, max=86400, unit="s", doc="how long wrong passwords count (and the wait)")


@dataclass(frozen=True)
class MachineConfig:
    """The whole suite's configuration."""

    axes: AxesConfig = section(AxesConfig)
    jaw: JawConfig = section(JawConfig)
    pick: PickConfig = section(PickConfig)
    tray: TrayConfig = section(TrayConfig)
    work_station: StationConfig = section(StationConfig)
    # The supply table beside the conveyor, tray turned 90 deg (long side along the belt): its cells sit 190-460 mm
    # from the work tray's instead of 640 mm, which is what brings the cycle to the paper's 5-6 s.
    supply: StationConfig = section(StationConfig, origin_x_mm=610.0, origin_y_mm=-20.0, rotation_deg=90.0)
    discard: DiscardConfig = section(DiscardConfig)
    conveyor: ConveyorConfig = section(ConveyorConfig)
    bus: BusConfig = section(BusConfig)
    plc: PlcConfig = section(PlcConfig)
    camera: CameraConfig = section(CameraConfig)
    classifier: ClassifierConfig = section(ClassifierConfig)
    cull: CullConfig = section(CullConfig)
    host: HostConfig = section(HostConfig)
    web: WebConfig = section(WebConfig)

    def validate(self) -> str | None:
        return _check_layout(self)

    def to_toml(self) -> str:
        return tomli_w.dumps(to_dict(self))


def strokes_exceeded(axes: AxesConfig, bounds_mm: tuple[float, float, float, float]) -> str | None:
    """The one stroke check of a station's cells (configuration load, and the PLC at START_JOB for the staged tray):
    None when the bounds (x0, y0, x1, y1) lie inside the X/Y strokes, else what sticks out."""
    x0, y0, x1, y1 = bounds_mm
    if x0 < 0 or y0 < 0 or x1 > axes.x.stroke_mm or y1 > axes.y.stroke_mm:
        return (f"cells span X {x0:.1f}..{x1:.1f}, Y {y0:.1f}..{y1:.1f} mm, outside the strokes "
                f"(X 0..{axes.x.stroke_mm:g}, Y 0..{axes.y.stroke_mm:g})")
    return None


def in_xy_strokes(axes: AxesConfig, x_mm: float, y_mm: float) -> bool:
    return 0 <= x_mm <= axes.x.stroke_mm and 0 <= y_mm <= axes.y.stroke_mm


def _check_layout(cfg: MachineConfig) -> str | None:
    """Every station the sequencer visits must lie inside the strokes."""
    spec = cfg.tray.tray_spec()
    for name in ("work_station", "supply"):
        station: StationConfig = getattr(cfg, name)
        try:
            frame = station.frame(spec, cfg.tray)
        except (TeachError, TraySpecError) as exc:
            return f"{name}.teach: {exc}"
        outside = strokes_exceeded(cfg.axes, frame.bounds_mm())
        if outside:
            return f"{name}: {outside}"
        bottom = station.z_top_mm + cfg.pick.picking_depth_mm
        if bottom > cfg.axes.z.stroke_mm:
            return f"{name}.z_top_mm {station.z_top_mm:g} + pick.picking_depth_mm {cfg.pick.picking_depth_mm:g} exceeds axes.z.stroke_mm"
        if station.z_top_mm - cfg.pick.safe_height_mm < 0:
            return f"{name}.z_top_mm {station.z_top_mm:g} - pick.safe_height_mm {cfg.pick.safe_height_mm:g} is above Z home"
    if not in_xy_strokes(cfg.axes, cfg.discard.x_mm, cfg.discard.y_mm):
        return "discard: the box lies outside the X/Y strokes"
    return None


DEFAULT_CONFIG_ENV = "CULLREPLANT_CONFIG"


def load_config(path: str | Path | None = None, overrides: Mapping[str, Any] | None = None) -> MachineConfig:
    """Built-in defaults, then the TOML file (if any), then `overrides` (a nested dict).

    A refusal from the file starts with 'config FILE:' so the user knows which file to fix."""
    config = MachineConfig()
    if path is not None:
        data = _read_toml(Path(path))
        try:
            config = build(MachineConfig, data, base=config)
        except ConfigError as exc:
            raise ConfigError(f"config {path}: {exc}") from None
    if overrides:
        config = build(MachineConfig, overrides, base=config)
    return config


def _read_toml(path: Path) -> dict:
    if not path.exists():
        raise ConfigError(f"config {path}: file not found")
    if path.is_dir():
        raise ConfigError(f"config {path}: is a folder, not a TOML file")
    try:
        with path.open("rb") as handle:
            return tomllib.load(handle)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config {path}: not valid TOML: {exc}") from None
    except OSError as exc:
        raise ConfigError(f"config {path}: cannot read: {exc.strerror}") from None


def options() -> list:
    """Every option of the configuration, for `config --show --doc` and docs/configuration.md."""
    return describe(MachineConfig)


__all__ = [
    "AxisConfig",
    "CLASSES",
    "ConfigError",
    "MachineConfig",
    "StationConfig",
    "in_xy_strokes",
    "load_config",
    "options",
    "strokes_exceeded",
]
