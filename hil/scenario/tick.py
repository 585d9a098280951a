"""A scenario at another tick rate than its file's (``--tick-hz`` of hil run, sim, check).

The override is applied to the scenario's TOML text, because the run records and
fingerprints the effective text (nodes refuse a start message whose digest differs, and a
report rebuilt from the recording's scenario must get the tick the run really used). The
edit is checked by parsing: the edited text must hold the same tables and keys as the
file's, with only ``tick_hz`` changed; a text the edit cannot handle is refused with the
file named, never silently misread.
"""

from __future__ import annotations

import math
import os
import re
import tomllib
from pathlib import Path

from hil.scenario.errors import ScenarioError
from hil.scenario.load import Scenario, build, load_scenario, parse_text

_TICK_LINE = re.compile(r"^tick_hz\s*=.*$", re.M)
_FIRST_TABLE = re.compile(r"^\s*\[", re.M)


def with_tick_hz(text: str, tick_hz: float, path: str = "<text>") -> str:
    """The scenario text with its top-level ``tick_hz`` set (replaced, or added first)."""
    head_end = m.start() if (m := _FIRST_TABLE.search(text)) else len(text)
    line = f"tick_hz = {tick_hz!r}"
    found = _TICK_LINE.search(text, 0, head_end)
    out = (text[: found.start()] + line + text[found.end():]) if found else f"{line}\n{text}"
    try:
        before, after = tomllib.loads(text), tomllib.loads(out)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(path, "tick_hz", f"cannot set --tick-hz in this text ({exc})"
                            ) from None
    before["tick_hz"] = tick_hz
    if after != before:
        raise ScenarioError(path, "tick_hz", "cannot set --tick-hz in this text (its tick_hz "
                                             "line is not a plain top-level key)")
    return out


def load_for_run(path: str, tick_hz: float | None = None, seed: int | None = None) -> Scenario:
    """The scenario of a run, optionally at another tick rate (``--tick-hz``).

    The gains, trigger constants and estimator period are derived for the new tick by the
    same code as for the file's own (hil.scenario.load); ``hil check`` on the effective
    scenario says whether its assumptions still hold there.
    """
    if seed is None and (hit := _preloaded(path, tick_hz)) is not None:
        return hit
    sc = load_scenario(path, seed)
    if tick_hz is None or tick_hz == sc.cfg.tick_hz:
        return sc
    if not (math.isfinite(tick_hz) and tick_hz > 0):
        raise ScenarioError(path, "tick_hz", f"--tick-hz must be positive, got {tick_hz:g}")
    text = with_tick_hz(sc.text, float(tick_hz), sc.path)
    return build(parse_text(text, sc.path), sc.path, text, seed)


#: (absolute path, tick) -> (the file's text when loaded, the scenario): see ``preload``.
_PRELOADS: dict[tuple[str, float | None], tuple[str, Scenario]] = {}


def preload(path: str, tick_hz: float | None = None) -> Scenario:
    """``load_for_run`` once, for the processes forked after (hil.runtime.forkserver):
    their own ``load_for_run`` of the same file at the same tick returns this scenario,
    designs included, while the file's text is unchanged (else it loads afresh)."""
    sc = load_for_run(path, tick_hz)
    sc.designs  # noqa: B018 - the gains are what is worth sharing
    _PRELOADS[(os.path.abspath(sc.path), tick_hz)] = (_text(sc.path), sc)
    return sc


def _preloaded(path: str, tick_hz: float | None) -> Scenario | None:
    hit = _PRELOADS.get((os.path.abspath(path), tick_hz))
    if hit is None:
        return None
    try:
        return hit[1] if _text(path) == hit[0] else None
    except (OSError, UnicodeDecodeError):
        return None


def _text(path: str) -> str:
    return Path(path).read_text(encoding="utf-8")


def with_sensor_latency(text: str, latency_ms: float) -> str:
    """The scenario text with every agent's sensor link delayed by ``latency_ms`` (a table
    ``[network.links.sensor]`` appended; 0: the text as it is)."""
    return text if not latency_ms else \
        text + f"\n[network.links.sensor]\nlatency_ms = {float(latency_ms)}\n"
