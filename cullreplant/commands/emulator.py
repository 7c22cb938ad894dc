"""`cullreplant emulator`: the PLC emulator (Modbus TCP/RTU, CANopen) with the conveyor, bench world and lab server."""

from __future__ import annotations

import argparse
import sys

from cullreplant.commands.common import add_config_option, config_from


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--modbus-tcp", metavar="HOST:PORT", help="Modbus TCP server (default bus.modbus_tcp, 127.0.0.1:5020)")
    parser.add_argument("--no-modbus-tcp", action="store_true", help="no Modbus TCP server")
    parser.add_argument("--modbus-rtu", metavar="DEVICE[,BAUD,PARITY]", help="Modbus RTU server on a serial line (e.g. /dev/ttyUSB0,19200,E)")
    parser.add_argument("--canopen", metavar="INTERFACE:CHANNEL[,NODE]", help="CANopen slave (e.g. socketcan:can0,5 or serial:/tmp/ttyCAN,5)")
    parser.add_argument("--lab-http", metavar="HOST:PORT", help="bench camera and lab interface (default plc.lab_http)")
    parser.add_argument("--speed-factor", type=float, metavar="F", help="1 real time, N faster, 0 as fast as possible")
    parser.add_argument("--seed", type=int, metavar="N", help="seed of the bench world and pick physics")
    parser.add_argument("--trays", type=int, metavar="N", help="feed N seeded trays, then stop feeding (default: no end)")
    parser.add_argument("--scenario", metavar="FILE", help="scenario TOML scripting trays, faults and timings (conveyor/scenarios/)")
    parser.add_argument("--fault", action="append", default=[], metavar="NAME=VALUE",
                        help="inject a bench fault at start-up (repeatable), e.g. x_stall=true, bus_drop_probability=0.1")
    parser.add_argument("--faults", action="store_true", help="list every fault with the values it takes, and exit")
    add_config_option(parser)


def plan_from(args: argparse.Namespace, config):
    from core.errors import UserError
    from plc_emulator.bench_faults import parse_assignment
    from plc_emulator.canopen_slave import parse_canopen_target
    from plc_emulator.modbus_server import parse_rtu_line
    from plc_emulator.process import EmulatorPlan, parse_host_port

    bus = config.bus
    tcp_text = None if args.no_modbus_tcp else (args.modbus_tcp or bus.modbus_tcp or None)
    rtu_text = args.modbus_rtu or (f"{bus.rtu_device},{bus.rtu_baudrate},{bus.rtu_parity}" if bus.rtu_device else None)
    canopen_text = args.canopen or (f"{bus.canopen_interface}:{bus.canopen_channel},{bus.canopen_node}"
                                    if bus.canopen_interface else None)
    lab_text = args.lab_http if args.lab_http is not None else (config.plc.lab_http or None)
    speed = config.plc.speed_factor if args.speed_factor is None else args.speed_factor
    if not 0 <= speed <= 1000:
        raise UserError(f"--speed-factor {speed:g}: allowed 0 .. 1000")
    plan = EmulatorPlan(
        modbus_tcp=parse_host_port(tcp_text, "--modbus-tcp") if tcp_text else None,
        modbus_rtu=parse_rtu_line(rtu_text) if rtu_text else None,
        canopen=parse_canopen_target(canopen_text) if canopen_text else None,
        lab_http=parse_host_port(lab_text, "--lab-http") if lab_text else None,
        speed_factor=speed,
        seed=config.plc.seed if args.seed is None else args.seed,
        faults=tuple(parse_assignment(text) for text in args.fault),
    )
    if not (plan.modbus_tcp or plan.modbus_rtu or plan.canopen):
        raise UserError("no bus to serve: give --modbus-tcp, --modbus-rtu or --canopen")
    return plan


def print_faults() -> None:
    from plc_emulator.bench_faults import catalogue

    rows = catalogue()
    width = max(len(name) for name, *_ in rows)
    print("Bench faults: --fault NAME=VALUE at start-up, POST /lab/faults {NAME: VALUE}, or [[fault]] at_s = T, NAME = VALUE")
    for name, part, allowed, doc in rows:
        print(f"  {name:<{width}}  {part:<5}  {allowed:<36}  {doc}")


def run(args: argparse.Namespace) -> int:
    from conveyor.scenario import with_bench_options
    from plc_emulator.process import Emulator

    if args.faults:
        print_faults()
        return 0
    config = with_bench_options(config_from(args), trays=args.trays, scenario=args.scenario)
    emulator = Emulator(config, plan_from(args, config)).start()
    try:
        for line in emulator.describe():
            print(line)
        print("ready", flush=True)
        sys.stdout.flush()
        emulator.run_until_signalled()
    finally:
        emulator.stop()
    return 0
