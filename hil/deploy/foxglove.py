"""A Foxglove layout for a run: one tab per agent, over the recording's topics.

The layout is what Foxglove's "Import layout" reads (the app's own export format:
``configById`` holds each panel's settings, ``layout`` the tree of splits). Its message
paths are ``<topic>.<field>[<index>]`` with the topics of the recording and the live view
(``agent/1/y``) and the field names of their schemas, read from
hil.recording.writer.channel_schema (the ``ros2msg`` definitions), so that a change of a
schema is a regenerated layout, not a stale one: ``hil layout SCENARIO -o FILE``; the
shipped docs/foxglove/hil-layout.json is paper case A's, and a test holds it equal to
what this module makes.

Each agent's tab: its output against its neighbours' estimates, the passivity terms, the
detector, the mode, the true injection against the estimate, the events. A first tab shows
every agent's output and mode together.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from functools import cache

from hil.errors import UserError
from hil.net.codec import STATUS_FIELDS, Kind
from hil.recording.writer import channel_schema
from hil.scenario.load import Scenario

#: Settings every plot shares: time on x (the receive time, the log time of the recording
#: and of the live view), a floating legend, plots synced in time across the layout.
PLOT = {"showLegend": True, "legendDisplay": "floating", "showPlotValuesInLegend": True,
        "showXAxisLabels": True, "showYAxisLabels": True, "isSynced": True,
        "xAxisVal": "timestamp", "sidebarDimension": 240}
TIMESTAMP = "receiveTime"
TITLE = "foxglovePanelTitle"


@dataclass(frozen=True)
class Agents:
    """What the layout needs of a scenario: 1-based agents, each one's neighbours (whose
    yhat it uses), the output dimension."""

    neighbours: dict[int, tuple[int, ...]]
    p: int = 1

    @property
    def ids(self) -> list[int]:
        return sorted(self.neighbours)

    @classmethod
    def complete(cls, n: int, p: int = 1) -> Agents:
        """n agents, each with every other as a neighbour (no scenario at hand)."""
        return cls({i: tuple(j for j in range(1, n + 1) if j != i) for i in range(1, n + 1)}, p)


def agents_of(sc: Scenario) -> Agents:
    """A scenario's agents and graph (Graph.neighbours is 0-based, the topics 1-based)."""
    return Agents({i + 1: tuple(j + 1 for j in sc.graph.neighbours(i)) for i in range(sc.n)},
                  sc.p)


# ----- field names, from the schemas ----------------------------------------------------

def schema_fields(kind: Kind) -> list[tuple[str, str]]:
    """(type, name) of each field of a kind's ``ros2msg`` schema, in order."""
    _, encoding, data, _ = channel_schema(kind)
    if encoding != "ros2msg":
        raise UserError(f"the {kind.name} channels' schema is {encoding!r}, which names no "
                        "fields: a layout needs the ros2msg schemas")
    out = []
    for line in data.decode().splitlines():
        line = line.split("#", 1)[0].strip()
        if line.startswith("==="):  # the definitions of nested types follow: none of ours
            break
        parts = line.split()
        if len(parts) >= 2 and "=" not in line:  # a field, not a constant
            out.append((parts[0], parts[1]))
    return out


@cache
def _common() -> frozenset[str]:
    """The fields every kind has (seq, t_send_ns, ...): the rest are a kind's own."""
    return frozenset.intersection(*(frozenset(n for _, n in schema_fields(k)) for k in Kind))


def vector_field(kind: Kind) -> str:
    """The name of a kind's value sequence (Y: ``y``, STATUS: ``uahat``, ...)."""
    names = [n for t, n in schema_fields(kind) if t == "float64[]"]
    if len(names) != 1:
        raise UserError(f"the {kind.name} schema has {len(names)} float64[] fields, not one")
    return names[0]


def status_field(name: str) -> str:
    """The schema's name of a STATUS field of hil.net.codec.STATUS_FIELDS (``S``: the
    schema may spell it otherwise: its own scalar fields come in STATUS_FIELDS order)."""
    own = [n for t, n in schema_fields(Kind.STATUS)
           if n not in _common() and not t.endswith("]")]
    if len(own) != len(STATUS_FIELDS):
        raise UserError(f"the STATUS schema has {len(own)} scalar fields of its own, "
                        f"hil.net.codec.STATUS_FIELDS {len(STATUS_FIELDS)}")
    return own[STATUS_FIELDS.index(name)]


# ----- panels ----------------------------------------------------------------------------

def series(topic: str, field: str, label: str, index: int | None = None,
           **style: object) -> dict:
    path = f"{topic}.{field}" + ("" if index is None else f"[{index}]")
    return {"value": path, "enabled": True, "timestampMethod": TIMESTAMP, "label": label,
            **style}


def vector(topic: str, kind: Kind, label: str, p: int, **style: object) -> list[dict]:
    """One series per component of a kind's value sequence (``y1``, or ``y1[0]``, ...)."""
    field = vector_field(kind)
    return [series(topic, field, label if p == 1 else f"{label}[{k}]", k, **style)
            for k in range(p)]


def status(agent: int, names: Iterable[str]) -> list[dict]:
    return [series(f"agent/{agent}/status", status_field(n), n) for n in names]


def plot(title: str, paths: list[dict]) -> dict:
    return {**PLOT, TITLE: title, "paths": paths}


def transitions(title: str, paths: list[dict]) -> dict:
    return {TITLE: title, "isSynced": True, "paths": paths}


def agent_panels(i: int, agents: Agents) -> dict[str, dict]:
    """Agent i's panels, by id (``Plot!a1-output``: the kind of panel before the ``!``)."""
    p = agents.p
    return {
        f"Plot!a{i}-output": plot(
            f"agent {i}: y against the neighbours' yhat",
            vector(f"agent/{i}/y", Kind.Y, f"y{i}", p)
            + [s for j in agents.neighbours[i]
               for s in vector(f"agent/{j}/yhat", Kind.YHAT, f"yhat{j}", p)]),
        f"Plot!a{i}-passivity": plot(
            f"agent {i}: passivity, S, dS/dt and the supply u'yhat",
            status(i, ("S", "dS", "supply"))),
        f"Plot!a{i}-detector": plot(
            f"agent {i}: detector statistic, threshold, violation",
            status(i, ("statistic", "threshold", "violation"))),
        f"StateTransitions!a{i}-mode": transitions(
            f"agent {i}: mode (0 normal, 1 defense), detector flag, alarm, armed",
            status(i, ("mode", "flag", "alarm", "armed"))),
        f"Plot!a{i}-injection": plot(
            f"agent {i}: true injection u^a against the estimate uahat",
            vector(f"truth/{i}/ua", Kind.TRUTH_UA, f"ua{i}", p)
            + vector(f"agent/{i}/status", Kind.STATUS, f"uahat{i}", p)),
        f"Plot!a{i}-events": plot(
            f"agent {i}: events, each measurement ybar sent",
            vector(f"agent/{i}/meas", Kind.MEAS, f"ybar{i}", p, showLine=False)),
    }


def overview_panels(agents: Agents) -> dict[str, dict]:
    return {
        "Plot!all-outputs": plot("every agent's output y (consensus)",
                                 [s for i in agents.ids
                                  for s in vector(f"agent/{i}/y", Kind.Y, f"y{i}", agents.p)]),
        "StateTransitions!all-modes": transitions(
            "every agent's mode (0 normal, 1 defense)",
            [series(f"agent/{i}/status", status_field("mode"), f"mode {i}")
             for i in agents.ids]),
    }


# ----- the layout tree -------------------------------------------------------------------

def split(items: Sequence[object], direction: str) -> object:
    """A mosaic tree giving each item an equal share along ``direction``."""
    if len(items) == 1:
        return items[0]
    return {"first": items[0], "second": split(items[1:], direction),
            "direction": direction, "splitPercentage": round(100 / len(items), 2)}


def grid(ids: Sequence[str], columns: int = 2) -> object:
    rows = [split(ids[k:k + columns], "row") for k in range(0, len(ids), columns)]
    return split(rows, "column")


def layout(agents: Agents) -> dict:
    """The whole layout: a tab bar, the overview first, then one tab per agent."""
    config: dict[str, dict] = {}
    tabs = []
    overview = overview_panels(agents)
    config |= overview
    tabs.append({"title": "all agents", "layout": split(list(overview), "column")})
    for i in agents.ids:
        panels = agent_panels(i, agents)
        config |= panels
        tabs.append({"title": f"agent {i}", "layout": grid(list(panels))})
    config["Tab!agents"] = {"activeTabIdx": 0, "tabs": tabs}
    return {"configById": config, "globalVariables": {}, "userNodes": {},
            "playbackConfig": {"speed": 1.0}, "layout": "Tab!agents"}


def layout_text(agents: Agents) -> str:
    return json.dumps(layout(agents), indent=2) + "\n"


def message_paths(doc: dict) -> list[str]:
    """Every message path a layout plots (what the test holds against a recording)."""
    return [p["value"] for panel in doc["configById"].values() for p in panel.get("paths", [])]
