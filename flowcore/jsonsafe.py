"""JSON without ``Infinity`` or ``NaN``: ``json.dumps`` writes them by default, and they
are not JSON (RFC 8259), so a strict reader of ``flowviz eval --json`` fails on them."""

from __future__ import annotations

import json
import math
from typing import Any


def finite_or_null(obj: Any, path: str = "") -> tuple[Any, list[str]]:
    """``obj`` with every non-finite float replaced by None, and one note per value
    replaced: ``"rows[0].ate_m: inf is not a finite number; reported as null"``."""
    notes: list[str] = []

    def walk(v: Any, where: str) -> Any:
        if isinstance(v, float) and not math.isfinite(v):
            notes.append(f"{where}: {v!r} is not a finite number; reported as null")
            return None
        if isinstance(v, dict):
            return {k: walk(x, f"{where}.{k}" if where else str(k)) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            label = lambda i, x: (  # noqa: E731
                f"{where}[{x['method']}]"
                if isinstance(x, dict) and isinstance(x.get("method"), str)
                else f"{where}[{i}]"
            )
            return [walk(x, label(i, x)) for i, x in enumerate(v)]
        return v

    return walk(obj, path), notes


def dumps_finite(obj: dict[str, Any]) -> str:
    """One JSON object with non-finite numbers as null, each named in ``notes``."""
    clean, notes = finite_or_null(obj)
    if notes:
        clean["notes"] = [*(clean.get("notes") or []), *notes]
    return json.dumps(clean, allow_nan=False)
