"""Issue 14 point 4 in a real browser (Debian's chromium, headless, driven by Playwright), on a tablet held upright
(768 x 1024): each command's answer shows beside the buttons that gave it, in sight without scrolling; "failed" means
one thing (S, the cells the first picture found bad) on the page and in the CSV; H says why it is missing and fills in
from a weighing; the e-stop's answer hangs under the top bar.

The line is the virtual line (cullreplant/virtual_line.py: the emulator in this process, the HostService over Modbus
TCP) with the dashboard's real server in front; the tests run in order, like an operator's shift.
"""

from __future__ import annotations

import csv
import io
import os
import shutil
from pathlib import Path

import pytest
from web_rig import CHROMIUM

pytestmark = [pytest.mark.browser, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[1]
ARTIFACTS = ROOT / "artifacts" / "browser"
TOKEN = "ui-test-abcd-efgh-jkmn"
UPRIGHT_TABLET = {"width": 768, "height": 1024}
ANSWERS = ("#answer-run", "#answer-alarm", "#answer-manual", "#answer-jog", "#answer-estop")


@pytest.fixture(scope="module")
def line(tmp_path_factory):
    if not shutil.which(CHROMIUM) and not os.path.exists(CHROMIUM):
        pytest.skip("chromium is not installed (make test installs it)")
    from web_rig import LiveHost, line_config

    from web.passwords import Passwords
    from web.server import DashboardServer

    live = LiveHost(tmp_path_factory.mktemp("ui"), line_config(plc={"speed_factor": 4.0, "seed": 3}, tray={"spec": "32"}))
    live.server = DashboardServer(live.service, live.config, port=0, passwords=Passwords({}, token=TOKEN),
                                  secret_key=os.urandom(32), announce=lambda text: None).start()
    yield live
    live.server.stop()
    live.stop()


@pytest.fixture(scope="module")
def page(line):
    from web_rig import browser_page

    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    with browser_page(UPRIGHT_TABLET) as page:
        page.goto(line.server.url)
        page.fill("#password", TOKEN)
        page.click("#login-button")
        page.wait_for_function("document.querySelector('#link-plc').dataset.ok === 'true'", timeout=30_000)
        yield page


def _in_sight(page, selector: str) -> dict:
    """Where a node is on the screen now (CSS px, viewport coordinates), and whether all of it is inside the screen."""
    return page.eval_on_selector(selector, """(node) => { const r = node.getBoundingClientRect();
        return {top: r.top, bottom: r.bottom, height: r.height,
                inside: r.height > 0 && r.top >= 0 && r.bottom <= window.innerHeight && r.left >= 0 && r.right <= window.innerWidth}; }""")


def _look_at(page, selector: str) -> None:
    """The operator looks at a button: it is in the middle of the screen (as after scrolling to its card)."""
    page.eval_on_selector(selector, "(node) => node.scrollIntoView({block: 'center'})")


def _press_and_read(page, command: str, answer: str, expected: str) -> None:
    """Press a command's button; its answer must appear in the line under the buttons that gave it, both in sight."""
    button = f'[data-command="{command}"]'
    page.wait_for_function(f"!document.querySelector('{button}').disabled", timeout=60_000)
    _look_at(page, button)
    page.click(button)
    page.wait_for_function(f"document.querySelector('{answer}').textContent === {expected!r}", timeout=15_000)
    pressed, said = _in_sight(page, button), _in_sight(page, answer)
    assert pressed["inside"] and said["inside"], (command, pressed, said)
    assert 0 <= said["top"] - pressed["bottom"] < 400, (command, pressed, said)  # under its own buttons, not a page away
    assert page.get_attribute(answer, "aria-live") == "polite" and page.get_attribute(answer, "role") == "status"
    others = [page.inner_text(other) for other in ANSWERS if other != answer]
    assert others == [""] * len(others), others  # one answer in sight: the latest


def test_each_answer_shows_under_the_buttons_that_gave_it_on_an_upright_tablet(page, line):
    _press_and_read(page, "home", "#answer-run", "Home: accepted")
    line.wait(lambda: line.state() == "IDLE", 120, "homed")
    _press_and_read(page, "manual_on", "#answer-manual", "Manual mode: accepted")
    page.wait_for_function("!document.querySelector('#jog').disabled", timeout=10_000)
    jog = '[data-jog="x"][data-sign="1"]'
    _look_at(page, jog)
    page.click(jog)
    page.wait_for_function("document.querySelector('#answer-jog').textContent.includes(': ')", timeout=15_000)
    pressed, said = _in_sight(page, jog), _in_sight(page, "#answer-jog")
    assert pressed["inside"] and said["inside"] and 0 <= said["top"] - pressed["bottom"] < 400, (pressed, said)
    assert page.inner_text("#answer-manual") == ""
    line.wait(lambda: line.runtime.status().state.name == "MANUAL", 10, "manual")
    _press_and_read(page, "manual_off", "#answer-manual", "Leave manual mode: accepted")
    _press_and_read(page, "auto_on", "#answer-run", "Start: accepted")
    page.screenshot(path=str(ARTIFACTS / "ui-answer-upright-tablet.png"))


def test_failed_means_s_on_the_page_and_in_the_csv_and_h_says_why_it_is_missing(page, line):
    page.click('[data-tab="statistics"]')
    page.wait_for_function("Number(document.querySelector('[data-total=\"trays_done\"]')?.textContent) >= 1",
                           timeout=180_000)
    heads = page.eval_on_selector_all("#tray-table th", "(nodes) => nodes.map((n) => n.textContent)")
    assert "Failed cells (S)" in heads and "Not put right (S1 + S2)" in heads and "Failed" not in heads
    labels = page.eval_on_selector_all("#totals dt", "(nodes) => nodes.map((n) => n.textContent)")
    assert [t for t in labels if "ailed" in t] == ["Failed cells, to replace (S)", "Cull failed (S1)"]
    assert page.inner_text('[data-total="H_pct"]') == "not weighed yet"
    done = page.locator("#tray-table tbody tr", has_text="done").first
    tray_id = int(done.get_attribute("data-tray"))
    on_page = int(done.locator('[data-col="failed_cells"]').inner_text())
    not_right = int(done.locator('[data-col="not_put_right"]').inner_text())
    answer = page.request.get(line.server.url.rstrip("/") + "/api/statistics.csv")
    assert answer.ok
    (row,) = [r for r in csv.DictReader(io.StringIO(answer.text())) if r["tray_id"] == str(tray_id)]
    assert int(row["failed_cells"]) == on_page  # one meaning: S, the first picture's bad cells
    assert int(row["not_culled"]) + int(row["replant_failed"]) == not_right
    # H: the plugs of that tray weighed before and after replanting
    page.select_option("#weigh-tray", str(tray_id))
    page.fill("#weigh-before", "80")
    page.fill("#weigh-after", "72")
    page.click("#weigh-save")
    page.wait_for_function("document.querySelector('#weigh-message').textContent.includes('H = 10.0 %')", timeout=10_000)
    page.wait_for_function("document.querySelector('[data-total=\"H_pct\"]').textContent.startsWith('10.0 %')",
                           timeout=10_000)
    assert "1 tray weighed" in page.inner_text('[data-total="H_pct"]')
    assert page.locator(f'#tray-table tr[data-tray="{tray_id}"] [data-col="H_pct"]').inner_text() == "10.0"
    page.screenshot(path=str(ARTIFACTS / "ui-statistics-upright-tablet.png"), full_page=True)


def test_the_estops_answer_hangs_under_the_top_bar_on_any_page(page, line):
    page.click('[data-tab="statistics"]')
    page.evaluate("window.scrollTo(0, document.body.scrollHeight)")
    page.click("#estop")
    page.wait_for_function("document.querySelector('#answer-estop').textContent.startsWith('E-STOP')", timeout=10_000)
    assert _in_sight(page, "#answer-estop")["inside"] and _in_sight(page, "#estop")["inside"]
    assert page.get_attribute("#answer-estop", "aria-live") == "assertive"
    line.wait(lambda: line.runtime.status().state.name == "ESTOP", 10, "the e-stop")
