"""The scenario file schema (TOML), validated with pydantic. Unknown fields are errors."""

from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

Matrix = list[list[float]]
Range = Annotated[list[float], Field(min_length=2, max_length=2)]
Pos = Annotated[float, Field(gt=0)]
NonNeg = Annotated[float, Field(ge=0)]


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


def _finite_matrix(v: Matrix) -> Matrix:
    if not v or not all(isinstance(r, list) and r for r in v):
        raise ValueError("must be a non-empty list of rows")
    width = len(v[0])
    for r, row in enumerate(v):
        if len(row) != width:
            raise ValueError(f"row {r + 1} has {len(row)} entries, row 1 has {width}")
        for x in row:
            if not math.isfinite(x):
                raise ValueError(f"row {r + 1} has a non-finite entry ({x})")
    return v


class ObserverCfg(Strict):
    """Observer and estimator design (hil.core.design). ``t_d`` is the estimator's reaction
    time of (attack_estimate); the estimator steps at the tick, so a t_d other than the tick
    period is replaced by it (``hil check`` says so). ``kappa`` bounds one tick's output
    correction: ||C|| ||Gd H|| <= kappa. ``estimator``: defense mode's estimator of u^a,
    ``eso`` (an extended-state observer beside the detector's, hil.core.eso), ``paper`` (the
    paper's G = B^+ H, designed with H), ``auto`` (the ESO wherever a constant injection is
    observable, else the paper's)."""

    method: Literal["place", "paper-search", "eso", "given"] = "paper-search"
    estimator: Literal["auto", "eso", "paper"] = "auto"
    t_d: Pos | None = None
    kappa: Pos = 1.0
    poles: list[float] = []
    starts: Annotated[int, Field(ge=1, le=64)] = 4
    H: Matrix | None = None

    @field_validator("poles")
    @classmethod
    def _stable_poles(cls, v: list[float]) -> list[float]:
        for x in v:
            if not math.isfinite(x) or x >= 0:
                raise ValueError(f"observer poles must be finite and negative, got {x}")
        return v


class TriggerCfg(Strict):
    q: Pos = 1.0
    c: Pos = 0.25
    c1: Pos = 1.0
    c2: NonNeg = 1.0
    d: Pos = 1.0
    epsilon: Pos | None = None  # None: derived from the detector's resolution
    psi: NonNeg = 100.0
    eta0: NonNeg = 0.0


class SensorCfg(Strict):
    """The sensor's noise and quantisation (hil.core.noise): ``noise`` "none", "uniform"
    (on [-bound, bound] per component) or "gaussian" (deviation ``sigma``, default
    bound / 3, truncated at +/- bound); ``quantum`` the reading's step (0: exact)."""

    noise: Literal["none", "uniform", "gaussian"] = "none"
    bound: NonNeg = 0.0
    sigma: Pos | None = None
    quantum: NonNeg = 0.0

    @model_validator(mode="after")
    def _bound_given(self) -> SensorCfg:
        if self.noise != "none" and self.bound == 0.0:
            raise ValueError(f"noise = {self.noise!r} needs a bound > 0")
        return self


class AgentCfg(Strict):
    A: Matrix
    B: Matrix
    C: Matrix
    x0: list[float] | None = None
    observer: ObserverCfg | None = None
    trigger: TriggerCfg | None = None
    sensor: SensorCfg | None = None

    _fin = field_validator("A", "B", "C")(_finite_matrix)


class GraphCfg(Strict):
    laplacian: Matrix | None = None
    edges: list[list[float]] | None = None

    @model_validator(mode="after")
    def _one_of(self) -> GraphCfg:
        if (self.laplacian is None) == (self.edges is None):
            raise ValueError("give exactly one of laplacian or edges")
        if self.laplacian is not None:
            _finite_matrix(self.laplacian)
        return self


class ControlCfg(Strict):
    K: Pos = 1.0
    policy: Literal["latched", "hysteresis"] = "hysteresis"
    release_s: Pos = 0.5
    release_level: NonNeg | None = None  # None: derived per agent (hil.core.design)
    defense: bool = True


class DetectorCfg(Strict):
    """The passivity detector (hil.core.detector). Its threshold and arming time are
    derived; what the scenario states is what it must see: an actuator step of
    ``min_attack`` within ``detect_within_s`` (this sets the event trigger's resolution)."""

    form: Literal["instantaneous", "windowed"] = "instantaneous"
    window_s: Pos = 0.05
    storage: Literal["kyp", "identity"] = "kyp"
    min_attack: Pos = 1.0
    detect_within_s: Pos = 0.025
    arm_within_s: Pos = 1.5  # the design keeps the observer fast enough to arm by then
    confirm_s: NonNeg = 0.0
    #: the tests whose violations raise the alarm that switches the controller (the others
    #: run beside them as baselines, hil.core.baseline, and are reported)
    switch_on: Annotated[list[Literal["passivity", "drift", "residual", "chi2"]],
                         Field(min_length=1)] = ["passivity", "drift"]


class InitCfg(Strict):
    x_low: float = -20.0
    x_high: float = 25.0

    @model_validator(mode="after")
    def _order(self) -> InitCfg:
        if not (math.isfinite(self.x_low) and math.isfinite(self.x_high)) or \
                self.x_high < self.x_low:
            raise ValueError("need finite x_low <= x_high")
        return self


Probability = Annotated[float, Field(ge=0, lt=1)]


class UniformJitter(Strict):
    dist: Literal["uniform"]
    low_ms: NonNeg = 0.0
    high_ms: NonNeg

    @model_validator(mode="after")
    def _order(self) -> UniformJitter:
        if self.high_ms < self.low_ms:
            raise ValueError(f"high_ms ({self.high_ms}) must be at least low_ms ({self.low_ms})")
        return self


class NormalJitter(Strict):
    dist: Literal["normal"]
    std_ms: Pos


class ExponentialJitter(Strict):
    dist: Literal["exponential"]
    mean_ms: Pos


class ParetoJitter(Strict):
    """Lomax (Pareto II): scale_ms * (U^(-1/shape) - 1); shape > 1 for a finite mean."""

    dist: Literal["pareto"]
    scale_ms: Pos
    shape: Annotated[float, Field(gt=1)]


Jitter = Annotated[UniformJitter | NormalJitter | ExponentialJitter | ParetoJitter,
                   Field(discriminator="dist")]


class BurstCfg(Strict):
    """Gilbert-Elliott burst loss: good -> bad with probability p per message, bad -> good
    with r, a message lost with probability loss_bad in the bad state (stationary loss
    p / (p + r) * loss_bad)."""

    p: Annotated[float, Field(gt=0, le=1)]
    r: Annotated[float, Field(gt=0, le=1)]
    loss_bad: Annotated[float, Field(gt=0, le=1)] = 1.0


class LinkCfg(Strict):
    """Impairments of one link class, applied at its receiving end (hil.net.impair has the
    model). ``bandwidth`` bytes/s of payload, ``queue_bytes`` the bottleneck's queue (none:
    unbounded); ``agents`` the receiving agents it applies to (none: every agent)."""

    latency_ms: NonNeg = 0.0
    jitter: Jitter | None = None
    loss: Probability = 0.0
    burst: BurstCfg | None = None
    duplicate: Probability = 0.0
    reorder: Probability = 0.0
    reorder_ms: NonNeg = 10.0
    bandwidth: Pos | None = None
    queue_bytes: Annotated[int, Field(gt=0)] | None = None
    agents: list[Annotated[int, Field(ge=1)]] | None = None

    @model_validator(mode="after")
    def _queue(self) -> LinkCfg:
        if self.queue_bytes is not None and self.bandwidth is None:
            raise ValueError("queue_bytes needs a bandwidth")
        return self


class LinksCfg(Strict):
    """``[network.links.sensor]`` (gateway -> controller, meas), ``[network.links.neighbour]``
    (controller j -> controller i, yhat), ``[network.links.actuator]`` (u -> uc, at the
    attacker's hop)."""

    sensor: LinkCfg | None = None
    neighbour: LinkCfg | None = None
    actuator: LinkCfg | None = None


class NetworkCfg(Strict):
    """Link conditions and node safety. ``links``: per-link impairments (LinksCfg);
    ``latency_ms``, ``jitter_ms`` (uniform on [0, jitter_ms]) and ``loss`` are the older
    spelling of the actuator link's (``actuator_link``).

    ``restart``: node kinds that ``hil run`` restarts when one of their processes dies or
    freezes mid-run (default none: a death fails the run). Not the recorder: an MCAP file
    cannot be reopened for appending, so a second recorder would overwrite the first's.
    ``max_restarts`` bounds the restarts per node (a crash loop still fails the run).
    ``lease_s``: the Zenoh lease every process announces; a frozen process loses its
    liveliness, and so is reported, within about this long (Zenoh's default, 10 s).
    ``settle_s``: a networked controller decides the detector's test of a tick once a
    measurement of that tick or a later one has come, and at the latest this long after it
    (hil.core.detector, ``delay_ticks``), so that a measurement up to that late can withdraw
    the tests that ran without it; the simulator, whose measurements are never late,
    decides at once. It must exceed the sensor path's worst latency (plant -> gateway ->
    controller), a property of the platform: on the 2-core development machine at 100 Hz
    that reached 0.12-0.24 s in four runs of case A, hence 0.25 s; each run counts the
    tests that stood on a later measurement (``unsettled_tests`` of its timing verdict).
    With the exact re-run of late data (hil.core.history) no test stands on a late
    measurement: ``settle_s`` is how long a test may wait for its data before the
    controller says its detector is *degraded* (``waiting``); the gateways' heartbeat is
    derived from it (half of it, ``heartbeat_s``), and the history's horizon is
    ``freshness_s`` (a measurement older than that is refused by the verifier anyway).

    ``timing_fault_rate``: the least attack-free rate of ticks with a timing fault (slip,
    late or lost measurement) the timing alarm assumes; each controller measures its
    platform's own over its first ``timing_calibrate_s`` and takes the larger;
    ``timing_window_s`` and ``timing_alarm_p`` are the alarm's window and its false-alarm
    probability over a run (hil.core.timing_alarm derives the bound; docs/design.md,
    note 16).
    """

    latency_ms: NonNeg = 0.0
    jitter_ms: NonNeg = 0.0
    loss: Annotated[float, Field(ge=0, lt=1)] = 0.0
    watchdog_s: Pos = 0.5
    failsafe: Literal["hold", "zero"] = "zero"
    freshness_s: Pos = 1.0
    restart: list[Literal["plant", "gateway", "controller", "attacker"]] = []
    max_restarts: Annotated[int, Field(ge=0, le=100)] = 3
    lease_s: Annotated[float, Field(ge=0.2, le=3600)] = 10.0
    settle_s: Annotated[float, Field(ge=0, le=5)] = 0.25
    timing_fault_rate: Annotated[float, Field(gt=0, lt=1)] = 0.05
    timing_calibrate_s: Pos = 1.0
    timing_window_s: Pos = 5.0
    timing_alarm_p: Annotated[float, Field(gt=0, lt=1)] = 1e-3
    links: LinksCfg = LinksCfg()

    @property
    def heartbeat_s(self) -> float:
        """The longest a gateway stays silent: half of ``settle_s``, so that a quiet tick's
        test has its data (the next heartbeat) within settle_s under a sensor latency up to
        the other half."""
        return self.settle_s / 2

    @model_validator(mode="after")
    def _one_actuator(self) -> NetworkCfg:
        if self.links.actuator is not None and (self.latency_ms or self.jitter_ms or self.loss):
            raise ValueError("latency_ms, jitter_ms and loss of [network] are the actuator "
                             "link's: give them there or in [network.links.actuator], not both")
        return self

    def actuator_link(self) -> LinkCfg | None:
        """The actuator link: ``[network.links.actuator]``, or the older ``[network]``
        latency_ms / jitter_ms / loss (jitter uniform on [0, jitter_ms], as before)."""
        if self.links.actuator is not None or not (self.latency_ms or self.jitter_ms
                                                   or self.loss):
            return self.links.actuator
        jitter = UniformJitter(dist="uniform", high_ms=self.jitter_ms) if self.jitter_ms else None
        return LinkCfg(latency_ms=self.latency_ms, jitter=jitter, loss=self.loss)


class RecordCfg(Strict):
    """Decimation of the high-rate channels (every k-th tick is recorded), and how long the
    messages only the recorder reads (truth x and u^a, status) are packed before they are
    put, as one payload (hil.net.codec.pack): 0 puts each on its own."""

    truth_every: Annotated[int, Field(ge=1)] = 1
    status_every: Annotated[int, Field(ge=1)] = 1
    pack_s: Annotated[float, Field(ge=0.0, le=1.0)] = 0.05


Scalar = float | Range


class AttackCfg(Strict):
    agent: Annotated[int, Field(ge=1)]
    kind: Literal["sine", "step", "ramp", "random", "decaying", "jam"] = "sine"
    amplitude: Scalar = 10.0
    omega: Scalar = 6.283185307179586
    phase: Scalar = 0.0
    offset: float = 0.0
    slope: float = 1.0
    rate: Pos = 1.0
    hold_s: Pos = 0.1
    start_s: NonNeg = 0.0
    stop_s: float | None = None
    when: Literal["time", "output_above", "output_below"] = "time"
    level: float = 0.0
    duration_s: Pos | None = None
    #: kind = "jam": the sensor-link jammer (hil.net.jam) over [start_s, stop_s)
    mode: Literal["drop", "delay", "replay"] | None = None
    delay_ms: Pos | None = None

    @model_validator(mode="after")
    def _jam(self) -> AttackCfg:
        if self.kind != "jam":
            if self.mode is not None or self.delay_ms is not None:
                raise ValueError("mode and delay_ms go with kind = \"jam\" only")
            return self
        if self.when != "time" or (self.stop_s is None) == (self.duration_s is None):
            raise ValueError("a jam is a time window: give start_s and one of stop_s or "
                             "duration_s")
        if (self.mode == "delay") != (self.delay_ms is not None):
            raise ValueError("delay_ms goes with mode = \"delay\", and it needs one")
        return self

    @model_validator(mode="after")
    def _window(self) -> AttackCfg:
        for name in ("amplitude", "omega", "phase"):
            v = getattr(self, name)
            vals = v if isinstance(v, list) else [v]
            if not all(math.isfinite(x) for x in vals) or (isinstance(v, list) and v[1] < v[0]):
                raise ValueError(f"{name} must be finite (a range must be [low, high])")
        if self.stop_s is not None and self.stop_s <= self.start_s:
            raise ValueError(f"stop_s ({self.stop_s}) must be after start_s ({self.start_s})")
        return self


class ScenarioCfg(Strict):
    name: str
    description: str = ""
    seed: int = 0
    duration_s: Pos = 10.0
    tick_hz: Pos = 1000.0
    agents: Annotated[list[AgentCfg], Field(min_length=1)]
    graph: GraphCfg
    control: ControlCfg = ControlCfg()
    observer: ObserverCfg = ObserverCfg()
    trigger: TriggerCfg = TriggerCfg()
    sensor: SensorCfg = SensorCfg()
    detector: DetectorCfg = DetectorCfg()
    init: InitCfg = InitCfg()
    network: NetworkCfg = NetworkCfg()
    record: RecordCfg = RecordCfg()
    attacks: list[AttackCfg] = []
