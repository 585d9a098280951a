"""``hil bench soak --minutes N``: case A for N minutes under faults, and what it lost.

The run is ``hil run`` of paper case A at ``--tick-hz`` (default 100 Hz, the highest tick
this 2-core machine holds: README "Timing"), without the scenario's attacks, with every
node kind but the recorder restarted when it dies (``network.restart``, a lease of 2 s so
that a killed node is noticed quickly). While it runs, this process

* puts bus-fuzzer garbage on every agent key (hil.bench.fuzz.BusFuzzer, ``--fuzz-hz``),
* kills a random plant, gateway, controller or the attacker with SIGKILL every
  ``--kill-every`` seconds,
* commands an attack (``hil attack start``: a step of amplitude 15 for 3 s) on a random
  agent every ``--attack-every`` seconds,
* samples every node process's resident memory and CPU time from /proc every 2 s.

At the end it reports, from the run's summary.json and recording and its own samples: per
node the RSS after the first minute against the RSS at the end (target: within +10%), CPU
seconds, restarts against kills; per link the messages sent against recorded (every one
recorded or counted lost); the commanded attacks detected; and the real-time verdict per
minute (the worst node's share of missed deadlines in that minute, from the recorded
health documents). It writes DIR/soak.json; the run's own files are in DIR/run.
"""

from __future__ import annotations

import json
import math
import os
import random
import signal
import subprocess
import sys
import time
from collections import defaultdict
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

from hil.bench.common import Row, Target
from hil.runtime.procs import descendants, node_of

SUITE = "soak"
RSS_TARGET = Target("ratio", "<=", 1.1, "issue 15: RSS within +10% of its value at 1 min")
#: The node kinds the soak kills (the recorder is never restarted: an MCAP file cannot be
#: reopened for appending).
KILLABLE = ("plant", "gateway", "controller", "attacker")
SAMPLE_S = 2.0
#: A commanded attack's length, s.
ATTACK_S = 3.0
#: How long after a kill the soak leaves that agent alone: the lease (2 s) that reveals
#: the death, a restart's start-up (a few seconds on 2 cores) and margin.
RECOVER_S = 12.0


@dataclass
class SoakPlan:
    minutes: float
    tick_hz: float = 100.0
    kill_every_s: float = 20.0
    attack_every_s: float = 15.0
    fuzz_hz: float = 20.0
    seed: int = 1


@dataclass
class Proc:
    """One incarnation of a node: its pid and its /proc samples (t s, RSS kB, CPU s)."""

    name: str
    pid: int
    samples: list[tuple[float, int, float]] = field(default_factory=list)


@dataclass
class Events:
    kills: list[dict] = field(default_factory=list)
    attacks: list[dict] = field(default_factory=list)
    procs: dict[int, Proc] = field(default_factory=dict)


def soak_scenario(base: Path, out: Path) -> Path:
    """paper case A with restarts for every killable kind and a 2 s lease."""
    text = base.read_text()
    extra = (f"restart = {json.dumps(list(KILLABLE))}\nmax_restarts = 100\nlease_s = 2.0")
    if "[network]" not in text:
        raise ValueError(f"{base}: no [network] section to add the soak's restarts to")
    path = out / "soak.toml"
    path.write_text(text.replace("[network]", "[network]\n" + extra, 1))
    return path


# ----- the processes of the run, from /proc (hil.runtime.procs) --------------------------

def _sample(pid: int) -> tuple[int, float] | None:
    """(RSS kB, CPU s) of a process, None once it is gone."""
    try:
        with open(f"/proc/{pid}/status") as f:
            rss = next(int(line.split()[1]) for line in f if line.startswith("VmRSS:"))
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return rss, (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, StopIteration, IndexError, ValueError):
        return None


def sample_nodes(root: int, t: float, ev: Events) -> dict[str, int]:
    """Sample every live node process; name -> pid of the live ones."""
    live: dict[str, int] = {}
    for pid in descendants(root):
        name = node_of(pid)
        s = _sample(pid) if name else None
        if name is None or s is None:
            continue
        ev.procs.setdefault(pid, Proc(name, pid)).samples.append((t, *s))
        live[name] = pid
    return live


# ----- the run -----------------------------------------------------------------------------

def _attack(rid: str, agent: int) -> bool:
    """Command a step attack through the attacker's command key, as ``hil attack start``
    does, from this process: a fresh interpreter per command took 3-12 s to start beside
    the run's real-time threads on 2 cores, so the commands came late and the last one
    after the run's end (the CLI's own path is tested in tests/e2e)."""
    from hil.errors import UserError
    from hil.runtime.control import command, locate

    try:
        _, endpoint = locate(rid, ())
        _, reply = command(rid, endpoint, {"op": "start", "agent": agent, "kind": "step",
                                           "amplitude": 15.0, "duration": ATTACK_S}, 5.0)
    except UserError:
        return False
    return bool(reply.get("ok"))


def _session_and_t0(rid: str, proc: subprocess.Popen, timeout: float) -> tuple[object, int]:
    """A client session of the run's router, and the run's t0 from its start message."""
    import zenoh

    from hil.errors import UserError
    from hil.net import keyexpr as kx
    from hil.net.session import make_config
    from hil.runtime.control import locate

    deadline = time.monotonic() + timeout
    while True:  # the supervisor writes the run file once its router is up
        try:
            _, endpoint = locate(rid, ())
            break
        except UserError:
            if time.monotonic() > deadline or proc.poll() is not None:
                raise RuntimeError("the soak's run did not start (see its run.log)") from None
            time.sleep(0.5)
    session = zenoh.open(make_config("client", connect=[endpoint]))
    got: list[int] = []
    sub = session.declare_subscriber(
        kx.control_start(rid), lambda s: got.append(json.loads(s.payload.to_bytes())["t0_ns"]))
    while not got:
        if time.monotonic() > deadline or proc.poll() is not None:
            session.close()
            raise RuntimeError("the soak's run did not start (see its run.log)")
        time.sleep(0.2)
    sub.undeclare()
    return session, got[0]


def run_soak(plan: SoakPlan, out: Path, scenario: Path,
             say: Callable[[str], None] = print) -> tuple[Events, dict, Path]:
    """Run the soak; returns the events, the run's summary and its recording path."""
    from hil.bench.fuzz import BusFuzzer

    out.mkdir(parents=True, exist_ok=True)
    rid = f"soak{random.Random().getrandbits(24):06x}"
    duration = plan.minutes * 60.0
    log = (out / "run.log").open("w")
    proc = subprocess.Popen(
        [sys.executable, "-m", "hil.cli.main", "run", str(soak_scenario(scenario, out)),
         "-o", str(out / "run"), "--duration", str(duration), "--tick-hz", str(plan.tick_hz),
         "--no-attack", "--run-id", rid], stdout=log, stderr=subprocess.STDOUT,
        start_new_session=True)
    ev = Events()
    rng = random.Random(plan.seed)
    try:
        session, t0_ns = _session_and_t0(rid, proc, 180.0)
        t0 = t0_ns / 1e9
        fuzz = BusFuzzer(session.put, rid, 5, 1, plan.fuzz_hz, plan.seed)
        fuzz.start()
        say(f"soak {rid}: {plan.minutes:g} min at {plan.tick_hz:g} Hz, kill every "
            f"{plan.kill_every_s:g} s, attack every {plan.attack_every_s:g} s, fuzz "
            f"{plan.fuzz_hz:g}/s")
        _drive(plan, proc, rid, t0, duration, rng, ev, say)
        fuzz.stop()
        session.close()  # type: ignore[attr-defined]
        ev_fuzz = sum(fuzz.sent.values())
        proc.wait(timeout=180)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGTERM)
            proc.wait(timeout=60)
        log.close()
    summary = json.loads((out / "run" / "summary.json").read_text())
    summary["soak_fuzzed"] = ev_fuzz
    return ev, summary, out / "run" / "run.mcap"


def _attacked(node: str, t: float, ev: Events) -> bool:
    """Whether killing ``node`` now would take part in an attack's window: the attacker
    (it carries every injection) or a node of the attacked agent, up to 2 s after it."""
    kind, _, agent = node.partition("-")
    return any(a["t"] <= t <= a["t"] + ATTACK_S + 2.0 and (kind == "attacker"
                                                         or agent == str(a["agent"]))
               for a in ev.attacks)


def _recovering(agent: int, t: float, ev: Events) -> bool:
    """Whether a node of ``agent`` (or the attacker) was killed in the last RECOVER_S: an
    attack then would test the restart, not the detector (a dead controller detects
    nothing), so the soak attacks another agent."""
    return any(t - k["t"] < RECOVER_S and (k["node"] == "attacker"
                                           or k["node"].endswith(f"-{agent}"))
               for k in ev.kills)


def _drive(plan: SoakPlan, proc: subprocess.Popen, rid: str, t0: float, duration: float,
           rng: random.Random, ev: Events, say: Callable[[str], None]) -> None:
    """Sample, kill and attack until the run's end."""
    next_kill, next_attack, next_say = plan.kill_every_s, plan.attack_every_s / 2, 60.0
    while proc.poll() is None:
        t = time.time() - t0
        if t > duration + 1.0:
            break
        live = sample_nodes(proc.pid, t, ev)
        if t >= next_kill and t < duration - 5.0:
            names = sorted(n for n in live if n.split("-")[0] in KILLABLE
                           and not _attacked(n, t, ev))
            if names:
                name = rng.choice(names)
                os.kill(live[name], signal.SIGKILL)
                ev.kills.append({"t": round(t, 3), "node": name, "pid": live[name]})
            next_kill += plan.kill_every_s
        if t >= next_attack and t < duration - 5.0:
            agents = [a for a in range(1, 6) if not _recovering(a, t, ev)]
            if agents:
                agent = rng.choice(agents)
                ev.attacks.append({"t": round(t, 3), "agent": agent, "ok": _attack(rid, agent)})
            next_attack += plan.attack_every_s
        if t >= next_say:
            say(f"  {t / 60:.0f} min: {len(ev.kills)} kills, {len(ev.attacks)} attacks, "
                f"{len(live)} nodes live")
            next_say += 60.0
        time.sleep(SAMPLE_S)


# ----- what it shows -----------------------------------------------------------------------

def rss_rows(ev: Events) -> list[Row]:
    """Per node (its longest-lived incarnation): RSS at the end against after 1 min."""
    best: dict[str, Proc] = {}
    for p in ev.procs.values():
        life = p.samples[-1][0] - p.samples[0][0] if p.samples else 0.0
        cur = best.get(p.name)
        if cur is None or life > cur.samples[-1][0] - cur.samples[0][0]:
            best[p.name] = p
    rows = []
    for name, p in sorted(best.items()):
        start, life = p.samples[0][0], p.samples[-1][0] - p.samples[0][0]
        # the baseline is the RSS after the first minute; a soak too short for
        # that (CI's one minute) takes it a third of the way into the process's life
        after = [s for s in p.samples if s[0] >= start + min(60.0, life / 3)]
        if len(after) < 2:
            continue
        base, end = after[0], after[-1]
        cpu = sum(q.samples[-1][2] for q in ev.procs.values() if q.name == name and q.samples)
        restarts = sum(1 for q in ev.procs.values() if q.name == name) - 1
        rows.append(Row(SUITE, f"{name} RSS", "MB", end[1] / 1024, base[1] / 1024,
                        f"its RSS {base[0] - start:.0f} s into its life (pid {p.pid})",
                        "lower", RSS_TARGET,
                        f"{end[0] - base[0]:.0f} s apart; CPU {cpu:.1f} s over all "
                        f"incarnations; {restarts} restarts"))
    return rows


def minute_verdicts(rec_path: Path, t0_ns: int, duration_s: float) -> list[dict]:
    """Per minute: the worst node's share of deadlines missed in that minute, from the
    recorded health documents (cumulative counters, per pid: a restart starts anew); the
    final documents, sent as the run stops, count in its last minute."""
    last_minute = max(0, math.ceil(duration_s / 60.0) - 1)
    from hil.recording.reader import read_recording

    rec = read_recording(rec_path)
    per: dict[int, dict[str, list[int]]] = defaultdict(lambda: defaultdict(lambda: [0, 0]))
    for topic, msgs in rec.json.items():
        last: dict[int, tuple[int, int]] = {}
        for j in msgs:
            try:
                d = json.loads(j.data)
                pid, ticks, miss = int(d["pid"]), int(d["ticks"]), int(d["deadline_misses"])
            except (ValueError, KeyError, TypeError):
                continue
            prev = last.get(pid, (0, 0))
            minute = min(last_minute, max(0, int((j.log_time - t0_ns) / 60e9)))
            row = per[minute][topic.split("/")[1]]
            row[0] += ticks - prev[0]
            row[1] += miss - prev[1]
            last[pid] = (ticks, miss)
    out = []
    for minute in sorted(per):
        nodes = {n: m / t for n, (t, m) in per[minute].items() if t > 0}
        if nodes:
            worst = max(nodes, key=nodes.__getitem__)
            out.append({"minute": minute + 1, "worst": worst, "miss_ratio": nodes[worst]})
    return out


def attack_facts(ev: Events, summary: dict) -> dict:
    """Commanded attacks, and the windows the run's summary credits as detected."""
    windows = sum(len(a.get("windows", [])) for a in summary["agents"])
    missed = sum(len(a.get("missed_windows", [])) for a in summary["agents"])
    return {"commanded": len(ev.attacks), "accepted": sum(a["ok"] for a in ev.attacks),
            "windows": windows, "detected": windows - missed, "missed": missed}


def link_facts(summary: dict) -> list[dict]:
    """Per key: sent (the senders' health), recorded, and the recording's sequence gaps.
    The sensor link is counted end to end instead: the gateways' measurements against
    those the controllers accepted, because the recording of ``meas`` also holds the
    fuzzer's forgeries (evidence), whose sequence numbers make its gap count meaningless."""
    nodes = summary.get("nodes", {})
    out = []
    for k, v in summary.get("links", {}).items():
        row = {"key": k, "sent": v.get("sent"), "recorded": v.get("count"),
               "missing": v.get("missing"), "lost": v.get("lost")}
        if k == "meas":
            row.update(sent=sum(n.get("events", 0) for n in nodes.values()
                                if n.get("kind") == "gateway"),
                       accepted=sum(n.get("accepted", 0) for n in nodes.values()
                                    if n.get("kind") == "controller"), lost=None)
        out.append(row)
    return out


def report(ev: Events, summary: dict, rec: Path, out: Path) -> dict:
    """Everything the soak shows, written to DIR/soak.json."""
    doc = {"kills": ev.kills, "attacks": attack_facts(ev, summary),
           "restarts": summary.get("restarts", {}), "links": link_facts(summary),
           "minutes": minute_verdicts(rec, int(summary["t0_ns"]), summary["duration_s"]),
           "fuzzed": summary.get("soak_fuzzed"),
           "recording_truncated": summary.get("recording_truncated"),
           "rss": [asdict(r) | {"ratio": r.ratio, "meets": r.meets} for r in rss_rows(ev)]}
    (out / "soak.json").write_text(json.dumps(doc, indent=2, default=str) + "\n")
    return doc
