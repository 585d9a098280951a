"""Design against the exact sampled loop: radii, the norm bound, storage, trigger constants."""

import numpy as np
import pytest

from hil.core.design import (
    GainSpec,
    Resolution,
    TriggerSpec,
    design_agent,
    design_gains,
    norm_bound,
)
from hil.core.loop import SampledLoop, radius
from hil.core.model import AgentModel, zoh
from hil.core.storage import find_storage, lmi_matrix
from tests.builders import OSC_B, OSC_C, case_a


def adhoc_error_matrix(m: AgentModel, H: np.ndarray, G: np.ndarray, dt: float) -> np.ndarray:
    """The earlier check: the error fed through ZOH(A - HC, B), the held ybar dropped."""
    Phi, Gam = zoh(m.A - H @ m.C, m.B, dt)
    return np.block([[Phi, Gam], [-G @ m.C, np.eye(m.p)]])


def test_the_earlier_adhoc_check_passes_a_loop_that_diverges():
    """Note 8, reproduced: the H the earlier design gave agent 5 of case A, run at 200 Hz with
    its estimator step scaled by dt / t_d = 5: the ad-hoc matrix has radius 0.83, the exact
    sampled loop 1.66 (and the simulator diverges, tests/sim)."""
    m, dt = case_a(5), 5e-3
    H = np.array([[1216.49], [8345.53], [1768.16]])
    G = 5.0 * np.linalg.pinv(m.B) @ H
    assert radius(adhoc_error_matrix(m, H, G, dt)) < 0.85
    assert radius(SampledLoop.of(m, H, G, dt).M) > 1.6


@pytest.mark.parametrize("dt", [1e-3, 5e-3])
def test_search_stabilises_both_loops_within_the_norm_bound(dt):
    m = case_a(1)
    g = design_gains(m, GainSpec("paper-search"), dt)
    loop = SampledLoop.of(m, g.H, g.G, dt)
    assert loop.observer_radius() < 1 and loop.estimation_radius() < 1
    assert np.linalg.norm(g.H, 2) <= g.h_bound * (1 + 1e-6)
    assert g.h_bound == pytest.approx(norm_bound(m, dt, 1.0))
    assert np.isfinite(loop.estimate_ise())
    assert np.allclose(g.G, np.linalg.pinv(m.B) @ g.H)  # one estimator step per tick


def test_the_agents_transmission_zeros_are_eigenvalues_of_the_estimation_loop():
    """(attack_estimate) inverts the plant: whatever H, its error loop keeps (to within the
    sampling) the agent's zeros as eigenvalues; here a B = C' agent with a zero at about
    -0.71 rad/s: an estimate that cannot settle faster than about 1.4 s."""
    import scipy.signal as ss

    A = np.array([[-0.6, 0.1], [-0.2, -0.735]])
    b = np.array([[1.0], [0.2]])
    m = AgentModel(A, b, b.T)
    num, _ = ss.ss2tf(m.A, m.B, m.C, np.zeros((1, 1)))
    zero = float(np.roots(np.trim_zeros(num[0]))[0].real)
    dt = 1e-3
    rng = np.random.default_rng(0)
    for _ in range(6):
        H = rng.normal(size=(2, 1)) * 10 ** rng.uniform(0, 3)
        rates = np.log(np.linalg.eigvals(SampledLoop.of(m, H, np.linalg.pinv(m.B) @ H,
                                                        dt).M).astype(complex)).real / dt
        assert np.min(np.abs(rates - zero)) < 0.02 * abs(zero)


def test_velocity_output_keeps_an_eigenvalue_at_one_and_eso_is_refused():
    m = AgentModel(np.array([[0.0, 1.0], [-1.0, -1.0]]), OSC_B, OSC_C)
    for H in (np.array([[1.0], [5.0]]), np.array([[-30.0], [10.0]])):
        loop = SampledLoop.of(m, H, np.linalg.pinv(m.B) @ H, 1e-3)
        assert loop.invisible
        assert np.min(np.abs(np.linalg.eigvals(loop.M) - 1.0)) < 1e-9
        assert not np.isfinite(loop.estimate_ise())
    with pytest.raises(ValueError, match="transmission zero at s = 0"):
        design_gains(m, GainSpec("eso", poles=(-5, -6, -7)), 1e-3)


def test_eso_extension_places_the_undelayed_augmented_poles_and_stays_stable():
    """The ESO places [Ad, Bd; 0, I] - L [C, 0] at exp(poles dt); the loop that runs adds the
    tick of command delay, which keeps it stable here (hil check reports its radius)."""
    m, dt = case_a(3), 1e-3
    poles = (-20.0, -25.0, -30.0, -35.0)
    g = design_gains(m, GainSpec("eso", poles=poles), dt)
    lp = SampledLoop.of(m, g.H, g.G, dt)
    Aa = np.block([[lp.Ad, lp.Bd], [np.zeros((1, 3)), np.eye(1)]])
    L = np.vstack([lp.Hd, g.G])
    eig = np.sort(np.linalg.eigvals(Aa - L @ np.hstack([m.C, np.zeros((1, 1))])).real)
    assert np.allclose(eig, np.sort(np.exp(np.array(poles) * dt)), atol=1e-9)
    assert lp.estimation_radius() < 1
    assert not g.paper_form


def test_storage_is_one_kyp_for_passive_agents_and_an_index_for_case_a():
    osc = AgentModel(np.array([[0.0, 1.0], [-1.0, -1.0]]), OSC_B, OSC_C)
    st = find_storage(osc)
    assert st.passive and st.identity_ok
    assert np.allclose(st.P @ osc.B, osc.C.T, atol=1e-5)
    assert np.linalg.eigvalsh(lmi_matrix(osc, st.P, st.nu)).max() <= max(st.residual, 0) + 1e-12
    a = case_a(1)
    st = find_storage(a)
    w = np.logspace(-2, 3, 3000)
    min_re = min(float(g.real.min()) for g in a.transfer(w))
    assert not st.passive and not st.identity_ok
    assert st.nu_max == pytest.approx(min_re, rel=1e-3)  # the input-feedforward index
    assert st.nu < st.nu_max and np.linalg.eigvalsh(st.P).min() > 0
    ident = find_storage(a, "identity")
    assert np.array_equal(ident.P, np.eye(3)) and not ident.identity_ok


def test_trigger_constants_follow_the_paper_and_epsilon_follows_the_resolution():
    m, dt = case_a(2), 1e-3
    g = design_gains(m, GainSpec("place", poles=(-20, -25, -30)), dt)
    st = find_storage(m)
    t = TriggerSpec(q=2.0, c=0.5, c1=1.0, c2=3.0, d=2.0, epsilon=10.0, psi=50.0)
    d = design_agent(m, g, st, t, Resolution(), 40.0, 1.0)
    A_o = m.A - g.H @ m.C
    assert np.allclose(A_o.T @ d.P_o + d.P_o @ A_o, -2.0 * np.eye(3), atol=1e-8)
    lam_p = np.linalg.eigvalsh(d.P_o).max()
    assert d.alpha == pytest.approx(2.0 / lam_p * (1 - 2 * 0.5 / 2.0))
    assert d.beta == pytest.approx(np.linalg.norm(d.P_o, 2) ** 2 / 0.5)
    assert d.gamma == pytest.approx(np.linalg.norm(d.P_o @ g.H, 2) ** 2 / 0.5)
    assert d.Phi == pytest.approx(50.0 * dt * np.linalg.norm(m.B, 2))  # t_d = the tick
    assert d.Omega == pytest.approx(10.0 - d.beta * d.Phi**2)
    derived = design_agent(m, g, st, TriggerSpec(), Resolution(2.0, 0.02), 40.0, 1.0)
    assert derived.epsilon_derived
    assert derived.e_max == pytest.approx(2.0 * derived.footprint / (2 * (1 + derived.l1)))
    assert derived.Omega == pytest.approx(derived.gamma * derived.e_max**2)
    assert derived.noise_bound == pytest.approx(derived.e_max * (1 + derived.l1))


@pytest.mark.parametrize("dt", [1e-3, 5e-3])
def test_the_compiled_response_sums_equal_the_stacked_ones(dt):
    """The search's allocation-free sums (hil.core.loop.response_sums) are the design's."""
    from hil.core.loop import MAX_TICKS, response_sums

    m = case_a(3)
    g = design_gains(m, GainSpec("place", poles=(-20, -25, -30)), dt)
    lp = SampledLoop.of(m, g.H, g.G, dt)
    c = np.ascontiguousarray
    kd = round(0.025 / dt)
    l1, peak, window, _ = response_sums(c(lp.F), c(lp.Hd), c(lp.Bd), c(lp.C), c(lp.M), kd,
                                        MAX_TICKS)
    r = lp.responses()
    assert l1 == pytest.approx(r.l1, rel=1e-9)
    assert peak == pytest.approx(r.step_peak(), rel=1e-9)
    assert window == pytest.approx(r.footprint(kd), rel=1e-9)
