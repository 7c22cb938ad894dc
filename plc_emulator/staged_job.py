"""The job as the host has staged it so far, and its checks: per write (Refused) and as a whole at START_JOB.

The staged value is a core.contract.job.JobRequest; each write makes a new one (never half an
update). A new cull mask clears the replant mask and the order unless given in the same write,
so a host that never uses them is never surprised.
"""

from __future__ import annotations

import dataclasses
from collections import Counter
from collections.abc import Iterable

from core.config import MachineConfig
from core.contract.job import JobRequest
from core.contract.vocabulary import CommandResult
from core.tray import MAX_CELLS, MAX_COLS, MAX_ROWS, TraySpec, TraySpecError
from plc_emulator.refused import Refused

NOTHING_STAGED = JobRequest()


class JobRefused(Exception):
    """START_JOB's answer for a staged job it cannot run: the result code and why."""

    def __init__(self, result: CommandResult, message: str) -> None:
        super().__init__(message)
        self.result = result


def restage(staged: JobRequest, *, job_id: int | None = None, tray_rows: int | None = None, tray_cols: int | None = None,
            cull_mask: Iterable[int] | None = None, replant_mask: Iterable[int] | None = None,
            cull_order: Iterable[int] | None = None) -> JobRequest:
    """The staged job with these parts changed, or Refused (naming what is wrong) and the old one stands."""
    changes: dict = {}
    if job_id is not None:
        if not 1 <= int(job_id) <= 0xFFFFFFFF:
            raise Refused("illegal_value", f"job_id {job_id} must lie in 1 .. 4294967295")
        changes["job_id"] = int(job_id)
    for key, value, high in (("tray_rows", tray_rows, MAX_ROWS), ("tray_cols", tray_cols, MAX_COLS)):
        if value is not None:
            if not 1 <= int(value) <= high:
                raise Refused("illegal_value", f"{key} {value} must lie in 1 .. {high}")
            changes[key] = int(value)
    job = dataclasses.replace(staged, **changes)
    if job.tray_rows * job.tray_cols > MAX_CELLS:
        raise Refused("illegal_value", f"a {job.tray_rows}x{job.tray_cols} tray has more than {MAX_CELLS} cells")
    if cull_mask is not None:
        job = dataclasses.replace(job, cull_mask=_cells_in_tray("cull_mask", cull_mask, job), replant_mask=frozenset(),
                                  cull_order=())
    if replant_mask is not None:
        job = dataclasses.replace(job, replant_mask=_cells_in_tray("replant_mask", replant_mask, job))
    if cull_order is not None:
        job = dataclasses.replace(job, cull_order=_checked_order(tuple(int(i) for i in cull_order), job.cull_mask))
    return job


def startable(staged: JobRequest, config: MachineConfig) -> TraySpec:
    """The tray of a staged job START_JOB can run, else JobRefused (INVALID_JOB) with the first problem."""
    if not staged.job_id:
        raise JobRefused(CommandResult.REFUSED_INVALID_JOB, "START_JOB refused: no job_id staged")
    if not staged.tray_rows or not staged.tray_cols:
        raise JobRefused(CommandResult.REFUSED_INVALID_JOB, "START_JOB refused: tray_rows and tray_cols are not staged")
    try:
        spec = config.tray.tray_spec(f"{staged.tray_rows}x{staged.tray_cols}")
    except TraySpecError as exc:
        raise JobRefused(CommandResult.REFUSED_INVALID_JOB, f"START_JOB refused: {exc}") from None
    outside = sorted(i for i in staged.cull_mask if i >= spec.cell_count)
    if outside:
        raise JobRefused(CommandResult.REFUSED_INVALID_JOB,
                         f"START_JOB refused: cull_mask cell {outside[0]} is outside tray {spec.name}")
    stray = sorted(staged.replant_mask - staged.cull_mask)
    if stray:
        raise JobRefused(CommandResult.REFUSED_INVALID_JOB,
                         f"START_JOB refused: replant_mask cell {stray[0]} is not in cull_mask")
    return spec


def staged_spec(staged: JobRequest, config: MachineConfig) -> TraySpec | None:
    """The staged tray, if one is staged and valid (the supply tray a SUPPLY_REPLACED without a job brings)."""
    if not staged.tray_rows or not staged.tray_cols:
        return None
    try:
        return config.tray.tray_spec(f"{staged.tray_rows}x{staged.tray_cols}")
    except TraySpecError:
        return None


def _cells_in_tray(name: str, mask: Iterable[int], staged: JobRequest) -> frozenset[int]:
    """The mask's cells, refused (naming the first cell outside) unless all lie in the staged tray."""
    cells = frozenset(int(i) for i in mask)
    limit = staged.tray_rows * staged.tray_cols
    outside = sorted(i for i in cells if not 0 <= i < limit)
    if outside:
        raise Refused("illegal_value", f"{name} cell {outside[0]} is outside the staged "
                                       f"{staged.tray_rows}x{staged.tray_cols} tray (cells 0 .. {limit - 1})")
    return cells


def _checked_order(order: tuple[int, ...], cull_mask: frozenset[int]) -> tuple[int, ...]:
    """An order to work a job in: the cull mask's cells, each once (empty: row-major)."""
    if not order:
        return order
    twice = sorted(i for i, n in Counter(order).items() if n > 1)
    stray = sorted(set(order) - cull_mask)
    missing = sorted(cull_mask - set(order))
    if twice or stray or missing:
        what = (f"lists cell {twice[0]} twice" if twice else f"cell {stray[0]} is not in the staged cull_mask" if stray
                else f"leaves out cell {missing[0]} of the cull_mask")
        raise Refused("illegal_value", f"cull_order {what}: give the cull_mask's {len(cull_mask)} cells, each once "
                                       "(or none: row-major)")
    return order
