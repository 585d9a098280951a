"""A man in the middle of the test's own on the actuator hop (not hil's attacker node).

    python -m tests.e2e.mitm ENDPOINT RUN_ID SECONDS PLAN

It declares the attacker's liveliness token (so that ``hil run --only
plants,gateways,controllers,recorder`` starts), reads every ``agent/<i>/u`` and writes
``agent/<i>/uc``, adding a step injection and doing one timing attack per agent, as PLAN
says (JSON: {"<agent>": {"mode": ..., "step": value, "from_s": t}}). Modes, all on what
crosses his link (docs/design.md, note 16):

    relabel_older  every command's sequence number 400 ticks older
    relabel_newer  every command's sequence number 3 ticks newer
    delay          every command held back 20 ticks
    drop_half      every other command dropped
    replay         each command replaced by the one of 50 ticks before (its bytes, its seq)
    reorder        every pair of commands swapped
    forward        none: values only

Counts what it did and prints one JSON line at the end.
"""

from __future__ import annotations

import json
import sys
import threading
import time
from collections import defaultdict, deque

import zenoh

from hil.net import keyexpr as kx
from hil.net.codec import Kind, decode, encode
from hil.net.session import make_config


def main(endpoint: str, run_id: str, seconds: float, plan: dict[str, dict]) -> None:
    cfg = make_config(mode="client", connect=[endpoint])
    sent: dict[int, int] = defaultdict(int)
    held: dict[int, deque] = defaultdict(deque)
    lock = threading.Lock()
    with zenoh.open(cfg) as session:
        token = session.liveliness().declare_token(kx.node_key(run_id, "attacker", "alive"))
        pubs = {i: session.declare_publisher(kx.agent_key(run_id, i, "uc"))
                for i in range(1, 6)}

        def put(i: int, payload: bytes) -> None:
            pubs[i].put(payload)
            sent[i] += 1

        def on_u(sample: zenoh.Sample) -> None:
            msg = decode(sample.payload.to_bytes())
            i = msg.agent
            p = plan.get(str(i), {"mode": "forward"})
            values = msg.values.copy()
            if msg.t_sim >= p.get("from_s", 1e9):
                values = values + p.get("step", 0.0)
            mode, seq = p["mode"], msg.seq
            seq = seq - 400 if mode == "relabel_older" else seq + 3 if mode == "relabel_newer" \
                else seq
            out = encode(Kind.UC, i, seq, time.time_ns(), msg.t_sim, values)
            with lock:
                q = held[i]
                if mode == "delay":
                    q.append(out)
                    if len(q) > 20:
                        put(i, q.popleft())
                elif mode == "drop_half":
                    if msg.seq % 2 == 0:
                        put(i, out)
                elif mode == "replay":
                    q.append(out)
                    put(i, q.popleft() if len(q) > 50 else out)
                elif mode == "reorder":
                    q.append(out)
                    if len(q) == 2:
                        put(i, q.pop())
                        put(i, q.pop())
                else:
                    put(i, out)

        sub = session.declare_subscriber(kx.agents_pattern(run_id, "u"), on_u)
        time.sleep(seconds)
        sub.undeclare()
        token.undeclare()
    print(json.dumps({"sent": dict(sent)}), flush=True)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], float(sys.argv[3]), json.loads(sys.argv[4]))
