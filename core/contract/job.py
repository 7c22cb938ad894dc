"""The job the host hands to the PLC: one value on both sides of the bus.

The host builds it and `PlcClient.stage_job(job)` writes it in the contract's order; the PLC
keeps what has been written so far as the same value (zeros and empty sets: not staged yet)
and checks it as a whole at START_JOB.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class JobRequest:
    """Cells are row-major indices (0-based, as the bus bitmaps).

    replant_mask: cells of the cull mask to replant without a cull (their plug is known gone);
    cull_order: the cull mask's cells, each once, in the order to work them (empty: row-major, the paper's)."""

    job_id: int = 0
    tray_rows: int = 0
    tray_cols: int = 0
    cull_mask: frozenset[int] = frozenset()
    replant_mask: frozenset[int] = frozenset()
    cull_order: tuple[int, ...] = ()

    @property
    def reordered(self) -> bool:
        """True when the order differs from row-major (only then is it written)."""
        return bool(self.cull_order) and list(self.cull_order) != sorted(self.cull_order)
