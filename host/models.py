"""Switching the host to another classifier checkpoint between trays, and back.

A fine-tuned model (`cullreplant train --init`) is put in `host.models_dir`; the dashboard lists
the checkpoints there with the figures found beside each (`<name>.metrics.json` from training,
`<name>.eval.json` or `<name>-eval/metrics.json` from `cullreplant eval`), so the operator sees
them before switching. A switch is checked at once (the checkpoint must load) and takes effect
at the next capture, so a tray is never classified half by one model and half by another; the
previous model is kept to switch back to. Every switch, and the model that classified each
tray, are in the records (tables `model_switches`, `tray_models`).
"""

from __future__ import annotations

import json
import re
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from core.errors import UserError
from host.records import Records

SCHEMA_VERSION = 1
SCHEMA = """
CREATE TABLE IF NOT EXISTS model_switches (
    id INTEGER PRIMARY KEY,
    t_s REAL NOT NULL,
    user TEXT NOT NULL,
    old TEXT NOT NULL,
    new TEXT NOT NULL,
    applied_t_s REAL
);
CREATE TABLE IF NOT EXISTS tray_models (
    tray_id INTEGER PRIMARY KEY REFERENCES trays (id),
    model TEXT NOT NULL
);
"""
NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,120}\.pt$")
PREVIOUS = "previous"


class ModelError(UserError):
    """A checkpoint the host cannot switch to (not in the models folder, not loadable)."""


@dataclass(frozen=True)
class Loaded:
    """What the Analyser classifies with."""

    name: str  # shown and recorded: the checkpoint's file name, or the start-up classifier's note
    method: str
    note: str
    cnn: object  # classifier.cnn.inference.CellClassifier or None


class ModelShelf:
    def __init__(self, records: Records, analyser, folder: str | Path):
        self.records = records
        self.analyser = analyser
        self.folder = Path(folder)
        self._lock = threading.Lock()
        self.current = Loaded(analyser.note, analyser.method, analyser.note, analyser.cnn)
        self.previous: Loaded | None = None
        self._pending: tuple[int, Loaded] | None = None  # (switch row, model)
        records.add_tables("models", SCHEMA_VERSION, SCHEMA)

    def available(self) -> list[dict]:
        """The checkpoints in the models folder, each with the figures found beside it."""
        if not self.folder.is_dir():
            return []
        return [{"name": path.name, "size_mb": round(path.stat().st_size / 1e6, 2), "figures": figures_of(path)}
                for path in sorted(self.folder.glob("*.pt")) if NAME_RE.match(path.name)]

    def state(self) -> dict:
        with self._lock:
            pending = self._pending[1].name if self._pending else None
        return {"current": self.current.name, "previous": self.previous.name if self.previous else None,
                "pending": pending, "folder": str(self.folder)}

    def request(self, name: str, *, user: str) -> dict:
        """Switch to `name` (a file in the models folder, or 'previous') from the next tray on."""
        if name == PREVIOUS:
            if self.previous is None:
                raise ModelError("there is no previous model to switch back to")
            model = self.previous
        else:
            model = self._load(name)
        with self.records.transaction() as db:
            row = db.execute("INSERT INTO model_switches (t_s, user, old, new) VALUES (?, ?, ?, ?)",
                             (time.time(), user, self.current.name, model.name)).lastrowid
        with self._lock:
            self._pending = (row, model)
        return self.state()

    def _load(self, name: str) -> Loaded:
        if not isinstance(name, str) or not NAME_RE.match(name):
            raise ModelError(f"model must be the file name of a checkpoint (*.pt) in {self.folder}, got {name!r}")
        path = self.folder / name
        if not path.is_file():
            raise ModelError(f"model {name}: no such checkpoint in {self.folder}")
        from classifier.cnn.inference import CellClassifier

        try:
            cnn = CellClassifier.load(path)
        except Exception as exc:  # noqa: BLE001 - any unreadable checkpoint is the user's to fix, in one line
            raise ModelError(f"model {name}: cannot be loaded ({type(exc).__name__}: {exc})") from None
        return Loaded(name, "cnn", f"CNN {name} (switched on the dashboard)", cnn)

    def apply_pending(self) -> None:
        """Called before each capture is classified: a requested switch takes effect here, between trays."""
        with self._lock:
            pending, self._pending = self._pending, None
        if pending is None:
            return
        row, model = pending
        self.previous, self.current = self.current, model
        self.analyser.use(model.method, model.note, model.cnn)
        with self.records.transaction() as db:
            db.execute("UPDATE model_switches SET applied_t_s = ? WHERE id = ?", (time.time(), row))

    def record_tray(self, tray_id: int) -> None:
        with self.records.transaction() as db:
            db.execute("INSERT OR REPLACE INTO tray_models (tray_id, model) VALUES (?, ?)", (tray_id, self.current.name))

    def model_of(self, tray_id: int) -> str | None:
        rows = self.records.query("SELECT model FROM tray_models WHERE tray_id = ?", (tray_id,))
        return rows[0]["model"] if rows else None

    def switches(self) -> list[dict]:
        return self.records.query("SELECT * FROM model_switches ORDER BY id DESC LIMIT 50")


def figures_of(checkpoint: Path) -> dict:
    """Training and evaluation figures found beside a checkpoint (what `cullreplant train` / `eval` wrote)."""
    out: dict = {}
    training = _json(checkpoint.with_suffix(".metrics.json"))
    if training:
        out["training"] = {k: training.get(k) for k in ("best_val_acc", "train_images", "val_images", "dataset", "train_s")
                           if training.get(k) is not None}
    for path in (checkpoint.with_suffix(".eval.json"), checkpoint.parent / f"{checkpoint.stem}-eval" / "metrics.json"):
        evaluation = _json(path)
        if evaluation:
            per_class = evaluation.get("per_class") or {}
            # cell images (the network alone), or labelled photographs through the whole pipeline (`kind` says so)
            out["eval"] = {"accuracy": evaluation.get("accuracy"), "images": evaluation.get("images", evaluation.get("clear_cells")),
                           "data": evaluation.get("data"), "kind": evaluation.get("kind", "cell images, the network alone"),
                           "cull_decision_accuracy": evaluation.get("cull_decision_accuracy"),
                           "f1": {k: v.get("f1") for k, v in per_class.items() if isinstance(v, dict)}}
            break
    return out


def _json(path: Path) -> dict | None:
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None
