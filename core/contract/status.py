"""The PLC's status as the contract publishes it (its input registers), in engineering units: one type for both sides.

The host's bus client decodes a status read into it; the emulator's own status (plc_emulator/status.py)
extends it with what only the emulator can show (the scan, the job's steps, the parameters in force).
"""

from __future__ import annotations

from dataclasses import dataclass

from core.contract.vocabulary import ALARM_BY_CODE, CommandResult, State


@dataclass(frozen=True, kw_only=True)
class PlcStatus:
    state: State
    alarm_code: int
    command_ack_seq: int
    command_result: CommandResult
    plc_heartbeat: int
    job_id_active: int  # 0: no job in hand
    last_job_id: int = 0  # the job in hand, or the last one: whose counters, results and times these are (0: none yet)
    job_time_s: float = 0.0  # PLC time that job took from START_JOB to its end (so far, while it runs)
    cells_done: int
    culled_ok: int
    cull_failed: int
    replanted_ok: int
    replant_failed: int
    supply_remaining: int
    x_mm: float
    y_mm: float
    z_mm: float
    capture_seq: int
    station_capture_seq: int
    plc_time_ms: int = 0  # the PLC's clock (u32 ms on the bus, wraps)
    power_ups: int = 0  # the PLC's boots (retained, u16): a change is a reboot

    @property
    def alarm_name(self) -> str:
        info = ALARM_BY_CODE.get(self.alarm_code)
        return info.name if info else f"UNKNOWN_{self.alarm_code}"

    @property
    def alarm_text(self) -> str:
        info = ALARM_BY_CODE.get(self.alarm_code)
        return info.text if info else "alarm code not in this table"
