"""The status builder: one immutable EmulatorStatus from the runtime's parts, as the bus adapters publish it.

Reads everything, changes nothing but its cache of the job's step timings (rebuilt only when
the job or its number of timings changes: a status is read every few milliseconds).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from core.contract.vocabulary import CellResult, State
from plc_emulator.sequencer import Sequencer
from plc_emulator.status import EmulatorStatus, PlcInputs, StepTiming

if TYPE_CHECKING:
    from plc_emulator.runtime import PlcRuntime

_FINISHED = (CellResult.OK, CellResult.CULL_FAILED, CellResult.REPLANT_FAILED)


class StatusReport:
    def __init__(self, runtime: PlcRuntime) -> None:
        self.rt = runtime
        self._timings_cache: tuple[int, int, tuple[StepTiming, ...]] = (0, 0, ())

    def build(self) -> EmulatorStatus:
        rt = self.rt
        g = rt.gantry
        job = rt.sequencer or rt.last_job
        results = tuple(job.results) if job is not None else ()
        x, y, z = g.position_mm()
        return EmulatorStatus(
            state=rt.state,
            alarm_code=rt.safety.alarm.code,
            homed=g.homed,
            job_id_active=rt.sequencer.job_id if rt.sequencer is not None else 0,
            supply_remaining=rt.supply.remaining,
            supply_tray=f"{rt.supply.spec.rows}x{rt.supply.spec.cols}",
            x_mm=x,
            y_mm=y,
            z_mm=z,
            jaw_closed=g.jaw.closed,
            belt_run=rt.conveyor_link.belt_command[0] and rt.state not in (State.ESTOP, State.ALARM),
            plc_heartbeat=rt.heartbeat & 0xFFFF,
            command_ack_seq=rt.ack_seq,
            command_result=rt.ack.result,
            command_message=rt.ack.message,
            cell_results=results,
            cells_done_set=frozenset(i for i, r in enumerate(results) if r in _FINISHED),
            capture_seq=rt.conveyor_link.captures,
            station_capture_seq=rt.conveyor_link.station_capture,
            estop_coil=rt.safety.estop_coil,
            inputs=self._inputs(),
            parameters=rt.params.snapshot(),
            scan=rt.clock.stats(),
            now_s=rt.clock.now_s,
            plc_time_ms=round((rt.clock.now_s - rt.powered_up_s) * 1000),  # since power-up (the contract)
            power_ups=rt.power_ups,
            step=rt.sequencer.step_name if rt.sequencer is not None else "",
            **self._job_figures(job),
        )

    def _job_figures(self, job: Sequencer | None) -> dict:
        """The counters, times and timings of the job in hand or the last job (zeros before the first)."""
        counts = job.counts if job is not None else {}
        return {
            "last_job_id": job.job_id if job is not None else 0,
            "job_time_s": job.elapsed_s(self.rt.clock.now_s) if job is not None else 0.0,
            "job_tray": f"{job.spec.rows}x{job.spec.cols}" if job is not None else "",
            "cells_done": job.cells_done if job is not None else 0,
            "culled_ok": counts.get("culled_ok", 0),
            "cull_failed": counts.get("cull_failed", 0),
            "replanted_ok": counts.get("replanted_ok", 0),
            "replant_failed": counts.get("replant_failed", 0),
            "step_timings": self._timings(job),
            "cell_cycle_s": dict(job.cycle_s) if job is not None else {},
            "cell_supply_cell": dict(job.supply_cells) if job is not None else {},
        }

    def _inputs(self) -> PlcInputs:
        inputs, g = self.rt.seen, self.rt.gantry
        return PlcInputs(
            sensor1=inputs.sensor1, sensor2=inputs.sensor2, estop_input=inputs.estop_pressed,
            x_home=g.x.drive.home_switch, y_home=g.y.drive.home_switch, z_home=g.z.drive.home_switch,
            jaw_gripping=inputs.jaw_gripping, supply_present=inputs.supply_present, belt_moving=inputs.belt_moving,
        )

    def _timings(self, job: Sequencer | None) -> tuple[StepTiming, ...]:
        if job is None:
            return ()
        key_id, length, cached = self._timings_cache
        if key_id == id(job) and length == len(job.timings):
            return cached
        timings = tuple(StepTiming(*t) for t in job.timings)
        self._timings_cache = (id(job), len(job.timings), timings)
        return timings
