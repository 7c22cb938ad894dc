"""Faults on the page, in a real browser (Debian's chromium, headless, Playwright) on the real demo line (issue 14):
the e-stop recovery an operator does (E-STOP, Reset alarm, Home, Start: the tray is finished), and the loss of
the controller (its process killed: the page says in words that the controller is lost, stays logged in, and
shows it back once the demo has started it again, a "PLC power cycle").

The rig is tests/test_browser.py's: the demo's own code starts the emulator as its own process and the host,
with the dashboard in front; here the demo's session secret comes from its work folder, as `cullreplant demo`'s.
"""

from __future__ import annotations

import os
import shutil

import pytest
from web_rig import CHROMIUM, demo_loop

pytestmark = [pytest.mark.browser, pytest.mark.slow]

TOKEN = "test-abcd-efgh-jkm2"
SPEED = 4.0


@pytest.fixture(scope="module")
def line(tmp_path_factory):
    if not shutil.which(CHROMIUM) and not os.path.exists(CHROMIUM):
        pytest.skip("chromium is not installed (make test installs it)")
    from web_rig import line_config

    from cullreplant.commands.demo import Demo, session_secret
    from web.passwords import Passwords
    from web.server import DashboardServer

    config = line_config(plc={"speed_factor": SPEED, "seed": 4}, tray={"spec": "21"}, host={"reconnect_max_s": 1.0})
    workdir = tmp_path_factory.mktemp("demo")
    demo = Demo(config, workdir, trays=0, speed=SPEED, seed=4, headless=True, quiet=True)
    demo.start()
    demo.headless = False  # the dashboard's demo from here on: after a power cycle the operator homes and starts
    demo.passwords = Passwords({}, token=TOKEN)
    demo.server = DashboardServer(demo.service, config, port=0, passwords=demo.passwords, secret_key=session_secret(workdir),
                                  announce=lambda line: None).start()
    # after a power cycle the dead emulator is started again; supply trays replaced
    with demo_loop(demo, demo.watch_emulator, demo._operator, period_s=0.2):
        yield demo


@pytest.fixture(scope="module")
def page(line):
    from web_rig import browser_page

    with browser_page({"width": 1280, "height": 900}) as page:
        yield page


def _words_are(page, text: str, timeout_ms: int) -> None:
    page.wait_for_function(f"document.querySelector('#state-words').textContent.startsWith({text!r})", timeout=timeout_ms)


def _home_and_start(page) -> None:
    page.click('[data-command="home"]')
    _words_are(page, "stopped (homed)", 90_000)
    page.click('[data-command="auto_on"]')
    _words_are(page, "running", 15_000)


def _running(page) -> None:
    """The line in auto, as the test before leaves it: where that test stopped short of its Home and Start (it
    failed), they are done here, so one failure is reported once and not again by every test after it."""
    page.wait_for_selector('#link-plc[data-ok="true"]', timeout=60_000)
    if not page.inner_text("#state-words").startswith("running"):
        _words_are(page, "not homed yet", 20_000)
        _home_and_start(page)


def test_estop_mid_job_then_reset_home_start_finishes_the_tray(page, line):
    service = line.service
    page.goto(line.server.url)
    page.fill("#password", TOKEN)
    page.click("#login-button")
    page.wait_for_selector('#link-plc[data-ok="true"]', timeout=30_000)
    _home_and_start(page)
    view = service.plc.wait_for(lambda v: v.status.state.name == "AUTO_WORKING" and v.status.cells_done >= 1, 120)
    assert view is not None, "no job under way"
    page.click("#estop")
    page.wait_for_selector('#state-badge[data-state="ESTOP"]', timeout=10_000)
    assert service.plc.wait_for(lambda v: service.line.tray_in_hand() is not None
                                and service.line.tray_in_hand()["phase"] == "interrupted", 20) is not None
    tray_id = service.line.tray_in_hand()["tray_id"]
    page.click('[data-command="reset_alarm"]')
    page.wait_for_function("document.querySelector('#state-badge').dataset.state === 'BOOT'", timeout=15_000)
    _home_and_start(page)
    assert service.plc.wait_for(lambda v: service.records.tray(tray_id).status == "done", 180) is not None
    page.click('[data-tab="statistics"]')
    page.wait_for_selector("#tray-table td.status-done", timeout=20_000)
    records = service.records
    decided = sorted(c.idx for c in records.cells(tray_id, 0) if c.action == "cull")
    cut, rest, *_ = records.jobs(tray_id)
    assert cut.status == "stopped" and rest.status == "done"
    done_first = {op.idx for op in records.operations(tray_id) if op.job_row == cut.id}
    assert sorted(done_first | set(rest.cells)) == decided and not done_first & set(rest.cells)
    page.click('[data-tab="control"]')


def test_the_page_says_the_controller_is_lost_stays_logged_in_and_shows_it_back(page, line):
    first_emulator = line.emulator
    first_emulator.kill()  # the controller's process dies (power lost); the demo starts it again
    page.wait_for_selector('#alarm-banner[data-kind="controller-lost"]', timeout=20_000)
    text = page.inner_text("#alarm-banner")
    assert "The machine's controller does not answer since " in text and "check its power and cable" in text
    assert "Modbus" not in text and "exception" not in text.lower()  # words, not the bus error
    assert page.get_attribute("#link-plc", "data-ok") == "false"
    assert page.get_attribute("#state-badge", "data-state") == "unknown"  # no green "running" while offline
    page.wait_for_selector('#link-plc[data-ok="true"]', timeout=60_000)  # the demo started it again
    assert line.emulator is not first_emulator and line.power_cycles
    page.wait_for_function("document.querySelector('#alarm-banner').dataset.kind !== 'controller-lost'", timeout=10_000)
    assert "/login" not in page.url  # still logged in as operator, across the power cycle
    _words_are(page, "not homed yet", 15_000)  # the fresh controller lost its state: nobody homes it but the operator
    assert page.is_enabled('[data-command="home"]')
    _home_and_start(page)


def test_a_plc_power_cycle_mid_job_the_page_says_so_and_the_host_resumes(page, line):
    """The emulator's `plc_power_cycle` fault (issue 14 acceptance): the PLC's memory lost mid-job, its bus silent
    while it boots; the bench world and the records kept. The page stays up and logged in, says the controller is
    lost while it boots, then shows it back unhomed; after Home and Start the line works again, no record lost."""
    service = line.service
    _running(page)
    before = {t["tray_id"] for t in service.records.tray_rows()}
    view = service.plc.wait_for(lambda v: v.status.state.name == "AUTO_WORKING" and v.status.cells_done >= 1, 180)
    assert view is not None, "no job under way"
    cut = service.line.tray_in_hand()["tray_id"]
    line.lab.post("/lab/faults", {"plc_power_cycle": 4})
    page.wait_for_selector('#alarm-banner[data-kind="controller-lost"]', timeout=20_000)
    assert "check its power and cable" in page.inner_text("#alarm-banner")
    page.wait_for_selector('#link-plc[data-ok="true"]', timeout=60_000)
    _words_are(page, "not homed yet", 20_000)
    assert "/login" not in page.url
    _home_and_start(page)
    assert service.plc.wait_for(lambda v: v.status.state.name == "AUTO_WORKING", 180) is not None  # working again
    assert before <= {t["tray_id"] for t in service.records.tray_rows()}  # no record lost
    # the tray whose job the reboot cut ends in a true state, with the reason, never "done" nor open for ever
    assert service.plc.wait_for(lambda v: service.records.tray(cut).status != "open", 60) is not None
    closed = service.records.tray(cut)
    assert closed.status == "interrupted" and closed.close_reason, (closed.status, closed.close_reason)


def test_a_restarted_dashboard_keeps_the_login_and_its_token_stays_spent(page, line):
    """A restart of the demo's dashboard (a new app, the secret read again from the work folder): the open tab
    stays logged in; the start-up token it was opened with is not a password for another browser."""
    from cullreplant.commands.demo import session_secret
    from web.passwords import Passwords
    from web.server import DashboardServer

    port = line.server.port
    line.server.stop()
    line.passwords = Passwords({}, token="test-nnnn-pppp-qqq2")  # a new start prints a new one-time token
    line.server = DashboardServer(line.service, line.config, port=port, passwords=line.passwords,
                                  secret_key=session_secret(line.workdir), announce=lambda text: None).start()
    page.reload()
    page.wait_for_selector('#link-plc[data-ok="true"]', timeout=30_000)
    assert "/login" not in page.url and page.is_visible("#estop")
    other = page.context.browser.new_context().new_page()
    try:
        other.goto(line.server.url)
        other.fill("#password", TOKEN)  # spent by the first login, and gone with the old start
        other.click("#login-button")
        other.wait_for_function("document.querySelector('#login-message').textContent.length > 0", timeout=10_000)
        assert "/login" in other.url
    finally:
        other.context.close()
