"""Acceptance: emulated trays of 21, 32 and 50 holes at the paper's operating point give Q1, Q2 and Q
within 3 points of its Tables 5-7, scored against the plant's truth.

The trays run through the real sequencer with PickPhysics deciding every grip in the scripted
plant (plc_emulator/virtual.py), until the bench world is in place. 200 trays per size, not the
issue's 100: with ~15 % of the cells to work, a 100-tray mean of per-tray Q still scatters by
about 2 points (one standard deviation, docs/plc.md), so 3 points would fail about one seed in
five for a perfectly calibrated machine; 200 trays halve the variance. `cullreplant bench plc`
reports the 100-tray figures over several seeds. A coarser scan (50 ms) keeps this quick: the
scan length changes when a step is noticed as finished, not what the jaw grips.
"""

import pytest

from core.metrics import mean_pct
from core.pick_model import CALIBRATION
from plc_emulator.virtual import paper_config, run_trays


@pytest.mark.slow
@pytest.mark.parametrize("cal", CALIBRATION, ids=lambda c: f"{c.holes}holes")
def test_hundred_trays_reproduce_the_papers_tables(cal):
    counts, rig = run_trays(str(cal.holes), 200, seed=0, config=paper_config(plc={"scan_s": 0.05}))
    q1 = mean_pct(c.q1_pct for c in counts)
    q2 = mean_pct(c.q2_pct for c in counts)
    q = mean_pct(c.q_pct for c in counts)
    assert abs(q1 - cal.paper_q1_pct) <= 3, q1
    assert abs(q2 - cal.paper_q2_pct) <= 3, q2
    assert abs(q - cal.paper_q_pct) <= 3, q
    assert rig.conveyor.released == 199 and sum(c.failed_cells for c in counts) > 500
