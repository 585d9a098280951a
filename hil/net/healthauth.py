"""Signed health documents: an HMAC-SHA256 tag on every ``node/<name>/health`` put.

    tag = HMAC-SHA256(health_key, b"hil-health-v1|" + run_id + b"|" + payload)

``payload`` is the exact bytes put on the key (the JSON document as the node encoded it);
the tag travels as the put's Zenoh attachment (``Publisher.put(payload, attachment=tag)``,
read back as ``sample.attachment``), so the payload stays the plain JSON document that the
recorder stores and viewers read, and no canonical form of the JSON is needed: the tag
covers the bytes as sent. The prefix is hil.net.auth's keyed-prefix pattern with its own
domain, so a measurement tag can never pass as a health tag (or the reverse) and a
document of one run does not verify in another.

The key is one per run (32 random bytes, hex, a 0600 file ``health.key``): the supervisor
makes it in the run's secrets directory for every run it owns and hands its path to its
nodes in the environment variable ``HIL_HEALTH_KEY_FILE`` (never on a command line, which
``ps`` shows); a run split across hosts (or a compose run) gives every process the same
file through that variable. It is a group key: any process of the run can sign any
node's document (in a ``--secure`` run the ACL still keeps each node to its own key).
Without a key a node publishes unsigned documents, and a reader without a key believes
every document as before ("unverified").
"""

from __future__ import annotations

import os
import warnings
from collections import Counter
from collections.abc import Mapping
from pathlib import Path

from hil.net.auth import keyed_prefix, tag_matches, tag_of
from hil.net.codec import TAG_SIZE
from hil.net.keys import KeyFileError, KeyFilePermissionWarning, read_key_file, write_key_file

DOMAIN = b"hil-health-v1|"
#: The environment variable naming the run's health key file.
KEY_ENV = "HIL_HEALTH_KEY_FILE"
KEY_FILE = "health.key"
#: The recording's channel ``node/<name>/health_unauthenticated``: a node's documents that
#: failed authentication, kept as evidence (not a bus key: a replay leaves it out).
UNAUTHENTICATED_LEAF = "health_unauthenticated"
#: Verdicts of ``HealthVerifier.check``: authentic, no tag at all, a tag that fails.
VERDICTS = ("ok", "missing", "tag")


class HealthKeyError(ValueError):
    """The health key file is missing, unreadable or malformed: the message names it."""


def make_key(directory: str | os.PathLike[str]) -> Path:
    """A fresh random health key in ``directory/health.key`` (0600)."""
    return write_key_file(Path(directory) / KEY_FILE)


def load_key(path: str | os.PathLike[str]) -> tuple[bytes, str | None]:
    """(the key in ``path``, a one-line permission warning or None); HealthKeyError if the
    file cannot serve as a key."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", KeyFilePermissionWarning)
        try:
            key = read_key_file(path, f"the run's health key; {KEY_ENV} names it")
        except KeyFileError as exc:
            raise HealthKeyError(str(exc)) from None
    return key, str(caught[0].message) if caught else None


def key_from_env(environ: Mapping[str, str] = os.environ) -> tuple[bytes | None, str | None]:
    """The key that ``HIL_HEALTH_KEY_FILE`` names (None when it is unset or empty) and its
    permission warning; HealthKeyError for a bad file."""
    path = environ.get(KEY_ENV, "")
    return load_key(path) if path else (None, None)


class HealthSigner:
    """Tags the health documents of one run (every node holds one)."""

    __slots__ = ("_prefix",)

    def __init__(self, key: bytes, run_id: str) -> None:
        self._prefix = keyed_prefix(key, run_id, DOMAIN)

    def tag(self, payload: bytes) -> bytes:
        """The 32-byte tag of a document's exact bytes: the put's attachment."""
        return tag_of(self._prefix, payload)


class HealthVerifier:
    """Checks health documents of one run and counts the verdicts per node."""

    def __init__(self, key: bytes, run_id: str) -> None:
        self._prefix = keyed_prefix(key, run_id, DOMAIN)
        #: (node, verdict) -> documents
        self.counts: Counter[tuple[str, str]] = Counter()

    def check(self, payload: bytes, attachment: bytes | None, node: str = "") -> str:
        """"ok", "missing" (no attachment) or "tag" (any other attachment), counted under
        ``node``; nothing of the payload is looked at before its tag matched."""
        if attachment is None:
            verdict = "missing"
        elif len(attachment) == TAG_SIZE and tag_matches(self._prefix, payload, attachment):
            verdict = "ok"
        else:
            verdict = "tag"
        self.counts[node, verdict] += 1
        return verdict

    def forged(self) -> dict[str, int]:
        """node -> documents that failed (missing or bad tag), nodes with none left out."""
        out: Counter[str] = Counter()
        for (node, verdict), n in self.counts.items():
            if verdict != "ok":
                out[node] += n
        return dict(sorted(out.items()))


def attachment_bytes(sample: object) -> bytes | None:
    """A Zenoh sample's attachment as bytes (None without one)."""
    att = sample.attachment  # type: ignore[attr-defined]
    return None if att is None else att.to_bytes()
