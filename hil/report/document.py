"""report.json: every section of a report as one JSON document, and the value formatting that
the HTML page and the terminal share (so the three never disagree on a figure)."""

from __future__ import annotations

import math

from hil import __version__
from hil.report import impairments
from hil.report.analysis import Analysis
from hil.report.figures import Rendered
from hil.report.jitter import HEALTH_FIELDS

REPORT_VERSION = 1


def json_safe(obj: object) -> object:
    """NaN and infinities as null, tuples as lists, numpy scalars as Python numbers."""
    if isinstance(obj, dict):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [json_safe(v) for v in obj]
    if hasattr(obj, "item") and not isinstance(obj, str | bytes):
        obj = obj.item()  # type: ignore[union-attr]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def document(a: Analysis, figures: list[Rendered], comparison: dict | None = None) -> dict:
    """The report as data: recording facts, notes, summary, latency, jitter, figures."""
    return json_safe({
        "report_version": REPORT_VERSION,
        "hil_version": __version__,
        "recording": a.recording,
        "run_metadata": a.run,
        "notes": a.notes,
        "summary": a.summary,
        "authentication": a.auth,
        "latency": a.latency,
        "impairments": impairments.report(a),
        "jitter": {**a.jitter, "health_fields": [
            {"name": f.name, "json_stems": list(f.stems), "kind": f.kind}
            for f in HEALTH_FIELDS]},
        "figures": {f.name: f.filename for f in figures},
        "comparison": comparison,
    })  # type: ignore[return-value]


def num(v: object, fmt: str = "{:.4g}", scale: float = 1.0) -> str:
    """A number for a table cell; '-' for missing, 'yes'/'no' for booleans."""
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int | float):
        x = v * scale
        if isinstance(x, float) and not math.isfinite(x):
            return "inf" if x > 0 else ("-inf" if x < 0 else "nan")
        return fmt.format(x) if isinstance(x, float) else str(x)
    return str(v)


#: Items of a measured dict or list shown in a table cell (report.json holds them all).
MAX_ITEMS = 8


def _items(seq: list[str], total: int) -> list[str]:
    return seq if total <= MAX_ITEMS else [*seq[:MAX_ITEMS], f"... ({total} in all)"]


def compact(obj: object, depth: int = 0) -> str:
    """A claim's measured values on one line: ``delay_s: 1=0.547, 2=0.308; ...``."""
    if isinstance(obj, dict):
        if not obj:
            return "none"
        pairs = list(obj.items())[:MAX_ITEMS]
        if depth == 0:
            return "; ".join(_items([f"{k}: {compact(v, 1)}" for k, v in pairs], len(obj)))
        inner = ", ".join(_items([f"{k}={compact(v, depth + 1)}" for k, v in pairs], len(obj)))
        return inner if depth == 1 else f"({inner})"
    if isinstance(obj, list | tuple):
        return "[" + ", ".join(_items([compact(v, depth + 1) for v in obj[:MAX_ITEMS]],
                                      len(obj))) + "]"
    return num(obj)
