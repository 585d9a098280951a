"""The attacker's sensor-forging mode: every mode lands in its own verifier counter, and a
job is bounded in rate and duration. No network: the forger's put is a list."""

from __future__ import annotations

import secrets
import time

import pytest

from hil.net.auth import Signer, Verifier
from hil.nodes.forgery import MAX_RATE, ForgeError, Forger

RUN = "forge1"
EXPECTED = {"forge": "tag", "tamper": "tag", "replay": "replay", "misroute": "agent"}


class Clock:
    def __init__(self) -> None:
        self.now = time.time_ns()

    def __call__(self) -> int:
        return self.now


@pytest.fixture
def keys() -> list[bytes]:
    return [secrets.token_bytes(32) for _ in range(2)]


def _setup(keys: list[bytes]) -> tuple[Forger, Clock, list[tuple[int, bytes]], Verifier]:
    clock = Clock()
    sent: list[tuple[int, bytes]] = []
    forger = Forger(RUN, 2, lambda a, b: sent.append((a, b)), clock)
    verifier = Verifier(keys[0], RUN, 1, 5.0, clock)
    for a in (1, 2):  # authentic traffic the attacker has seen (agent 1's also verified)
        signer = Signer(keys[a - 1], RUN, a)
        for seq in range(3):
            payload = signer.sign(seq, clock(), 0.0, [float(seq)])
            forger.capture(payload)
            if a == 1:
                assert verifier.check(payload)[1] == "ok"
    return forger, clock, sent, verifier


@pytest.mark.parametrize("mode", list(EXPECTED))
def test_each_mode_is_refused_for_its_own_reason(keys: list[bytes], mode: str) -> None:
    forger, clock, sent, verifier = _setup(keys)
    reply = forger.command({"op": "forge", "agent": 1, "mode": mode, "rate": 100,
                            "duration": 0.1})
    assert reply["id"] == "f1" and reply["forge"]["mode"] == mode
    for _ in range(30):  # 0.3 s of forger ticks: the job ends at 0.1 s
        forger.step()
        clock.now += 10_000_000
    assert len(sent) == 11 and {a for a, _ in sent} == {1}  # 100/s over 0.1 s, both ends
    for _, b in sent:
        assert verifier.check(b) == (None, EXPECTED[mode])
    assert verifier.counts["ok"] == 3 and forger.health()["forged"][mode] == 11


def test_nothing_captured_is_skipped_not_sent(keys: list[bytes]) -> None:
    sent: list[tuple[int, bytes]] = []
    forger = Forger(RUN, 2, lambda a, b: sent.append((a, b)))
    forger.command({"op": "forge", "agent": 2, "mode": "replay", "duration": 0.05})
    forger.step()
    assert sent == [] and forger.jobs[0].skipped == 1


@pytest.mark.parametrize(("cmd", "error"), [
    ({"agent": 3}, "agent must be an integer 1..2"),
    ({"agent": 1, "mode": "stale"}, "unknown forge mode 'stale'"),
    ({"agent": 1, "rate": MAX_RATE * 2}, "rate must be a number in"),
    ({"agent": 1, "duration": 0}, "duration must be a number in"),
    ({"agent": 1, "duration": 600}, "duration must be a number in"),
    ({"agent": 1, "colour": 1}, "unknown field 'colour'"),
])
def test_bad_forge_commands_are_refused(cmd: dict, error: str) -> None:
    forger = Forger(RUN, 2, lambda a, b: None)
    with pytest.raises(ForgeError, match=error):
        forger.command({"op": "forge", **cmd})
    assert forger.jobs == []
