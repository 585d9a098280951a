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
        return f"{self.op} {fmt(self.value)} {what}".replace(">=", "≥").replace("<=", "≤")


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
        for k in ("ours", "baseline", "ratio"):  # strict JSON has no NaN: "not measured"
            if isinstance(d[k], float) and d[k] != d[k]:
                d[k] = None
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


def loop_timer(op: Callable[[], object]) -> Callable[[int], float]:
    """A case for ``interleaved``: call ``op`` n times, return the elapsed seconds."""

    def run(n: int) -> float:
        t0 = time.perf_counter()
        for _ in range(n):
            op()
        return time.perf_counter() - t0

    return run


def interleaved(cases: dict[str, Callable[[int], float]], batch: int, rounds: int,
                budget_s: float) -> dict[str, float]:
    """Median seconds per operation of each case, batches of the cases alternating.

    Each case is ``f(n) -> seconds``: do the operation n times and return the time its
    timed part took (so a case can prepare inputs, e.g. signed payloads, untimed).
    Alternating short batches (A B A B ...) exposes ours and the baseline to the same
    machine load, which is what makes the ratio meaningful on a shared machine; the median
    drops batches hit by a burst of other work. Stops after ``rounds`` rounds or once
    ``budget_s`` seconds have passed (at least three rounds).
    """
    samples: dict[str, list[float]] = {k: [] for k in cases}
    end = time.perf_counter() + budget_s
    with no_gc():
        for f in cases.values():  # warm-up: caches, lazy imports, first-call costs
            f(max(1, batch // 10))
        for r in range(rounds):
            for k, f in cases.items():
                samples[k].append(f(batch) / batch)
            if r >= 2 and time.perf_counter() > end:
                break
    return {k: statistics.median(v) for k, v in samples.items()}


def percentile(sorted_values: list[float], q: float) -> float:
    """The q-quantile (0..1) of already sorted values, nearest rank (no interpolation)."""
    if not sorted_values:
        return float("nan")
    k = min(len(sorted_values) - 1, max(0, round(q * (len(sorted_values) - 1))))
    return sorted_values[k]


@contextmanager
def blas_threads(n: int) -> Iterator[int | None]:
    """Limit the BLAS libraries to n threads inside the block; yields the previous count
    (of the first one found, or None).

    Why: on a loaded two-core machine, OpenBLAS's second thread competes with every other
    process, and one 1000 x 1000 matrix-vector product (the simulator's consensus law)
    swings from 0.15 ms on one thread to 0.3-8 ms on two. OpenBLAS splits a gemv or gemm
    between threads by output rows and columns, never inside a dot product, so the thread
    count does not change any result bit (checked on the simulator's traces). numpy and
    scipy wheels each bundle their own OpenBLAS: threadpoolctl finds and limits both.
    """
    from threadpoolctl import threadpool_info, threadpool_limits

    blas = [p["num_threads"] for p in threadpool_info() if p.get("user_api") == "blas"]
    with threadpool_limits(limits=n, user_api="blas"):
        yield blas[0] if blas else None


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


def load_average() -> float:
    """The 1-minute load average (NaN where the OS has none): how busy the machine was."""
    try:
        return os.getloadavg()[0]
    except OSError:
        return float("nan")


def _version(dist: str) -> str | None:
    """Installed version of a distribution, or None (numba decides the simulator's speed)."""
    from importlib import metadata

    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def _commit() -> str:
    """The checked-out commit, with "+dirty" when the tree has changes (what was measured)."""
    import subprocess

    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    try:
        head = subprocess.run(["git", "-C", root, "rev-parse", "--short", "HEAD"],
                              capture_output=True, text=True, timeout=5).stdout.strip()
        dirty = subprocess.run(["git", "-C", root, "status", "--porcelain", "-uno"],
                               capture_output=True, text=True, timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return (head or "unknown") + ("+dirty" if dirty else "")


def machine() -> dict[str, object]:
    """What a reader needs to judge the absolute figures: cores, CPU, Python, date."""
    import numpy as np  # local: keep ``hil --help`` fast

    load = load_average()
    return {
        "date": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "commit": _commit(),
        "nproc": os.cpu_count(), "cpu": cpu_model(), "python": platform.python_version(),
        "numpy": np.__version__, "numba": _version("numba"), "platform": platform.platform(),
        "loadavg_1min": load,
    }


def to_markdown(doc: dict[str, object]) -> str:
    """A README "Benchmarks" section from the --json document: machine, date, one table a
    suite (README.md carries the latest run; regenerate it rather than edit numbers)."""
    m = doc["machine"]
    assert isinstance(m, dict)
    lines = ["## Benchmarks", "",
             f"`hil bench all{' --quick' if doc.get('quick') else ''}` on {m['nproc']} x "
             f"{m['cpu']}, Python {m['python']}, numpy {m['numpy']}, numba {m['numba']}, "
             f"commit {m['commit']}, {m['date']}. Ratio = ours / baseline, both measured in "
             "the same run; ↑/↓: higher/lower is better.", ""]
    suites = doc["suites"]
    assert isinstance(suites, dict)
    rows = doc["rows"]
    assert isinstance(rows, list)
    for name, info in suites.items():
        lines += [f"### {name} ({info['seconds']:.0f} s, load average "
                  f"{info.get('loadavg_1min', float('nan')):.1f})", "",
                  "| case | unit | ours | baseline | ratio | target | meets? "
                  "| baseline is / note |",
                  "|---|---|--:|--:|--:|---|:-:|---|"]
        for r in (r for r in rows if r["suite"] == name):
            tgt = r["target"]["label"] if r["target"] else "-"
            meets = {True: "yes", False: "**NO**", None: "-"}[r["meets"]]
            note = "; ".join(x for x in (r["baseline_name"], r["note"]) if x).replace("|", "\\|")
            arrow = "↑" if r["better"] == "higher" else "↓"
            lines.append(f"| {r['case']} | {r['unit']} {arrow} | {fmt(r['ours'])} | "
                         f"{fmt(r['baseline'])} | {fmt(r['ratio'])} | {tgt} | {meets} | {note} |")
        lines.append("")
    return "\n".join(lines)
