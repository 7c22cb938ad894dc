"""Bus URLs: modbus-tcp://HOST:PORT, modbus-rtu://DEVICE, canopen://INTERFACE/CHANNEL, with ?options."""

from __future__ import annotations

from dataclasses import dataclass, field
from urllib.parse import parse_qs, urlsplit

from host.bus.errors import BadUrl

SCHEMES = ("modbus-tcp", "modbus-rtu", "canopen")
OPTIONS = {
    "unit": int, "word_order": str, "timeout_s": float, "retries": int, "baud": int, "parity": str, "node": int,
    "heartbeat_s": float,
}


@dataclass(frozen=True)
class BusUrl:
    scheme: str
    target: str  # host:port, device path, or interface
    channel: str = ""  # canopen: python-can channel
    options: dict = field(default_factory=dict)

    def option(self, name: str, default):
        return self.options.get(name, default)


def parse_url(text: str) -> BusUrl:
    """Examples: modbus-tcp://127.0.0.1:5020?unit=1, modbus-rtu:///dev/ttyUSB0?baud=19200&parity=E,
    canopen://socketcan/can0?node=5, canopen://serial//tmp/ttyCAN?node=5."""
    parts = urlsplit(text)
    if parts.scheme not in SCHEMES:
        raise BadUrl(f"bus URL {text!r}: scheme must be one of {', '.join(s + '://' for s in SCHEMES)}")
    options = {}
    for key, values in parse_qs(parts.query, keep_blank_values=True).items():
        if key not in OPTIONS:
            raise BadUrl(f"bus URL {text!r}: unknown option {key!r}; known: {', '.join(OPTIONS)}")
        try:
            options[key] = OPTIONS[key](values[-1])
        except ValueError:
            raise BadUrl(f"bus URL {text!r}: option {key}={values[-1]!r} is not a {OPTIONS[key].__name__}") from None
    if options.get("word_order", "big") not in ("big", "little"):
        raise BadUrl(f"bus URL {text!r}: word_order must be big or little")
    if parts.scheme == "modbus-tcp":
        host, _, port = parts.netloc.rpartition(":")
        if not host or not port.isdigit() or not 0 < int(port) < 65536:
            raise BadUrl(f"bus URL {text!r}: expected modbus-tcp://HOST:PORT")
        return BusUrl(parts.scheme, f"{host}:{port}", options=options)
    if parts.scheme == "modbus-rtu":
        device = parts.netloc + parts.path
        if not device:
            raise BadUrl(f"bus URL {text!r}: expected modbus-rtu:///dev/DEVICE")
        return BusUrl(parts.scheme, device, options=options)
    if not parts.netloc or not parts.path[1:]:
        raise BadUrl(f"bus URL {text!r}: expected canopen://INTERFACE/CHANNEL (e.g. socketcan/can0)")
    return BusUrl(parts.scheme, parts.netloc, parts.path[1:], options)
