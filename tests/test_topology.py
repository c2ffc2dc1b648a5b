"""Tier 1: graphs, switching signal, outages, L22 and Gamma."""
import numpy as np
import pytest

from el_core.graphs import Digraph, Edge, TopologyError, lyapunov_gamma, lyapunov_x
from el_core.params import NS_PER_S
from el_experiment.scenario import load_scenario

SC = load_scenario(__import__("conftest").SCENARIOS / "paper.yaml")
MS = NS_PER_S // 1000


@pytest.mark.parametrize("t_ms,sigma", [(0, 1), (999, 1), (1000, 2), (1999, 2), (2000, 3), (2999, 3), (3000, 1),
                                        (10_000, 2), (39_999, 1)])
def test_sigma_switches_every_second_in_the_papers_order(t_ms, sigma):
    assert SC.topology.sigma(t_ms * MS) == sigma


def test_g_b_has_no_edge_during_its_outage_and_g_a_keeps_its_own():
    topo = SC.topology
    assert topo.estimate_edges(9_999 * MS) and not topo.estimate_edges(10_000 * MS)
    assert not topo.estimate_edges(19_999 * MS) and topo.estimate_edges(20_000 * MS)
    # G_A is untouched by a G_B outage.
    assert topo.sensing_edges(15_000 * MS) == topo.sensing[topo.sigma(15_000 * MS) - 1].edges


def test_graph_without_spanning_tree_is_detected():
    g = Digraph(3, (Edge(0, 1, 1.0), Edge(1, 2, 1.0)))
    assert not g.has_leader_spanning_tree()
    with pytest.raises(TopologyError):
        lyapunov_gamma(g.l22())


def test_edge_into_leader_rejected():
    with pytest.raises(TopologyError, match="enters the leader"):
        Digraph(2, (Edge(1, 0, 1.0),))


@pytest.mark.parametrize("j", [0, 1, 2])
def test_gamma_satisfies_lemma_for_paper_graphs(j):
    l22 = SC.topology.sensing[j].l22()
    gamma = lyapunov_gamma(l22)
    assert np.all(gamma > 0) and gamma.max() == pytest.approx(1.0)
    x = lyapunov_x(l22, gamma)
    assert np.allclose(x, x.T)
    assert np.linalg.eigvalsh(x)[0] > 0


def test_laplacian_has_a_zero_leader_row_and_zero_row_sums():
    lap = SC.topology.sensing[0].laplacian()
    assert np.all(lap[0] == 0)
    assert np.allclose(lap.sum(axis=1), 0)
