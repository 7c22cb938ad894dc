"""docs/configuration.md, rendered from the schema so the manual cannot drift from the code."""

from __future__ import annotations

from core.config import options


def render_markdown() -> str:
    lines = [
        "# Configuration",
        "",
        "One TOML file over built-in defaults configures the whole suite (host, PLC emulator, conveyor, classifier,",
        "dashboard). Every key is checked when the file is loaded: an unknown key, a value of the wrong type or out of its",
        "range is refused with a message naming the key and what is allowed.",
        "",
        "- `cullreplant config --show [--config FILE]` prints the effective configuration (a valid file to start from).",
        "- `cullreplant config --check FILE` validates a file.",
        "",
        "Machine coordinates: X along the gantry beam (across the conveyor), Y along the conveyor, Z downwards from the",
        "home switch at the top. Tray coordinates: mm from the tray's outer top-left corner, x along a row, y across rows.",
        "",
        "This page is generated from the schema (`cullreplant config --markdown`); a test fails if it drifts.",
        "",
    ]
    section = None
    for info in options():
        table, _, key = info.key.rpartition(".")
        if table != section:
            section = table
            lines += ["", f"## [{table}]", "", "| key | default | unit | allowed | meaning |", "|---|---|---|---|---|"]
        if info.choices:
            allowed = ", ".join(f"`{c}`" for c in info.choices)
        elif info.min is not None or info.max is not None:
            allowed = f"{info.min:g} .. {info.max:g}"
        else:
            allowed = info.type_name
        default = f"`{info.default!r}`".replace("|", "\\|")
        lines.append(f"| `{key}` | {default} | {info.unit} | {allowed} | {info.doc} |")
    return "\n".join(lines) + "\n"
