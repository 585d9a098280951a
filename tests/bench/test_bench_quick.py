"""Smoke test of ``hil bench --quick``: the command works and its JSON has the expected rows.

The numbers are not checked (they depend on the machine and its load); only that every
suite ran, produced its rows with the documented fields, and left no process behind.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from hil.cli.main import cli

ROW_KEYS = {"suite", "case", "unit", "ours", "baseline", "baseline_name", "better", "target",
            "ratio", "meets", "note", "extra"}

#: Per suite: cases that must be present in quick mode (exact names), and prefixes.
EXPECTED = {
    "sim": ({"paper_case_a run(trace=False)", "paper_case_a run(trace=True)",
             "paper_case_c run(trace=False)", "paper_case_c run(trace=True)",
             "N=10 hetero", "N=100 hetero"}, ("consensus", "flatness")),
    "crypto": ({"sign + verify, MEAS p=1 (84 B)",
                "sign + verify, MEAS p=1, one message per 1 ms"},
               ("sign: ", "verify: ", "codec encode + decode, MEAS", "codec encode + decode, "
                "STATUS", "codec encode + decode, STATUS: CDR against v1")),
    "record": ({"RecordingWriter.write (by topic)",
                "RecordingWriter.write_raw (by channel id)"}, ("recorder",)),
    "capacity": ({"500 Hz, per-agent objects, 1 process", "1000 Hz, per-agent objects, 1 process",
                  "500 Hz, vectorised bank, 1 process", "1000 Hz, vectorised bank, 1 process",
                  "500 Hz, pacing alone (empty tick)", "1000 Hz, pacing alone (empty tick)"},
                 ("500 Hz, networked", "1000 Hz, networked")),
    "bus": ({"hop p50: ours vs raw, same session config", "hop p99: ours vs raw, same session "
             "config", "hop p50: ours vs raw, Zenoh defaults", "hop p99: ours vs raw, Zenoh "
             "defaults"}, ("burst: ours vs raw", "hop p50: raw, hil config")),
}


def check_report(doc: dict, suite: str) -> None:
    """The JSON layout every consumer (README table, CI) relies on."""
    assert doc["quick"] is True
    assert {"date", "nproc", "cpu", "python", "commit"} <= set(doc["machine"])
    assert suite in doc["suites"] and doc["suites"][suite]["rows"] == len(doc["rows"])
    cases = [r["case"] for r in doc["rows"]]
    names, prefixes = EXPECTED[suite]
    assert names <= set(cases), names - set(cases)
    for p in prefixes:
        assert any(c.startswith(p) for c in cases), p
    for r in doc["rows"]:
        assert set(r) == ROW_KEYS and r["suite"] == suite
        assert r["better"] in ("higher", "lower")
        for k in ("ours", "baseline", "ratio"):
            assert r[k] is None or (isinstance(r[k], (int, float)) and math.isfinite(r[k]))
        if r["target"] is not None:
            assert r["target"]["label"] and r["meets"] in (True, False, None)


@pytest.mark.parametrize("suite", ["sim", "crypto", "record", "capacity"])
def test_quick_suite(suite: str, tmp_path: Path) -> None:
    out, md = tmp_path / "bench.json", tmp_path / "bench.md"
    r = CliRunner().invoke(cli, ["bench", suite, "--quick", "--json", str(out),
                                 "--markdown", str(md)])
    assert r.exit_code == 0, r.output + repr(r.exception)
    assert f"hil bench {suite}" in r.output and "ratio" in r.output
    doc = json.loads(out.read_text())
    check_report(doc, suite)
    text = md.read_text()
    assert text.startswith("## Benchmarks") and f"### {suite} " in text
    assert text.count("\n| ") == len(doc["rows"]) + 1  # header + one line per row
    if suite == "sim":
        check_sim_baselines(doc["rows"])
    if suite == "record":  # the recorder node's writer thread wrote every message
        node = next(r for r in doc["rows"] if r["case"].startswith("recorder node"))
        assert "; 0 not written" in node["note"], node["note"]


def check_sim_baselines(rows: list[dict]) -> None:
    """The paper cases carry the issue's target against both baselines of the brief."""
    ivp = [r for r in rows if r["baseline_name"].startswith("solve_ivp")]
    assert len(ivp) == 4
    assert all(r["target"]["on"] == "ours" and r["target"]["value"] == 100 for r in ivp)
    loop = [r for r in rows if r["baseline_name"] == "per-agent Python loop"
            and r["case"].startswith("paper_case")]
    assert len(loop) == 2 and all("max |dx|" in r["note"] for r in loop)


def test_unknown_suite_is_a_usage_error() -> None:
    r = CliRunner().invoke(cli, ["bench", "nosuch"])
    assert r.exit_code == 2 and "nosuch" in r.output


def _peers_of(run_id: str) -> list[int]:
    """Pids of bench peers still running for a given bench run id."""
    found = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                cmd = (d / "cmdline").read_bytes().split(b"\0")
            except OSError:
                continue
            if b"hil.bench.bus_peer" in cmd and run_id.encode() in cmd:
                found.append(int(d.name))
    return found


@pytest.mark.net
def test_quick_bus_as_a_real_command(tmp_path: Path) -> None:
    """The real command line, two processes over Zenoh on loopback, no peer left behind."""
    out = tmp_path / "bus.json"
    proc = subprocess.Popen([sys.executable, "-m", "hil.cli.main", "bench", "bus", "--quick",
                             "--json", str(out)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env={**os.environ})
    try:
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, stderr[-2000:]
    assert "hop p50" in stdout
    check_report(json.loads(out.read_text()), "bus")
    assert _peers_of(f"bench{proc.pid}") == []
