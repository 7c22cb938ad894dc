"""Dashboard figures in a real browser (Debian's chromium, headless): PLC state change -> page, page load, update rate.

The line is real: PLC runtime + bench world + Modbus TCP (the emulator, in this process so its state changes
can be timestamped where they happen), the HostService reading it over the bus at bus.status_rate_hz, the
dashboard's SSE stream, and the page's JS. A watcher thread polls the runtime's state every millisecond and
stamps each change with the wall clock; the page stamps the moment its state text changes
(performance.timeOrigin + performance.now(), the same clock). The state changes are IDLE <-> MANUAL toggles
written straight to the runtime, so the host's command path is not part of the figure.
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

from core.contract.vocabulary import Command

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--no-first-run"]
TOKEN = "bench-bench-bench-bench"
STAMP_STATE_CHANGES = """() => {
  window.__stateStamps = [];
  const node = document.querySelector('#state-badge');
  new MutationObserver(() => window.__stateStamps.push([node.dataset.state, performance.timeOrigin + performance.now()]))
    .observe(node, {attributes: true, attributeFilter: ['data-state']});
}"""


class StateWatcher:
    """Wall-clock stamps of the runtime's state changes, polled every millisecond."""

    def __init__(self, runtime):
        self.runtime = runtime
        self.stamps: list[tuple[str, float]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        last = None
        while not self._stop.is_set():
            state = self.runtime.status().state.name
            if state != last:
                self.stamps.append((state, time.time()))
                last = state
            time.sleep(0.001)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join(2)


def _ms(samples: list[float]) -> dict:
    ordered = sorted(samples)
    return {"median": round(statistics.median(ordered), 1), "max": round(ordered[-1], 1),
            "p90": round(ordered[int(0.9 * (len(ordered) - 1))], 1)}


def run(quick: bool = False) -> dict:
    from playwright.sync_api import sync_playwright

    from cullreplant.virtual_line import LiveHost
    from web.passwords import Passwords
    from web.server import DashboardServer

    toggles = 6 if quick else 30
    loads = 3 if quick else 10
    folder = Path(tempfile.mkdtemp(prefix="bench-web-"))
    live = LiveHost(folder)
    server = DashboardServer(live.service, live.config, port=0, passwords=Passwords({}, token=TOKEN),
                             announce=lambda text: None).start()
    figures: dict = {"browser": "chromium (headless, Playwright)", "status_rate_hz": live.config.bus.status_rate_hz}
    try:
        with sync_playwright() as playwright:
            browser = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            page = browser.new_context(viewport={"width": 1280, "height": 900}, bypass_csp=True).new_page()
            page.goto(server.url)
            page.fill("#password", TOKEN)
            page.click("#login-button")
            page.wait_for_function("window.__liveVersion !== undefined")
            figures.update(_page_loads(page, server.url, loads))
            figures.update(_homing_updates(page, live))
            figures.update(_state_latency(page, live, toggles))
            browser.close()
    finally:
        server.stop()
        live.stop()
    return figures


def _page_loads(page, url: str, loads: int) -> dict:
    """From navigation to the first live snapshot drawn (and the browser's own load event)."""
    first_snapshot, load_event, weight = [], [], []
    for _ in range(loads):
        started = time.perf_counter()
        page.goto(url)
        page.wait_for_function("window.__liveVersion !== undefined")
        first_snapshot.append((time.perf_counter() - started) * 1e3)
        nav = page.evaluate("() => performance.getEntriesByType('navigation')[0].toJSON()")
        load_event.append(nav["loadEventEnd"] - nav["startTime"])
        weight.append(page.evaluate(
            "() => performance.getEntriesByType('resource').reduce((n, r) => n + r.decodedBodySize, 0) + "
            "performance.getEntriesByType('navigation')[0].decodedBodySize"))
    return {
        "page_load_event_ms": _ms(load_event),
        "page_to_first_live_snapshot_ms": _ms(first_snapshot),
        "page_weight_kb": round(max(weight) / 1024, 1),
    }


def _homing_updates(page, live) -> dict:
    """Live updates the page receives per second while the axes move (homing)."""
    start = page.evaluate("window.__liveUpdates")
    t0 = time.monotonic()
    answer = live.service.command("home", user="bench")
    assert answer["ok"], answer
    live.wait(lambda: live.runtime.status().state.name == "HOMING", 10, "homing starts")
    live.wait(lambda: live.runtime.status().state.name == "IDLE", 120, "homing ends")
    seconds = time.monotonic() - t0
    updates = page.evaluate("window.__liveUpdates") - start
    return {"updates_per_s_while_moving": round(updates / seconds, 1), "homing_s": round(seconds, 1)}


def _state_latency(page, live, toggles: int) -> dict:
    """PLC state change (stamped in the runtime) -> the page's state badge changed (stamped in the page)."""
    runtime = live.runtime
    seq = 40000
    page.evaluate(STAMP_STATE_CHANGES)
    samples = []
    with StateWatcher(runtime) as watcher:
        for n in range(toggles):
            target = "MANUAL" if n % 2 == 0 else "IDLE"
            seq += 1
            runtime.command(seq, Command.MANUAL_ON if target == "MANUAL" else Command.MANUAL_OFF)
            page.wait_for_function(f"window.__stateStamps.some(s => s[0] === '{target}' && s[1] > 0) && "
                                   f"document.querySelector('#state-badge').dataset.state === '{target}'", timeout=10_000)
            time.sleep(0.3 + 0.05 * (n % 5))  # toggles out of step with the 20 Hz reading
        page_stamps = page.evaluate("window.__stateStamps")
        plc_stamps = list(watcher.stamps)
    for state, plc_t in plc_stamps:
        if state not in ("MANUAL", "IDLE"):
            continue
        later = [t_ms / 1e3 for s, t_ms in page_stamps if s == state and t_ms / 1e3 >= plc_t]
        if later:
            samples.append((min(later) - plc_t) * 1e3)
    samples = samples[-toggles:]
    return {"plc_state_change_to_page_ms": _ms(samples), "samples": len(samples), "target_ms": 500}


if __name__ == "__main__":
    import json

    print(json.dumps(run(quick="--quick" in sys.argv), indent=1))
