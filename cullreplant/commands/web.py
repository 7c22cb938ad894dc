"""`cullreplant web`: the host with the operator's dashboard in front of it, until stopped.

The dashboard reaches the machine only through a HostService in the same process, so this
starts one (PLC link, camera, classifier, records) exactly as `cullreplant host` does, and
serves the dashboard on web.bind:web.port (127.0.0.1 unless --bind or --lan asks for more).
"""

from __future__ import annotations

import argparse

from cullreplant.commands.common import add_config_option, config_from


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--plc", metavar="URL", help="PLC address, e.g. modbus-tcp://127.0.0.1:5020 (default: bus.modbus_tcp)")
    parser.add_argument("--camera", metavar="SOURCE", help="camera: file, folder, index, RTSP/MJPEG or snapshot URL")
    parser.add_argument("--model", metavar="PATH", help="CNN checkpoint (default: classifier.model_path; threshold if none)")
    parser.add_argument("--db", metavar="PATH", help="SQLite records (default: host.db_path)")
    parser.add_argument("--bind", metavar="ADDRESS", help="address to listen on (default web.bind, 127.0.0.1)")
    parser.add_argument("--lan", action="store_true", help="listen on every network interface (0.0.0.0): tablets on the LAN")
    parser.add_argument("--port", type=int, metavar="N", help="TCP port (default web.port, 8080; 0 = any free port)")
    add_config_option(parser)


def run(args: argparse.Namespace) -> int:
    import signal
    import threading

    from core.errors import UserError
    from cullreplant.commands.host import default_plc_url
    from host.service import HostService
    from web.server import DashboardServer

    if args.lan and args.bind:
        raise UserError("give either --lan or --bind ADDRESS, not both")
    if args.port is not None and not 0 <= args.port <= 65535:
        raise UserError(f"--port must be 0..65535, got {args.port}")
    config = config_from(args)
    service = HostService(config, plc_url=args.plc or default_plc_url(config), camera_source=args.camera,
                          model_path=args.model, db_path=args.db)
    stopping = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stopping.set())
    service.start()
    try:
        server = DashboardServer(service, config, bind="0.0.0.0" if args.lan else args.bind, port=args.port,
                                 announce=lambda line: print(line, flush=True))
        with server:
            print(f"host: PLC {service.plc_url}, camera {service.camera_source}, classifier {service.analyser.note}", flush=True)
            stopping.wait()
    finally:
        service.stop()
    return 0
