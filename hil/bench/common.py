"""Rows, targets, timing helpers and machine facts shared by every benchmark suite."""

from __future__ import annotations

import datetime as _dt
import gc
import importlib
import os
import platform
import statistics
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from typing import Literal

#: Suites in the order ``hil bench all`` runs them (cheap and process-local first).
SUITES = ("sim", "crypto", "record", "bus", "capacity")

Subject = Literal["ours", "ratio"]
Op = Literal[">=", "<=", "<", ">"]
_OPS: dict[str, Callable[[float, float], bool]] = {
    ">=": lambda a, b: a >= b, "<=": lambda a, b: a <= b,
    "<": lambda a, b: a < b, ">": lambda a, b: a > b}


@dataclass(frozen=True)
class Target:
    """A target of the issues, checked on our figure or on the ratio ours / baseline."""

    on: Subject
    op: Op
    value: float
    source: str = ""

    def check(self, ours: float, ratio: float | None) -> bool | None:
        x = ours if self.on == "ours" else ratio
        if x is None or x != x:  # no baseline, or NaN
            return None
        return _OPS[self.op](x, self.value)

    def label(self, unit: str) -> str:
        what = unit if self.on == "ours" else "x baseline"
        return f"{self.op} {self.value:g} {what}".replace(">=", "≥").replace("<=", "≤")


@dataclass
class Row:
    """One benchmark figure: ours against a baseline measured in the same run.

    ``ratio`` is always ours / baseline in ``unit``; ``better`` says which direction is good
    for this unit (so a reader knows whether 0.5 is a win or a loss).
    """

    suite: str
    case: str
    unit: str
    ours: float
    baseline: float | None = None
    baseline_name: str = ""
    better: Literal["higher", "lower"] = "lower"
    target: Target | None = None
    note: str = ""
    extra: dict[str, object] = field(default_factory=dict)

    @property
    def ratio(self) -> float | None:
        if self.baseline is None or self.baseline == 0:
            return None
        return self.ours / self.baseline

    @property
    def meets(self) -> bool | None:
        return None if self.target is None else self.target.check(self.ours, self.ratio)

    def to_json(self) -> dict[str, object]:
        d = asdict(self)
        d["target"] = None if self.target is None else {
            **asdict(self.target), "label": self.target.label(self.unit)}
        d["ratio"] = self.ratio
        d["meets"] = self.meets
        return d


def run_suite(name: str, quick: bool) -> list[Row]:
    """Import hil.bench.<name> only when asked (the bus suite pulls in Zenoh)."""
    if name not in SUITES:
        raise ValueError(f"unknown benchmark suite {name!r}; use one of {', '.join(SUITES)}")
    mod = importlib.import_module(f"hil.bench.{name}")
    rows: list[Row] = mod.run(quick)
    return rows


def fmt(v: float | None) -> str:
    """Three significant figures, plain notation for everyday magnitudes."""
    if v is None or v != v:
        return "-"
    a = abs(v)
    if a == 0:
        return "0"
    if a >= 1e6 or a < 1e-3:
        return f"{v:.3g}"
    if a >= 100:
        return f"{v:,.0f}"
    return f"{v:.3g}"


@contextmanager
def no_gc() -> Iterator[None]:
    """Keep the cyclic collector out of a timed region (it adds ms-long random pauses)."""
    was = gc.isenabled()
    gc.collect()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


def interleaved(cases: dict[str, Callable[[int], None]], batch: int, rounds: int,
                budget_s: float) -> dict[str, float]:
    """Median seconds per call of each case, batches of the cases alternating.

    Each case is ``f(n)``: do the operation n times. Alternating short batches (A B A B ...)
    exposes ours and the baseline to the same machine load, which is what makes the ratio
    meaningful on a shared machine; the median drops batches hit by a burst of other work.
    Stops after ``rounds`` rounds or ``budget_s`` seconds, whichever comes first (at least
    one round).
    """
    samples: dict[str, list[float]] = {k: [] for k in cases}
    end = time.perf_counter() + budget_s
    with no_gc():
        for f in cases.values():  # warm-up: caches, lazy imports, first-call costs
            f(max(1, batch // 10))
        for r in range(rounds):
            for k, f in cases.items():
                t0 = time.perf_counter()
                f(batch)
                samples[k].append((time.perf_counter() - t0) / batch)
            if r >= 2 and time.perf_counter() > end:
                break
    return {k: statistics.median(v) for k, v in samples.items()}


def percentile(sorted_values: list[float], q: float) -> float:
    """The q-quantile (0..1) of already sorted values, nearest rank (no interpolation)."""
    if not sorted_values:
        return float("nan")
    k = min(len(sorted_values) - 1, max(0, round(q * (len(sorted_values) - 1))))
    return sorted_values[k]


def cpu_model() -> str:
    """CPU model name from /proc/cpuinfo (Linux), else what platform says."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine() -> dict[str, object]:
    """What a reader needs to judge the absolute figures: cores, CPU, Python, date."""
    import numpy as np  # local: keep ``hil --help`` fast

    try:
        load = os.getloadavg()[0]
    except OSError:
        load = float("nan")
    return {
        "date": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "nproc": os.cpu_count(), "cpu": cpu_model(), "python": platform.python_version(),
        "numpy": np.__version__, "platform": platform.platform(), "loadavg_1min": load,
    }
