import numpy as np
import pytest

from hil.core.design import (
    GainSpec,
    TriggerSpec,
    design_agent,
    design_gains,
    discrete_estimator_error_matrix,
    estimator_error_matrix,
)
from hil.core.model import AgentModel, spectral_abscissa, spectral_radius
from tests.core.test_model import OSC_B, OSC_C, case_a


def test_pole_placement_leaves_the_paper_estimator_unstable_for_case_a():
    """DESIGN note 2: a plain H ignores the estimator, whose error matrix is then unstable."""
    m = case_a(1)
    g = design_gains(m, GainSpec("place", t_d=1e-3, poles=(-20, -25, -30)))
    assert spectral_abscissa(m.A - g.H @ m.C) < 0
    assert spectral_abscissa(estimator_error_matrix(m, g.H, g.G_a)) > 0


def test_penalised_search_stabilises_the_estimator_for_case_a_agent_1():
    m = case_a(1)
    g = design_gains(m, GainSpec("paper-search", t_d=1e-3))
    sa = spectral_abscissa(estimator_error_matrix(m, g.H, g.G_a))
    assert sa < -10  # DESIGN.md: about -16 at t_d = 1 ms
    assert spectral_radius(discrete_estimator_error_matrix(m, g, 1e-3)) < 1
    assert spectral_abscissa(m.A - g.H @ m.C) < -0.5
    assert np.allclose(g.G_a, np.linalg.pinv(m.B) @ g.H / 1e-3)


def test_velocity_output_keeps_an_eigenvalue_at_zero_and_eso_is_refused():
    m = AgentModel(np.array([[0.0, 1.0], [-1.0, 0.0]]), OSC_B, OSC_C)
    g = design_gains(m, GainSpec("place", t_d=1e-3, poles=(-5, -6)))
    eig = np.linalg.eigvals(estimator_error_matrix(m, g.H, g.G_a))
    assert np.min(np.abs(eig)) < 1e-9
    with pytest.raises(ValueError, match="transmission zero at s = 0"):
        design_gains(m, GainSpec("eso", poles=(-5, -6, -7)))


def test_eso_extension_places_the_augmented_poles():
    m = case_a(3)
    g = design_gains(m, GainSpec("eso", poles=(-20, -25, -30, -35)))
    eig = np.sort(np.linalg.eigvals(estimator_error_matrix(m, g.H, g.G_a)).real)
    assert np.allclose(eig, [-35, -30, -25, -20], atol=1e-6)
    assert not g.paper_form


def test_trigger_constants_follow_the_paper_formulas():
    m = case_a(2)
    g = design_gains(m, GainSpec("place", t_d=1e-3, poles=(-20, -25, -30)))
    t = TriggerSpec(q=2.0, c=0.5, c1=1.0, c2=3.0, d=2.0, epsilon=10.0, psi=50.0)
    d = design_agent(m, g, t, 1e-3)
    A_o = m.A - g.H @ m.C
    assert np.allclose(A_o.T @ d.P + d.P @ A_o, -2.0 * np.eye(3), atol=1e-8)
    lam_p = np.linalg.eigvalsh(d.P).max()
    assert d.alpha == pytest.approx(2.0 / lam_p * (1 - 2 * 0.5 / 2.0))
    assert d.beta == pytest.approx(np.linalg.norm(d.P, 2) ** 2 / 0.5)
    assert d.gamma == pytest.approx(np.linalg.norm(d.P @ g.H, 2) ** 2 / 0.5)
    assert d.Phi == pytest.approx(50.0 * 1e-3 * np.linalg.norm(m.B, 2))
    assert d.Omega == pytest.approx(10.0 - d.beta * d.Phi**2)
    sigma = 7.0
    assert d.miet(sigma) == pytest.approx(np.sqrt(d.Omega / (d.gamma + 2.0 * 3.0)) / (2 * sigma))
