"""One scenario across three hosts (network namespaces): router host, plant host, control host.

* router host: ``python -m hil.net.router`` (it forwards IP between its two links, too);
* plant host: ``hil run --only plants,gateways --connect tcp/<router>:<port>``;
* control host: ``hil run --only controllers,attacker,recorder --connect ...``, which leads
  (the host with the recorder waits for every node, sends the start, writes the summary).

The router host's link toward the control host is shaped with ``tc tbf`` (where the kernel
has it), so every plant-to-control byte crosses a token bucket. The kernel here has no
sch_netem: latency is emulated in the attacker hop (the scenario's ``[network]``), not in
the kernel. All namespaces share the machine's clock, so one-way latencies are exact and
must be positive.

Checked: both hosts' runs succeed; the recording on the control host has every sensor and
actuator message (no sequence gaps, one y per plant tick); every hop's latency is positive
and its median below a bound; the peers linked directly across hosts (TCP connections
between the plant and control hosts, seen with ss). The measured figures are printed
(``pytest -s``) and written to ``netns_figures.json`` in the test's tmp dir.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import statistics
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from hil.net import keys as keyfiles
from hil.recording.reader import Recording, read_recording
from hil.report.latency import LINKS, link_stats, sequence_loss
from tests.conftest import scenario_path
from tests.deploy.netns import NetnsUnavailableError, Topology, unavailable_reason

pytestmark = [pytest.mark.net, pytest.mark.timeout(150)]

SCENARIO = str(scenario_path("paper_case_a"))
DURATION_S = 3.0
#: The tick this machine holds best for case A (README, "Timing on a small machine": 1.3-1.7
#: cores of node work at 100 Hz on one host). At 250 Hz a clean-clone CI run of this test
#: saturated both cores (worst node 25% of its deadlines missed, p99 lateness 23 periods)
#: and one plant, starved before its first tick, started pacing 1.2 s after t0.
TICK_HZ = 100.0
PORT = 7447
TBF_RATE = "20mbit"  # several times the run's plant -> control traffic (about 1 MB/s)
#: A hop's median must stay below this (ms); on one idle machine it is well under 1 ms, but
#: the test shares two cores with 17 processes and maybe other tests.
P50_BOUND_MS = 50.0
CHANNELS = ("y", "meas", "u", "uc", "yhat")
HOST_KINDS = {"plant": "plants,gateways", "control": "controllers,attacker,recorder"}


@pytest.fixture
def topology() -> Iterator[Topology]:
    """Three fresh namespaces, deleted (with every process in them) however the test ends."""
    reason = unavailable_reason()
    if reason:
        pytest.skip(f"netns test: {reason}")
    topo = Topology(f"{os.getpid() & 0xFFFF:04x}")
    try:
        topo.up()
    except NetnsUnavailableError as exc:
        topo.close()
        pytest.skip(f"netns test: {exc}")
    except BaseException:
        topo.close()
        raise
    try:
        yield topo
    finally:
        topo.close()
        assert not any(Path(f"/run/netns/{n}").exists() for n in topo.ns.values())


def wait_line(log: Path, text: str, proc: subprocess.Popen, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while text not in log.read_text(errors="replace"):
        if proc.poll() is not None or time.monotonic() > deadline:
            raise AssertionError(f"{log.name}: no {text!r}: {log.read_text()[-2000:]}")
        time.sleep(0.05)


class PeerLinks(threading.Thread):
    """Samples, while the run lasts, the TCP connections from the plant host to the control
    host's address: Zenoh peers linking directly (not through the router)."""

    def __init__(self, topo: Topology) -> None:
        super().__init__(daemon=True)
        self.topo, self.most, self.done = topo, 0, threading.Event()

    def run(self) -> None:
        pattern = re.compile(rf"ESTAB.*\s{re.escape(self.topo.addr('control'))}:\d+")
        while shutil.which("ss") and not self.done.wait(0.5):
            try:
                out = self.topo.sh("plant", "ss -tn").stdout
            except subprocess.SubprocessError:
                continue
            self.most = max(self.most, len(pattern.findall(out)))


def run_hosts(topo: Topology, tmp: Path) -> dict[str, subprocess.Popen]:
    """Router, then both hosts' ``hil run``; returns the two runs (still running)."""
    router_log = tmp / "router.log"
    router = topo.start("router", [sys.executable, "-m", "hil.net.router", "--listen",
                                   f"tcp/0.0.0.0:{PORT}", "--no-lowlatency"], router_log)
    wait_line(router_log, "listening", router, 20)
    keys = tmp / "keys"
    keyfiles.generate(keys, 5)
    runs = {}
    for host, kinds in HOST_KINDS.items():
        env = {**os.environ, "HIL_RUNTIME_DIR": str(tmp / f"rt-{host}"), "PYTHONUNBUFFERED": "1"}
        argv = [sys.executable, "-m", "hil.cli.main", "run", SCENARIO, "-o", str(tmp / host),
                "--only", kinds, "--connect", f"tcp/{topo.router_addr(host)}:{PORT}",
                "--keys", str(keys), "--run-id", f"netns{topo.tag}", "--duration",
                str(DURATION_S), "--tick-hz", str(TICK_HZ)]
        runs[host] = topo.start(host, argv, tmp / f"{host}.out", env)
    return runs


def tbf_sent(stats: str) -> dict[str, int]:
    m = re.search(r"Sent (\d+) bytes (\d+) pkt \(dropped (\d+), overlimits (\d+)", stats)
    assert m, stats
    return dict(zip(("bytes", "packets", "dropped", "overlimits"), map(int, m.groups()),
                    strict=True))


def hop_figures(rec: Recording) -> dict[str, dict]:
    """Per hop: messages, sequence gaps and latency quantiles (ms), from the recording."""
    out: dict[str, dict] = {}
    for link in LINKS:
        st = link_stats(rec.series, link, [1, 2, 3, 4, 5])
        out[link.key] = {k: round(v, 3) if isinstance(v, float) else v for k, v in st.items()
                         if k in ("link", "count", "lost", "min_ms", "p50_ms", "p99_ms",
                                  "max_ms")}
    out["_y_per_plant"] = {i: len(rec.series[f"agent/{i}/y"]) for i in range(1, 6)}
    out["_messages"] = rec.messages
    return out


def receiver_medians(summary: dict) -> dict[str, float]:
    """Per input key, the median over the receiving nodes of their own p50 receive delay
    (health ``rx_latency``: the hop as the real receiver saw it, not the recorder)."""
    p50s: dict[str, list[float]] = {}
    for doc in summary.get("nodes", {}).values():
        for key, st in (doc.get("rx_latency") or {}).items():
            if st.get("p50_us") is not None:
                p50s.setdefault(key, []).append(st["p50_us"])
    return {k: statistics.median(v) for k, v in sorted(p50s.items())}


def test_scenario_across_three_hosts(topology: Topology, tmp_path: Path) -> None:
    started = time.monotonic()
    tbf_error = topology.tbf("router", "control", TBF_RATE)
    netem = topology.has_netem()
    links = PeerLinks(topology)
    runs = run_hosts(topology, tmp_path)
    links.start()
    try:
        codes = {h: p.wait(timeout=90) for h, p in runs.items()}
    finally:
        links.done.set()
    for host, code in codes.items():
        assert code == 0, f"{host} host: hil run exited {code}:\n" + (
            tmp_path / f"{host}.out").read_text()[-3000:]

    rec = read_recording(tmp_path / "control" / "run.mcap")
    figures = hop_figures(rec)
    summary = json.loads((tmp_path / "control" / "summary.json").read_text())
    result = {"wall_s": round(time.monotonic() - started, 1), "hops": figures,
              "receivers_p50_us": receiver_medians(summary),
              "direct_peer_links": links.most, "netem": netem,
              "tbf": tbf_error or {**tbf_sent(topology.qdisc_stats("router", "control")),
                                   "rate": TBF_RATE}}
    (tmp_path / "netns_figures.json").write_text(json.dumps(result, indent=2))
    print(json.dumps(result, indent=1))  # the measured figures, with pytest -s

    ticks = round(DURATION_S * TICK_HZ)
    assert figures["_y_per_plant"] == {i: ticks for i in range(1, 6)}
    for i in range(1, 6):
        for ch in CHANNELS:
            s = rec.series.get(f"agent/{i}/{ch}")
            assert s is not None and len(s), f"agent/{i}/{ch} missing"
            assert sequence_loss(s.seq)["lost"] == 0, f"gaps on agent/{i}/{ch}"
    for key, f in figures.items():
        if not key.startswith("_"):
            assert f["lost"] == 0 and f["count"] > 0, (key, f)
            assert f["min_ms"] > 0, f"{key}: a latency <= 0 on one shared clock: {f}"
            assert f["p50_ms"] < P50_BOUND_MS, (key, f)
    if shutil.which("ss"):
        assert links.most > 0, "no direct peer link between the plant and control hosts"
    if tbf_error is None:
        assert result["tbf"]["bytes"] > 0, "no traffic crossed the shaped link"
