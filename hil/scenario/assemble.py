"""Build the core objects of a scenario for any subset of agents.

The simulator asks for all agents at once; a network node asks for its own agent. Both get
the same objects with the same constants, which is what makes the simulation a reference
for the networked run.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from hil.core.attacks import AttackSchedule, AttackSpec
from hil.core.controller import ControllerBank, SwitchingLaw
from hil.core.detector import DetectorConstants, PassivityDetector, test_mask
from hil.core.estimator import AttackEstimator
from hil.core.noise import SensorReader
from hil.core.observer import Observer
from hil.core.plant import PlantBank
from hil.core.trigger import EventTrigger
from hil.scenario.load import Scenario

Array = np.ndarray


def _ticks(seconds: float, dt: float) -> int:
    return max(1, round(seconds / dt))


def plants(sc: Scenario, agents: Sequence[int]) -> PlantBank:
    """Plants of the given 0-based agents, at their seeded initial states."""
    return PlantBank([sc.models[i] for i in agents], sc.dt, [sc.x0[i] for i in agents])


def sensors(sc: Scenario, agents: Sequence[int]) -> list[SensorReader]:
    """The sensors of the given 0-based agents (hil.core.noise), seeded by the scenario."""
    return [SensorReader(sc.sensor(i), sc.seed, i, sc.p) for i in agents]


def read_all(readers: list[SensorReader], k: int, y: Array) -> Array:
    """Tick k's readings of the outputs ``y`` (one row per reader)."""
    if all(r.noise.exact for r in readers):
        return y
    return np.stack([r.read(k, y[j]) for j, r in enumerate(readers)])


def triggers(sc: Scenario, agents: Sequence[int]) -> EventTrigger:
    """Event triggers (aux, event_cond) with each agent's derived constants."""
    ds = [sc.designs[i] for i in agents]
    t = [d.trigger for d in ds]
    return EventTrigger(
        gamma=np.array([d.gamma for d in ds]),
        beta_phi2=np.array([d.beta * d.Phi**2 for d in ds]),
        epsilon=np.array([d.epsilon for d in ds]), c1=np.array([x.c1 for x in t]),
        c2=np.array([x.c2 for x in t]), d=np.array([x.d for x in t]), dt=sc.dt,
        eta0=np.array([x.eta0 for x in t]), p=sc.p)


def detector_constants(sc: Scenario, i: int) -> DetectorConstants:
    """Agent i's detector constants (0-based), from its design."""
    m, d = sc.models[i], sc.designs[i]
    dr = d.drift
    drift = {} if dr is None else dict(lam=dr.lam, drift_noise=dr.noise,
                                       drift_envelope=dr.envelope, drift_tail=dr.tail)
    return DetectorConstants(A=m.A, B=m.B, H=d.gains.H, P=d.storage.P, nu=d.storage.nu,
                             noise=d.noise_bound, envelope=d.envelope, arm_ticks=d.arm_ticks,
                             residual=d.storage.residual, echo=d.echo,
                             level=float(release_levels(sc, [i])[0]),
                             chi_inv=None if d.chi is None else d.chi.inv,
                             chi_thr=float("inf") if d.chi is None else d.chi.threshold,
                             **drift)


def release_levels(sc: Scenario, agents: Sequence[int]) -> np.ndarray:
    """The switching law's release level per agent: the scenario's, or the derived one."""
    given = sc.cfg.control.release_level
    return np.array([sc.designs[i].release_level if given is None else given for i in agents])


def controllers(sc: Scenario, agents: Sequence[int], defense: bool = True,
                delay_ticks: int = 0) -> ControllerBank:
    """Observer + estimator + detector + switching law of the given agents; ``delay_ticks``
    the detector's decision delay (a networked controller's, hil.core.detector)."""
    cfg = sc.cfg
    ds = [sc.designs[i] for i in agents]
    observer = Observer([sc.models[i] for i in agents], [d.gains.H for d in ds], sc.dt)
    eso = [(d.loop.Ad, d.loop.Bd, d.loop.C, d.eso.L)
           if d.eso is not None and d.eso.available else None for d in ds]
    estimator = AttackEstimator([np.zeros_like(d.gains.G) if e is not None else d.gains.G
                                 for d, e in zip(ds, eso, strict=True)], eso, observer.M)
    det = cfg.detector
    detector = PassivityDetector([detector_constants(sc, i) for i in agents], sc.dt, det.form,
                                 _ticks(det.window_s, sc.dt), 1 + round(det.confirm_s / sc.dt),
                                 delay_ticks, test_mask(det.switch_on))
    law = SwitchingLaw(len(agents), cfg.control.policy, _ticks(cfg.control.release_s, sc.dt),
                       release_levels(sc, agents),
                       np.array([defense and cfg.control.defense and d.defense_available
                                 for d in ds]))
    return ControllerBank(observer, estimator, detector, law)


def schedule(sc: Scenario, attacks: Sequence[AttackSpec] | None = None) -> AttackSchedule:
    """The attack schedule of the whole run (the attacker injects on every agent)."""
    return AttackSchedule(list(sc.attacks if attacks is None else attacks), sc.n, sc.p)
