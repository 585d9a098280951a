"""The signing suite: codec and HMAC-SHA256 per message, ours against the standard library.

Ours is what a gateway and a controller run per measurement: ``Signer.sign`` (encode the
MEAS body, tag it) and ``Verifier.check`` (tag check in constant time, decode with its
malformation and finiteness checks, replay guard). The baseline is the least a hand-written
sender and receiver could do with the standard library: ``struct`` for the same byte layout
and ``hmac.digest`` (OpenSSL's one-shot HMAC) over the same domain prefix and body, with
``hmac.compare_digest`` on the receiving side; no validation, no replay guard. So the ratio
is what our checks and our Python layers cost on top of the bare operations.
"""

from __future__ import annotations

import hmac
import statistics
import struct
import time
from collections.abc import Callable

import numpy as np

from hil.bench import codec_v1
from hil.bench.common import Row, Target, interleaved, loop_timer, no_gc
from hil.net.auth import DOMAIN, Signer, Verifier
from hil.net.codec import (
    COMMON,
    HEADER_SIZE,
    MAGIC,
    NAMED,
    SEQ_LEN,
    STATUS_FIELDS,
    TAG_SIZE,
    VERSION,
    Kind,
    decode,
    encode,
)

SUITE = "crypto"
KEY = bytes(range(32))
RUN_ID = "bench"
TOTAL_TARGET = Target("ours", "<", 10.0, "issue 7: codec + HMAC under 10 us per message")
V1_TARGET = Target("ratio", "<=", 1.2, "issue 11: CDR at most 1.2x the hand-made v1 codec")
PREFIX = DOMAIN + RUN_ID.encode() + b"|"


def _std_pack(kind: int, agent: int, seq: int, t_ns: int, t_sim: float,
              values: list[float]) -> bytes:
    """The same CDR bytes by hand (STATUS: its named fields before the sequence)."""
    lead = len(NAMED.get(Kind(kind), ()))
    n = len(values) - lead
    return (COMMON.pack(MAGIC, seq, t_ns, t_sim, agent, 0, kind, VERSION)
            + struct.pack(f"<{lead}dI4x{n}d", *values[:lead], n, *values[lead:]))


def _std_unpack(b: bytes) -> tuple[tuple, tuple[float, ...]]:
    head = COMMON.unpack_from(b)
    lead = len(NAMED.get(Kind(head[6]), ()))
    at = COMMON.size + 8 * lead
    (n,) = SEQ_LEN.unpack_from(b, at)
    return head, struct.unpack_from(f"<{lead}d", b, COMMON.size) + struct.unpack_from(
        f"<{n}d", b, at + SEQ_LEN.size)


def _std_sign(seq: int, t_ns: int, values: list[float]) -> bytes:
    body = _std_pack(int(Kind.MEAS), 1, seq, t_ns, 0.0, values)
    return body + hmac.digest(KEY, PREFIX + body, "sha256")


def _std_verify(b: bytes) -> tuple[tuple, tuple[float, ...]] | None:
    if not hmac.compare_digest(hmac.digest(KEY, PREFIX + b[:-TAG_SIZE], "sha256"),
                               b[-TAG_SIZE:]):
        return None
    return _std_unpack(b)


class _Stream:
    """Monotonic sequence numbers across batches (the replay guard refuses any repeat)."""

    def __init__(self) -> None:
        self.seq = 0

    def take(self, n: int) -> range:
        r = range(self.seq, self.seq + n)
        self.seq += n
        return r


def _sign_verify_cases(p: int) -> dict[str, Callable[[int], float]]:
    """sign, verify and both for ours and the baseline, on p-vector measurements."""
    ybar = np.linspace(-1.0, 1.0, p)
    vals = ybar.tolist()
    signer = Signer(KEY, RUN_ID, 1)
    verifier = Verifier(KEY, RUN_ID, 1, freshness_s=3600.0)
    sign_stream, both_stream = _Stream(), _Stream()

    def ours_sign(n: int) -> float:
        t0 = time.perf_counter()
        for s in range(n):
            signer.sign(s, 0, 0.0, ybar)
        return time.perf_counter() - t0

    def ours_verify(n: int) -> float:
        now = time.time_ns()
        payloads = [signer.sign(s, now, 0.0, ybar) for s in sign_stream.take(n)]
        t0 = time.perf_counter()
        for b in payloads:
            verifier.check(b)
        dt = time.perf_counter() - t0
        if verifier.rejected:
            raise RuntimeError(f"our verifier rejected bench payloads: {verifier.counts}")
        return dt

    def ours_both(n: int) -> float:
        v = Verifier(KEY, RUN_ID, 1, freshness_s=3600.0)
        now = time.time_ns()
        t0 = time.perf_counter()
        for s in both_stream.take(n):
            v.check(signer.sign(s, now, 0.0, ybar))
        return time.perf_counter() - t0

    def std_verify(n: int) -> float:
        payloads = [_std_sign(s, 0, vals) for s in range(n)]
        t0 = time.perf_counter()
        for b in payloads:
            _std_verify(b)
        return time.perf_counter() - t0

    def std_both(n: int) -> float:
        t0 = time.perf_counter()
        for s in range(n):
            _std_verify(_std_sign(s, 0, vals))
        return time.perf_counter() - t0

    return {"ours_sign": ours_sign, "std_sign": loop_timer(lambda: _std_sign(1, 0, vals)),
            "ours_verify": ours_verify, "std_verify": std_verify,
            "ours_both": ours_both, "std_both": std_both}


def _codec_cases(kind: Kind, n_values: int) -> dict[str, Callable[[int], float]]:
    """encode + decode of one message of a kind, ours against struct."""
    values = np.linspace(-1.0, 1.0, n_values)
    vals = values.tolist()
    tag = bytes(TAG_SIZE) if kind is Kind.MEAS else b""
    k = int(kind)

    def ours() -> None:
        decode(encode(kind, 1, 7, 0, 0.5, values, 0, tag))

    def std() -> None:
        _std_unpack(_std_pack(k, 1, 7, 0, 0.5, vals) + tag)

    def v1() -> None:
        codec_v1.decode(codec_v1.encode(k, 1, 7, 0, 0.5, values, 0, tag))

    return {"ours": loop_timer(ours), "std": loop_timer(std), "v1": loop_timer(v1)}


def paced_sign_verify(count: int, period_s: float = 1e-3) -> tuple[float, float]:
    """Median seconds of one sign + verify, ours and the baseline, one message per period.

    A node handles one message per tick and sleeps in between; by the next tick the CPU
    caches hold other processes' data, and the same Python code runs several times slower
    than in a hot loop. This is the cost a 1 kHz node actually pays. Ours and the baseline
    alternate message by message.
    """
    ybar = np.zeros(1)
    signer = Signer(KEY, RUN_ID, 1)
    verifier = Verifier(KEY, RUN_ID, 1, freshness_s=3600.0)
    ours: list[float] = []
    std: list[float] = []
    with no_gc():
        for s in range(count):
            time.sleep(period_s)
            t0 = time.perf_counter()
            verifier.check(signer.sign(s, time.time_ns(), 0.0, ybar))
            ours.append(time.perf_counter() - t0)
            time.sleep(period_s)
            t0 = time.perf_counter()
            _std_verify(_std_sign(s, 0, [0.0]))
            std.append(time.perf_counter() - t0)
    return statistics.median(ours), statistics.median(std)


def run(quick: bool) -> list[Row]:
    batch, rounds, budget = (2000, 5, 2.0) if quick else (20000, 15, 12.0)
    rows: list[Row] = []
    base = "stdlib hmac.digest + struct"
    for p in (1,) if quick else (1, 8):
        r = interleaved(_sign_verify_cases(p), batch, rounds, budget)
        us = {k: v * 1e6 for k, v in r.items()}
        what = f"MEAS p={p} ({HEADER_SIZE + 8 * p + TAG_SIZE} B)"
        rows += [
            Row(SUITE, f"sign: encode + tag, {what}", "µs/msg", us["ours_sign"],
                us["std_sign"], base, "lower", None, "Signer.sign"),
            Row(SUITE, f"verify: tag + decode + replay, {what}", "µs/msg", us["ours_verify"],
                us["std_verify"], base + " + compare_digest", "lower", None,
                "Verifier.check (baseline: no validation, no replay guard)"),
            Row(SUITE, f"sign + verify, {what}", "µs/msg", us["ours_both"], us["std_both"],
                base, "lower", TOTAL_TARGET, "one message through both ends"),
        ]
    ours, std = paced_sign_verify(200 if quick else 2000)
    rows.append(Row(SUITE, "sign + verify, MEAS p=1, one message per 1 ms", "µs/msg",
                    ours * 1e6, std * 1e6, base, "lower", TOTAL_TARGET,
                    "median; caches cold as in a 1 kHz node (sleep between messages)"))
    for kind, n in ((Kind.MEAS, 1), (Kind.STATUS, len(STATUS_FIELDS) + 1)):
        r = interleaved(_codec_cases(kind, n), batch, rounds, budget / 2)
        rows.append(Row(SUITE, f"codec encode + decode, {kind.name} ({n} values)", "µs/msg",
                        r["ours"] * 1e6, r["std"] * 1e6, "struct.pack + struct.unpack",
                        "lower", None, "hil.net.codec encode/decode"))
        rows.append(Row(SUITE, f"codec encode + decode, {kind.name}: CDR against v1",
                        "µs/msg", r["ours"] * 1e6, r["v1"] * 1e6,
                        "the hand-made v1 codec (hil.bench.codec_v1)", "lower", V1_TARGET,
                        "the standard encoding's cost over the one it replaced"))
    return rows
