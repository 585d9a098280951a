"""Load a scenario file into the objects a run needs, with one-line errors."""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np
from pydantic import ValidationError

from hil.core.attacks import AttackSpec
from hil.core.design import (
    AgentDesign,
    GainSpec,
    Resolution,
    TriggerSpec,
    arm_weight,
    design_agent,
    initial_error_bound,
)
from hil.core.eso import constant_rank
from hil.core.graph import Graph
from hil.core.model import AgentModel, zoh_gramian
from hil.core.noise import SensorNoise
from hil.core.storage import Storage
from hil.net.jam import JamWindow
from hil.scenario import shipped
from hil.scenario.cache import cached_eso, cached_gains, cached_storage
from hil.scenario.errors import ScenarioError
from hil.scenario.schema import AttackCfg, ObserverCfg, ScenarioCfg

Array = np.ndarray


@dataclass
class Scenario:
    """A validated scenario with its seeded draws (initial states, attack parameters)."""

    path: str
    text: str
    cfg: ScenarioCfg
    models: list[AgentModel]
    graph: Graph
    seed: int
    x0: list[Array]
    attacks: list[AttackSpec]
    #: the sensor-link jams of the attacks list (kind = "jam"; hil.net.jam), not AttackSpecs
    jams: list[JamWindow] = field(default_factory=list)
    #: agent (0-based) -> why it has no storage function (filled by ``designs``)
    storage_errors: dict[int, str] = field(default_factory=dict, repr=False)

    @property
    def name(self) -> str:
        return self.cfg.name

    @property
    def n(self) -> int:
        return len(self.models)

    @property
    def p(self) -> int:
        return self.models[0].p

    @property
    def dt(self) -> float:
        return 1.0 / self.cfg.tick_hz

    @property
    def duration(self) -> float:
        return self.cfg.duration_s

    def ticks(self, duration: float | None = None) -> int:
        return round((self.duration if duration is None else duration) * self.cfg.tick_hz)

    def observer_cfg(self, i: int) -> ObserverCfg:
        return self.cfg.agents[i].observer or self.cfg.observer

    def trigger_spec(self, i: int) -> TriggerSpec:
        t = self.cfg.agents[i].trigger or self.cfg.trigger
        return TriggerSpec(**t.model_dump())

    def sensor(self, i: int) -> SensorNoise:
        """Agent i's sensor noise and quantisation (hil.core.noise)."""
        c = self.cfg.agents[i].sensor or self.cfg.sensor
        return SensorNoise(c.noise, c.bound, c.sigma, c.quantum)

    def estimator(self, i: int) -> str:
        """Agent i's estimator of defense mode, "eso" or "paper" (ObserverCfg.estimator;
        ``auto``: the ESO wherever a constant injection is observable, hil.core.eso)."""
        o = self.observer_cfg(i)
        if o.method == "eso" or o.estimator == "paper":
            return "paper"  # the shared-observer ESO of method "eso" is the paper's form
        if o.estimator == "eso":
            return "eso"
        m = self.models[i]
        Ad, Gd = zoh_gramian(m.A, self.dt)
        return "eso" if constant_rank(Ad, Gd @ m.B, m.C) == m.m + m.p else "paper"

    def gain_spec(self, i: int) -> GainSpec:
        o = self.observer_cfg(i)
        return GainSpec(method=o.method, kappa=o.kappa, poles=tuple(o.poles),
                        H=None if o.H is None else np.asarray(o.H, dtype=float),
                        starts=o.starts, seed=0,
                        estimator=self.cfg.control.defense and self.estimator(i) == "paper",
                        arm_weight=arm_weight(self.models[i], self.initial_error(i),
                                              self.resolution(), self.dt),
                        arm_within_s=self.cfg.detector.arm_within_s, r0=self.initial_error(i),
                        min_attack=self.cfg.detector.min_attack,
                        within_s=self.cfg.detector.detect_within_s)

    def resolution(self) -> Resolution:
        d = self.cfg.detector
        return Resolution(min_attack=d.min_attack, within_s=d.detect_within_s)

    def initial_error(self, i: int) -> float:
        """R0 of agent i: the largest initial state error the detector's bound allows for."""
        init, x0 = self.cfg.init, self.cfg.agents[i].x0
        return initial_error_bound(init.x_low, init.x_high, self.models[i].m,
                                   None if x0 is None else np.asarray(x0, dtype=float))

    def storage(self, i: int) -> Storage:
        """The detector's storage function of agent i (cached on disk); an agent without
        one (unstable A) gets a placeholder that ``hil check`` reports as a failure."""
        m = self.models[i]
        try:
            return cached_storage(m, self.cfg.detector.storage)
        except ValueError as exc:
            self.storage_errors[i] = str(exc)
            return Storage(np.eye(m.m), 0.0, float("nan"), "none", False, float("inf"))

    def design(self, i: int) -> AgentDesign:
        """Gains, storage, trigger and detector constants of agent i (0-based) at this tick."""
        m = self.models[i]
        try:
            gains = cached_gains(m, self.gain_spec(i), self.dt)
        except ValueError as exc:
            raise ScenarioError(self.path, f"agents[{i + 1}].observer", str(exc)) from None
        k_lii = self.cfg.control.K * self.graph.laplacian[i, i]
        return design_agent(m, gains, self.storage(i), self.trigger_spec(i),
                            self.resolution(), self.initial_error(i), k_lii,
                            self.estimator(i), cached_eso, self.sensor(i))

    @cached_property
    def designs(self) -> list[AgentDesign]:
        """The design of every agent (cached on disk where it is expensive)."""
        return [self.design(i) for i in range(self.n)]

    def attacked_agents(self) -> list[int]:
        return sorted({a.agent for a in self.attacks})


def _loc(loc: tuple) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part + 1}]"
        else:
            out += ("." if out else "") + str(part)
    return out


def parse_text(text: str, path: str) -> ScenarioCfg:
    """TOML text -> validated ScenarioCfg, or ScenarioError naming the first bad field."""
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(path, "", f"not valid TOML ({exc})") from None
    try:
        return ScenarioCfg.model_validate(raw)
    except ValidationError as exc:
        err = exc.errors()[0]
        msg = err["msg"].removeprefix("Value error, ")
        if err["type"] == "extra_forbidden":
            msg = "unknown field"
        elif err["type"] == "missing":
            msg = "missing field"
        more = f" (and {exc.error_count() - 1} more)" if exc.error_count() > 1 else ""
        raise ScenarioError(path, _loc(err["loc"]), msg + more) from None


def _draw(v: float | list[float], rng: np.random.Generator) -> float:
    return float(rng.uniform(v[0], v[1])) if isinstance(v, list) else float(v)


def _attack(a: AttackCfg, rng: np.random.Generator, seed: int) -> AttackSpec:
    stop = a.stop_s if a.stop_s is not None else float("inf")
    return AttackSpec(
        agent=a.agent - 1, kind=a.kind, amplitude=_draw(a.amplitude, rng),
        omega=_draw(a.omega, rng), phase=_draw(a.phase, rng), offset=a.offset, slope=a.slope,
        rate=a.rate, hold=a.hold_s, seed=seed, start=a.start_s, stop=stop, when=a.when,
        level=a.level, duration=a.duration_s if a.duration_s is not None else float("inf"))


def _jam(a: AttackCfg, ident: str) -> JamWindow:
    stop = a.stop_s if a.stop_s is not None else a.start_s + (a.duration_s or 0.0)
    return JamWindow(ident, a.agent, a.mode or "drop", a.start_s, stop, a.delay_ms or 0.0)


def build(cfg: ScenarioCfg, path: str, text: str, seed: int | None = None) -> Scenario:
    """Semantic checks (shapes, graph, agents) and the seeded draws."""
    models = []
    for i, a in enumerate(cfg.agents):
        try:
            models.append(AgentModel(np.array(a.A), np.array(a.B), np.array(a.C)))
        except ValueError as exc:
            raise ScenarioError(path, f"agents[{i + 1}]", str(exc)) from None
        if models[-1].p != models[0].p:
            raise ScenarioError(path, f"agents[{i + 1}].B",
                                f"has {models[-1].p} inputs, agent 1 has {models[0].p} "
                                "(output consensus needs a common p)")
    n = len(models)
    try:
        if cfg.graph.laplacian is not None:
            graph = Graph(np.array(cfg.graph.laplacian))
        else:
            graph = Graph.from_edges(n, cfg.graph.edges or [])
    except ValueError as exc:
        raise ScenarioError(path, "graph", str(exc)) from None
    if graph.n != n:
        raise ScenarioError(path, "graph", f"has {graph.n} nodes but there are {n} agents")
    if not graph.strongly_connected():
        raise ScenarioError(path, "graph", "is not strongly connected (assumption A3)")
    seed = cfg.seed if seed is None else seed
    rng_x = np.random.default_rng([seed, 1])
    x0 = []
    for i, (a, m) in enumerate(zip(cfg.agents, models, strict=True)):
        if a.x0 is not None:
            if len(a.x0) != m.m:
                raise ScenarioError(path, f"agents[{i + 1}].x0",
                                    f"has {len(a.x0)} entries, the agent has {m.m} states")
            x0.append(np.array(a.x0, dtype=float))
            rng_x.uniform(size=m.m)  # keep the other agents' draws independent of overrides
        else:
            x0.append(rng_x.uniform(cfg.init.x_low, cfg.init.x_high, size=m.m))
    rng_a = np.random.default_rng([seed, 2])
    attacks, jams = [], []
    for k, a in enumerate(cfg.attacks):
        if a.agent > n:
            raise ScenarioError(path, f"attacks[{k + 1}].agent", f"is {a.agent}, only {n} agents")
        if a.kind == "jam":
            jams.append(_jam(a, f"s{k + 1}"))
            continue
        attacks.append(_attack(a, rng_a, seed))
    for i in range(n):
        o = cfg.agents[i].observer or cfg.observer
        need = {"place": models[i].m, "eso": models[i].m + models[i].p}.get(o.method)
        if need is not None and len(o.poles) != need:
            raise ScenarioError(path, f"agents[{i + 1}].observer.poles" if cfg.agents[i].observer
                                else "observer.poles",
                                f"method {o.method!r} needs {need} poles, got {len(o.poles)}")
    return Scenario(path, text, cfg, models, graph, seed, x0, attacks, jams)


def load_scenario(path: str | Path, seed: int | None = None) -> Scenario:
    """Read, validate and build a scenario file, or a shipped scenario by name
    (hil.scenario.shipped); every failure is a ScenarioError."""
    if not Path(path).exists() and (found := shipped.find(str(path))) is not None:
        path = found
    p = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        known = ", ".join(shipped.names())
        raise ScenarioError(p, "", "no such file" + (f" (nor a shipped scenario: {known})"
                                                     if known else "")) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(p, "", f"cannot be read ({exc})") from None
    return build(parse_text(text, p), p, text, seed)
