"""HMAC-SHA256 signing and verification of sensor measurements (codec Kind.MEAS).

    tag = HMAC-SHA256(key_i, b"hil-meas-v2|" + run_id + b"|" + message_without_tag)

``message_without_tag`` is the codec's header and values, so the tag covers kind, agent,
flags, seq, t_send, t_sim and every value. The domain prefix binds a tag to this message
format (codec version 3) and to one run: a measurement recorded in one run does not verify in
another even with the same key files. ``key_i`` is agent i's own key (hil.net.keys).

Verification checks the tag, in constant time, before any field of the message is trusted;
only then are the agent id, sequence number and send time looked at. The HMAC state with
key and prefix already absorbed is computed once and copied per message, which halves the
cost of a tag (about 1 us instead of 2.3 us here).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

import numpy as np
from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives import hashes, hmac

from hil.net.codec import (
    HEADER_SIZE,
    MAX_VALUES,
    TAG_SIZE,
    CodecError,
    Kind,
    Message,
    decode,
    encode,
)
from hil.net.keyexpr import check_agent, check_run_id
from hil.net.keys import KEY_BYTES
from hil.net.replay import ReplayGuard

DOMAIN = b"hil-meas-v2|"
#: ``again``: a copy the receiver asked for (hil.nodes.protocol.AGAIN) of one it had
#: already taken: refused like a replay, but no attack (the first came after all).
REASONS = ("ok", "malformed", "tag", "agent", "replay", "stale", "again")
_MIN_LEN = HEADER_SIZE + TAG_SIZE
_MAX_LEN = HEADER_SIZE + 8 * MAX_VALUES + TAG_SIZE  # never spend an HMAC on more than this


def keyed_prefix(key: bytes, run_id: str, domain: bytes = DOMAIN) -> hmac.HMAC:
    """An HMAC context that has absorbed ``domain + run_id + b"|"``; copy it for each
    message (``tag_of``, ``tag_matches``). Shared by every signed message kind
    (measurements here, health documents in hil.net.healthauth): one domain each."""
    if len(key) < KEY_BYTES:
        raise ValueError(f"HMAC key of {len(key)} bytes is shorter than {KEY_BYTES}")
    ctx = hmac.HMAC(key, hashes.SHA256())
    ctx.update(domain + check_run_id(run_id).encode() + b"|")
    return ctx


def tag_of(prefix: hmac.HMAC, body: bytes) -> bytes:
    """The 32-byte tag of ``body`` under a keyed prefix (left as it was)."""
    ctx = prefix.copy()
    ctx.update(body)
    return ctx.finalize()


def tag_matches(prefix: hmac.HMAC, body: bytes, tag: bytes) -> bool:
    """Whether ``tag`` is the tag of ``body``, compared in constant time."""
    ctx = prefix.copy()
    ctx.update(body)
    try:
        ctx.verify(tag)
    except InvalidSignature:
        return False
    return True


class Signer:
    """Signs one agent's measurements for one run (the gateway side)."""

    __slots__ = ("_prefix", "agent", "run_id")

    def __init__(self, key: bytes, run_id: str, agent: int) -> None:
        self._prefix = keyed_prefix(key, run_id)
        self.run_id = run_id
        self.agent = check_agent(agent)

    def tag(self, body: bytes) -> bytes:
        """The 32-byte tag of an encoded message body (header and values)."""
        return tag_of(self._prefix, body)

    def sign(self, seq: int, t_send_ns: int, t_sim: float,
             ybar: np.ndarray | Sequence[float], flags: int = 0) -> bytes:
        """The complete MEAS payload: encoded body (``flags`` included) followed by its tag."""
        body = encode(Kind.MEAS, self.agent, seq, t_send_ns, t_sim, ybar, flags)
        return body + self.tag(body)


def sign_measurement(key: bytes, run_id: str, agent: int, seq: int, t_send_ns: int,
                     t_sim: float, ybar: np.ndarray | Sequence[float]) -> bytes:
    """One-shot signing; a long-lived sender should keep a ``Signer`` (about 2x faster)."""
    return Signer(key, run_id, agent).sign(seq, t_send_ns, t_sim, ybar)


class Verifier:
    """Checks one agent's measurement stream (the controller side) and counts outcomes.

    ``check`` returns ``(message, "ok")`` or ``(None, reason)`` with reason one of
    ``REASONS``; ``counts`` holds how many payloads ended with each reason.
    """

    def __init__(self, key: bytes, run_id: str, agent: int, freshness_s: float,
                 clock: Callable[[], int] = time.time_ns, n_values: int | None = None) -> None:
        self._prefix = keyed_prefix(key, run_id)
        self.run_id = run_id
        self.agent = check_agent(agent)
        #: The receiver's output size: a tagged message of another size is malformed, and
        #: refused before the replay guard, which would otherwise let it spend a sequence
        #: number and count it as accepted.
        self.n_values = n_values
        self.guard = ReplayGuard(freshness_s, clock)
        self.counts: dict[str, int] = dict.fromkeys(REASONS, 0)

    def check(self, payload: bytes | bytearray | memoryview,
              again: bool = False) -> tuple[Message | None, str]:
        """Authenticate, decode and replay-check one payload; ``again``: a copy asked for."""
        b = bytes(payload)
        msg, reason = self._check(b)
        if again and reason == "replay":
            reason = "again"
        self.counts[reason] += 1
        return msg, reason

    def _check(self, b: bytes) -> tuple[Message | None, str]:
        if not _MIN_LEN <= len(b) <= _MAX_LEN:
            return None, "malformed"
        if not self._tag_ok(b):
            return None, self._why_unauthentic(b)
        try:
            msg = decode(b)
        except CodecError:
            return None, "malformed"  # correctly tagged but broken: a buggy key holder
        if self.n_values is not None and msg.values.size != self.n_values:
            return None, "malformed"
        if msg.agent != self.agent:
            return None, "agent"  # tagged with our key for another agent: keys are shared
        reason = self.guard.admit(msg.seq, msg.t_send_ns)
        return (msg, reason) if reason == "ok" else (None, reason)

    def _tag_ok(self, b: bytes) -> bool:
        return tag_matches(self._prefix, b[:-TAG_SIZE], b[-TAG_SIZE:])

    def _why_unauthentic(self, b: bytes) -> str:
        """Name the likeliest cause of a tag failure, for counters and logs only.

        Nothing here is trusted for acceptance (the message is already rejected): a
        payload that does not even decode as a measurement is "malformed", a well-formed
        one naming another agent is "agent" (misrouted, or a cross-agent forgery), the
        rest is "tag" (forged, tampered, wrong key or another run).
        """
        try:
            msg = decode(b)
        except CodecError:
            return "malformed"
        if msg.kind is not Kind.MEAS:
            return "malformed"
        return "agent" if msg.agent != self.agent else "tag"

    @property
    def accepted(self) -> int:
        return self.counts["ok"]

    @property
    def rejected(self) -> int:
        return sum(self.counts.values()) - self.counts["ok"]
