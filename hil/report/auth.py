"""Measurement authentication per agent, read back from the controllers' status channel.

Each controller carries its verifier's cumulative counters in every STATUS message
(hil.net.codec STATUS_FIELDS: accepted, rejected_tag, rejected_agent, rejected_replay,
rejected_stale, rejected_malformed). The report shows them so that a forged, tampered,
replayed, stale or misrouted measurement is never silently dropped: the recording alone
proves how many were refused and why. A simulated run has all-zero rejections.
"""

from __future__ import annotations

import numpy as np

from hil.net import keyexpr as kx
from hil.net.codec import STATUS_FIELDS
from hil.recording.reader import Series

#: Status field -> the reason shown in the report.
AUTH_FIELDS = {"accepted": "accepted", "rejected_tag": "tag", "rejected_agent": "agent",
               "rejected_replay": "replay", "rejected_stale": "stale",
               "rejected_malformed": "malformed"}
_INDEX = {f: STATUS_FIELDS.index(f) for f in AUTH_FIELDS}


def agent_counts(status: Series) -> dict[str, int] | None:
    """The counters of one agent's status channel, or None without a usable row.

    Counters are cumulative, so the column maxima are the totals; the maximum (rather than
    the last row) also survives a status message that arrived out of order.
    """
    v = status.values
    if v.ndim != 2 or not len(v) or v.shape[1] < len(STATUS_FIELDS):
        return None
    cols = np.nan_to_num(v[:, list(_INDEX.values())], nan=0.0, posinf=0.0, neginf=0.0)
    return {AUTH_FIELDS[f]: int(cols[:, k].max()) for k, f in enumerate(_INDEX)}


def authentication(ch: dict[str, Series], agents: list[int]) -> dict:
    """Per agent (``id``): accepted and rejected measurements by reason; run totals.

    The row key is ``id``, not ``agent``: ``agent`` is a rejection reason.
    """
    rows = []
    for i in agents:
        s = ch.get(kx.agent_channel(i, "status"))
        counts = agent_counts(s) if s is not None else None
        if counts is not None:
            rows.append({"id": i, **counts,
                         "rejected": sum(c for r, c in counts.items() if r != "accepted")})
    return {"agents": rows, "accepted": sum(r["accepted"] for r in rows),
            "rejected": sum(r["rejected"] for r in rows),
            "by_reason": {r: sum(x[r] for x in rows) for r in AUTH_FIELDS.values()
                          if r != "accepted"}}
