"""The health document: one model of what every node publishes on ``node/<name>/health``.

The nodes write these documents (hil.nodes.base ``health_doc`` and each kind's
``health``), the recording declares their JSON Schema (``json_schema``, generated from
these classes) so that a viewer can plot any field, and the report validates each recorded
document against the same classes before it reads one (``parse``). A test builds every
kind of node and validates its document, so a field added on one side and not the other
fails there rather than in a viewer.

A document is a JSON object discriminated by ``kind``; every kind has the common fields,
then its own. Durations in histogram summaries are microseconds.
"""

from __future__ import annotations

import json
from functools import cache
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, ValidationError


class _Doc(BaseModel):
    # extra fields are kept (a newer node's, read by an older report) but not declared
    model_config = ConfigDict(extra="allow", frozen=True)


class Histogram(_Doc):
    """A summary of a histogram of durations (hil.nodes.stats.Histogram.summary)."""

    n: int
    p50_us: float | None
    p99_us: float | None
    max_us: float | None
    min_us: float | None
    mean_us: float | None


class NodeHealth(_Doc):
    """The fields every node's document has."""

    node: str = Field(description="the node's name, e.g. controller-3")
    pid: int
    agent: int | None = Field(description="1-based agent id; null for run-wide nodes")
    seq: int = Field(description="the document's sequence number")
    t_send_ns: int = Field(description="the node's clock at send, ns since the Unix epoch")
    t: float | None = Field(description="scenario time, s since t0; null before the start")
    final: bool = Field(description="the last document, sent as the node stops")
    cpu_s: float = Field(description="CPU seconds the process has used")
    realtime: bool = Field(description="whether the node runs under SCHED_FIFO")
    first_tick: int | None = Field(None, description="the first tick the node ran")
    ticks: int
    deadline_misses: int = Field(description="ticks that woke more than a period late")
    msgs_in: int
    msgs_out: int
    sent: dict[str, int] = Field(description="messages published, per key leaf")
    rejected: dict[str, int] = Field(description="messages dropped, per reason")
    rx_latency: dict[str, Histogram] = Field(
        description="per input key, t_receive - t_send of what the node received")
    lateness: Histogram | None = Field(None, description="how late each tick woke")
    work: Histogram | None = Field(None, description="how long each tick's work took")
    callback_errors: int | None = Field(None, description="exceptions in receive callbacks")


class PlantHealth(NodeHealth):
    kind: Literal["plant"]
    slips: int = Field(description="ticks that applied an older command than assumed")
    failsafe: str = Field(description="the fail-safe policy when commands stop")
    failsafe_entries: int
    hold_expired: int = Field(0, description="ticks on zero: the newest command was older "
                              "than the command hold")
    in_failsafe: bool
    resumed_gap_s: float | None = Field(description="the gap a restart resumed across")


class GatewayHealth(NodeHealth):
    kind: Literal["gateway"]
    events: int = Field(description="measurements sent (triggered events)")
    heartbeats: int = Field(0, description="measurements sent again unchanged (heartbeat)")
    resent: int = Field(0, description="measurements put again on a controller's request")
    eta: float = Field(description="the trigger's internal variable eta")
    resyncs: int


class ControllerHealth(NodeHealth):
    kind: Literal["controller"]
    accepted: int = Field(description="measurements that passed authentication")
    steps: int
    waiting_ticks: int
    alarms: int
    late_meas: int = Field(description="measurements of a tick already run (re-run)")
    slips_seen: int = Field(0, description="slips its plant reported (corrected by re-run)")
    reruns: int = Field(0, description="re-runs of the bank on data that came late")
    rerun_ticks: int = Field(0, description="ticks those re-runs stepped again")
    refused: int = Field(0, description="measurements older than the history, refused")
    lost_meas: int = Field(0, description="measurements lost for good (sequence holes)")
    recovered: int = Field(0, description="lost ones that came later (asked for again)")
    copies: int = Field(0, description="measurements that came twice (asked again)")
    degraded: dict[str, int] = Field(
        {}, description="ticks the detector could not flag an attack in time, by reason "
        "(waiting, refused, lost, void) and in all (any)")
    degraded_now: list[str] = Field([], description="the reasons at the last tick")
    timing_alarm: bool = Field(False, description="timing faults above the platform's rate")
    timing_alarm_tick: int | None = Field(None, description="the tick it was raised at")
    timing_peak: int = Field(0, description="the most faulty ticks seen in one window")
    timing_bound: int = Field(0, description="faulty ticks in a window that raise it")
    timing_calibration: list[int] | None = Field(
        None, description="faulty ticks and ticks of the calibration (the platform's rate)")
    links: dict[str, dict[str, Any]] | None = Field(
        None, description="per impaired link (sensor/i, neighbour/j->i): hil.nodes.link")
    mode: int | None = Field(None, description="0 normal, 1 defense")
    alarm: bool | None = None
    armed: bool | None = None


class AttackerHealth(NodeHealth):
    kind: Literal["attacker"]
    lost: int
    commands: int
    attacks: list[dict[str, Any]] = Field(description="the attack book, one entry each")
    restored_commands: int
    forged: dict[str, int] = Field(description="forged measurements put, per agent")
    forge_jobs: list[dict[str, Any]]
    links: dict[str, dict[str, Any]] | None = Field(
        None, description="per impaired actuator link (actuator/i): hil.nodes.link")
    jams: list[dict[str, Any]] | None = Field(
        None, description="the sensor-link jam windows (hil.net.jam)")


class RecorderHealth(NodeHealth):
    kind: Literal["recorder"]
    written: int = Field(description="messages written to the recording")
    max_queue: int
    ignored: int
    stalls: int
    stalled_s: float
    first_stall_t: float | None = None
    stalled_since_t: float | None = None


Health = Annotated[PlantHealth | GatewayHealth | ControllerHealth | AttackerHealth
                   | RecorderHealth, Field(discriminator="kind")]
KINDS = ("plant", "gateway", "controller", "attacker", "recorder")


@cache
def _adapter() -> TypeAdapter:
    return TypeAdapter(Health)


def validate(doc: dict[str, object]) -> NodeHealth:
    """The document as its kind's model; pydantic's ValidationError when it is not one."""
    return _adapter().validate_python(doc)


def parse(payload: bytes) -> NodeHealth | None:
    """A recorded document as its kind's model, or None when it is not a valid one."""
    try:
        return _adapter().validate_json(payload)
    except (ValidationError, ValueError):
        return None


@cache
def json_schema() -> bytes:
    """The JSON Schema of every kind's document (what the recording declares)."""
    schema = _adapter().json_schema()
    schema["title"] = "hil node health"
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    return json.dumps(schema, sort_keys=True).encode()
