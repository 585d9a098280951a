"""The sensor-link latency sweep: detection delay and false alarms against the latency of
every agent's gateway -> controller link (``[network.links.sensor] latency_ms``).

One short ``hil run`` per latency of the same scenario (default case A with its sine
attacks on agents 1, 2, 4, 5 over [2, 5] s), at the same tick and seed; from each run's
summary.json: the attacked agents flagged, their detection delays (median and max, from
the onset), the false alarms, the measured median of the sensor link (its receiving ends'
``delay`` p50, hil.report.impairments), the measurements of a tick already run (each
corrected by a re-run, note 16 of docs/design.md), the controllers' degraded time and
their timing alarms.

    python3 -m hil.bench.links [--latencies 0,5,20,50,100] [--tick-hz 100] [--duration 6]
                               [--scenario paper_case_a] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from hil.bench.capacity import _stop_group
from hil.scenario import shipped
from hil.scenario.tick import with_sensor_latency

LATENCIES_MS = (0.0, 5.0, 20.0, 50.0, 100.0)




def run(path: Path, out: Path, tick_hz: float, seconds: float) -> dict:
    """One ``hil run`` (its own process group, stopped whole if it hangs); its summary."""
    proc = subprocess.Popen([sys.executable, "-m", "hil.cli.main", "run", str(path), "-o",
                             str(out), "--duration", str(seconds), "--tick-hz", str(tick_hz)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        _, err = proc.communicate(timeout=120 + 3 * seconds)
    except subprocess.TimeoutExpired:
        _stop_group(proc)
        raise RuntimeError(f"{path.name}: hil run timed out") from None
    if proc.returncode != 0:
        raise RuntimeError(f"{path.name}: hil run exit {proc.returncode}: {err.strip()[-300:]}")
    return json.loads((out / "summary.json").read_text())


def row(latency_ms: float, summary: dict) -> dict:
    """The sweep's figures of one run."""
    agents = summary["agents"]
    attacked = [a for a in agents if a["attacked"]]
    delays = [a["detection_delay_s"] * 1e3 for a in attacked
              if a["detection_delay_s"] is not None]
    ctrls = [v for v in summary["nodes"].values() if v.get("kind") == "controller"]
    p50 = [k["delay"]["p50_us"] / 1e3 for c in ctrls for n, k in (c.get("links") or {}).items()
           if n.startswith("sensor") and k["delay"]["n"]]
    timing = summary["timing"]
    return {"latency_ms": latency_ms,
            "measured_ms": float(np.median(p50)) if p50 else 0.0,
            "attacked": len(attacked), "flagged": len(delays),
            "delay_p50_ms": float(np.median(delays)) if delays else None,
            "delay_max_ms": max(delays) if delays else None,
            "false_alarms": sum(a["false_alarms"] for a in agents),
            "late_meas": sum(c.get("late_meas", 0) for c in ctrls),
            "degraded_s": sum(h["degraded_s"] for h in
                              (summary.get("detector_health") or {}).values()),
            "timing_alarms": sum(h["timing_alarm"] for h in
                                 (summary.get("detector_health") or {}).values()),
            "worst_miss_ratio": timing.get("worst_miss_ratio")}


def sweep(scenario: str, latencies: list[float], tick_hz: float, seconds: float) -> list[dict]:
    path = Path(scenario) if Path(scenario).exists() else shipped.find(scenario)
    if path is None:
        raise SystemExit(f"no scenario {scenario!r}")
    base = Path(path).read_text()
    rows = []
    with tempfile.TemporaryDirectory(prefix="hil-links-") as d:
        for lat in latencies:
            p = Path(d) / f"sensor-{lat:g}ms.toml"
            p.write_text(with_sensor_latency(base, lat))
            rows.append(row(lat, run(p, Path(d) / f"run-{lat:g}", tick_hz, seconds)))
            print(markdown(rows[-1:], header=len(rows) == 1), flush=True)
    return rows


def _f(v: object, fmt: str = "{:.0f}") -> str:
    return "-" if v is None else fmt.format(v)


def markdown(rows: list[dict], header: bool = True) -> str:
    head = ("| sensor latency ms | measured p50 ms | flagged | delay p50 / max ms | "
            "false alarms | late meas | degraded s | timing alarms | worst node missed |\n"
            "|--:|--:|--:|--:|--:|--:|--:|--:|--:|\n")
    body = "\n".join(
        f"| {r['latency_ms']:g} | {r['measured_ms']:.2f} | {r['flagged']}/{r['attacked']} | "
        f"{_f(r['delay_p50_ms'])} / {_f(r['delay_max_ms'])} | {r['false_alarms']} | "
        f"{r['late_meas']} | {r['degraded_s']:.2f} | {r['timing_alarms']} | "
        f"{_f(r['worst_miss_ratio'], '{:.1%}')} |" for r in rows)
    return (head if header else "") + body


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m hil.bench.links", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="paper_case_a")
    ap.add_argument("--latencies", default=",".join(f"{x:g}" for x in LATENCIES_MS),
                    help="comma-separated sensor-link latencies, ms")
    ap.add_argument("--tick-hz", type=float, default=100.0)
    ap.add_argument("--duration", type=float, default=6.0)
    ap.add_argument("--json", default=None, help="write the rows here")
    a = ap.parse_args(argv)
    rows = sweep(a.scenario, [float(x) for x in a.latencies.split(",")], a.tick_hz, a.duration)
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
