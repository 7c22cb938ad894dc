"""`cullreplant host`: run the host (camera, classifier, job over the bus, records) until stopped."""

from __future__ import annotations

import argparse
import signal
import threading
import time

from cullreplant.commands.common import add_config_option, config_from


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--plc", metavar="URL",
                        help="modbus-tcp://HOST:PORT[?unit=1], modbus-rtu:///dev/ttyX?baud=19200&parity=E or "
                             "canopen://INTERFACE/CHANNEL?node=N (default: the configured Modbus TCP address)")
    parser.add_argument("--camera", metavar="SOURCE", help="image file, folder, camera index, RTSP/MJPEG or snapshot URL "
                                                            "({capture_seq} is replaced by the trigger's number)")
    parser.add_argument("--verify-camera", metavar="SOURCE", help="work-station camera for the re-image after each job")
    parser.add_argument("--model", metavar="PATH", help="CNN checkpoint (default: classifier.model_path; threshold if none)")
    parser.add_argument("--db", metavar="PATH", help="SQLite records (default: host.db_path)")
    parser.add_argument("--no-web", action="store_true", help="do not start the dashboard")
    parser.add_argument("--status-every", type=float, default=5.0, metavar="S",
                        help="print a status line every S seconds (0: never)")
    add_config_option(parser)


def quiet_bus_logs() -> None:
    """pymodbus logs every lost request on the console; the host reports link trouble as alarms instead."""
    import logging

    logging.getLogger("pymodbus").setLevel(logging.CRITICAL)


def default_plc_url(config) -> str:
    return f"modbus-tcp://{config.bus.modbus_tcp}?unit={config.bus.unit_id}&word_order={config.bus.word_order}"


def run(args: argparse.Namespace) -> int:
    from host.service import HostService

    config = config_from(args)
    quiet_bus_logs()
    service = HostService(
        config, plc_url=args.plc or default_plc_url(config), camera_source=args.camera, model_path=args.model,
        db_path=args.db, verify_camera_source=args.verify_camera,
    )
    service.start()
    stopping = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stopping.set())
    dashboard = None if args.no_web else start_dashboard(service, config)
    print(f"host: PLC {service.plc_url}, camera {service.camera_source}, records {service.db_path}, "
          f"classifier {service.analyser.note}", flush=True)
    try:
        while not stopping.wait(args.status_every or 3600):
            print(status_line(service.snapshot()), flush=True)
    finally:
        if dashboard is not None:
            dashboard.stop()
        service.stop()
    return 0


def start_dashboard(service, config):
    """The dashboard (issue #9) when it is built; until then the host runs without it and says so."""
    try:
        from web.server import DashboardServer
    except ImportError:
        print("host: the dashboard is not built yet (issue #9): running without it", flush=True)
        return None
    server = DashboardServer(service, config)
    server.start()
    print(f"host: dashboard at {server.url}", flush=True)
    return server


def status_line(snapshot: dict) -> str:
    machine = snapshot.get("machine") or {}
    links = snapshot["links"]
    totals = snapshot["totals"]
    alarms = ", ".join(a["name"] for a in snapshot["alarms"]) or "none"
    return (
        f"{time.strftime('%H:%M:%S')} PLC {_link(links['plc'])} state {machine.get('state', '?')} | "
        f"camera {_link(links['camera'])} | "
        f"trays {totals['trays']} Q {_pct(totals['Q_pct'])} verified {_pct(totals['Q_verified_pct'])} | alarms {alarms}"
    )


def _link(link: dict) -> str:
    if link["ok"]:
        return "up"
    return "DOWN" if link["failures"] else "not used yet"


def _pct(value) -> str:
    return "-" if value is None else f"{value:.1f}%"
