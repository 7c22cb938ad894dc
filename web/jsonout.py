"""JSON a browser can parse: NaN and infinities (no JSON value) become null, tuples lists."""

from __future__ import annotations

import json
import math

from flask.json.provider import DefaultJSONProvider


def _clean(value):
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, set, frozenset)):
        items = sorted(value) if isinstance(value, (set, frozenset)) else value
        return [_clean(v) for v in items]
    return value


def dumps(value) -> str:
    return json.dumps(_clean(value), separators=(",", ":"), allow_nan=False, default=str)


class StrictJSONProvider(DefaultJSONProvider):
    sort_keys = False

    def dumps(self, obj, **kwargs) -> str:
        return dumps(obj)
