import numpy as np
import pytest
import scipy.linalg as sla

from hil.core.graph import Graph
from hil.core.model import AgentModel, controllable, observable, passivity, relative_degree, zoh
from tests.builders import OSC_B, OSC_C, case_a


def test_zoh_matches_integral_of_matrix_exponential():
    m = case_a(2)
    Ad, Bd = zoh(m.A, m.B, 1e-3)
    assert np.allclose(Ad, sla.expm(m.A * 1e-3))
    s = np.linspace(0, 1e-3, 2001)
    integrand = np.stack([sla.expm(m.A * v) @ m.B for v in s])
    assert np.allclose(Bd, np.trapezoid(integrand, s, axis=0), rtol=1e-6, atol=1e-12)


def test_shape_errors_name_the_matrix():
    with pytest.raises(ValueError, match="B must have 3 rows"):
        AgentModel(np.eye(3), np.ones((2, 1)), np.ones((1, 3)))
    with pytest.raises(ValueError, match="NaN"):
        AgentModel(np.array([[np.nan]]), np.ones((1, 1)), np.ones((1, 1)))


def test_case_a_is_not_positive_real_though_dissipative():
    for i in range(1, 6):
        m = case_a(i)
        assert np.linalg.eigvalsh(m.A + m.A.T).max() < 0
        r = passivity(m)
        assert r.hurwitz and not r.passive
        assert r.relative_degree == 2
        assert -5e-3 < r.min_re < -1e-4
        assert 10 < r.min_re_at < 40


def test_case_b_as_printed_is_unstable_and_named():
    r = passivity(AgentModel(np.array([[0.0, 1.0], [-1.0, 1.0]]), OSC_B, OSC_C))
    assert not r.passive
    assert "0.5+0.866j" in r.reason and "0.5-0.866j" in r.reason


def test_damped_and_lossless_oscillators_are_passive():
    for a22 in (-1.0, 0.0):
        r = passivity(AgentModel(np.array([[0.0, 1.0], [-1.0, a22]]), OSC_B, OSC_C))
        assert r.passive, r.reason
        assert r.relative_degree == 1


def test_rank_tests():
    m = case_a(1)
    assert controllable(m.A, m.B) and observable(m.A, m.C)
    assert not controllable(np.diag([-1.0, -2.0]), np.array([[1.0], [0.0]]))
    assert relative_degree(AgentModel(np.eye(2) * -1, np.array([[1.0], [0.0]]),
                                      np.array([[0.0, 1.0]]))) == 3


def test_graph_checks():
    L = [[1, 0, 0, -1, 0], [-1, 1, 0, 0, 0], [0, -1, 1, 0, 0], [0, 0, -1, 2, -1],
         [0, 0, -1, 0, 1]]
    g = Graph(np.array(L, dtype=float))
    assert g.strongly_connected() and not g.balanced()
    assert g.neighbours(3) == [2, 4]
    ring = Graph.from_edges(3, [(1, 2), (2, 3), (3, 1)])
    assert ring.strongly_connected() and ring.balanced()
    assert not Graph.from_edges(3, [(1, 2), (2, 3)]).strongly_connected()
    with pytest.raises(ValueError, match="does not sum to zero"):
        Graph(np.array([[1.0, 0.0], [0.0, 0.0]]))
