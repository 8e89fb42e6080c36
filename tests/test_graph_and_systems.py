"""Context graph and the Figure-1 synthetic system."""

import numpy as np
import pytest

import ctxfilter as cf
from ctxfilter.graph import _tarjan
from ctxfilter.systems import figure1


@pytest.fixture(scope="module")
def system():
    return figure1()


@pytest.fixture(scope="module")
def results(system):
    out = []
    for p, seed in ((0, 1), (1, 2)):
        trials = system.sample_trials(p, 150, seed)
        out += cf.filter_batch(system.bank, [t.observations for t in trials], p)
    return out


def test_figure1_structure(system):
    bank = system.bank
    assert len(bank.indices(0)) == 5 and len(bank.indices(1)) == 4
    assert [bank.labels[k] for k in bank.indices(0)] == ["A", "B", "C", "D", "E"]
    assert [bank.labels[k] for k in bank.indices(1)] == ["I", "II", "III", "IV"]
    # domains overlap: some point lies in two domains of the same policy
    for p in (0, 1):
        pts = np.vstack([bank.models[k].domain.sample(300, 0) for k in bank.indices(p)])
        member = bank.domain_membership(pts)[:, bank.indices(p)]
        assert (member.sum(axis=1) >= 2).any()


def test_figure1_trials_are_explained_by_their_mode(system):
    rng = np.random.default_rng(5)
    for p in (0, 1):
        for _ in range(40):
            tr = system.sample_trial(p, rng)
            k = tr.annotations["model"]
            assert system.bank.models[k].policy == p
            assert np.all(np.isfinite(system.bank.models[k].logpdf(tr.observations[:-1], tr.observations[1:])))
            res = cf.ContextFilter(system.bank).run(tr.observations, p)
            assert all(k in s for s in res.contexts()), "the true mode is never ruled out"
            assert res.restarts.size == 0


def test_figure1_same_seed_same_trials(system):
    a = system.sample_trials(0, 5, 3)
    b = system.sample_trials(0, 5, np.random.default_rng(3))
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x.observations, y.observations)


def test_graph_from_results(system, results):
    g = cf.ContextGraph(results, system.bank)
    assert g.n_runs == len(results)
    for p in (0, 1):
        n = g.n_contexts(p)
        k = len(system.bank.indices(p))
        assert k <= n <= k * k          # at least the singletons, at most O(n^2) sets
        att = g.attractors(p)
        # within one controller's runs sets only shrink: attractors are single models
        assert att and all(len(nd[1]) == 1 for nd in att)
        for (u, v), c in g.edges.items():
            assert c > 0 and v[1] < u[1]
    assert g.n_contexts() == g.n_contexts(0) + g.n_contexts(1)
    text = g.summary()
    assert "policy 0" in text and "(attractor)" in text and "{A}" in text
    dot = g.to_dot()
    assert dot.startswith("digraph") and dot.count("doublecircle") == len(g.attractors())
    assert dot.count("->") == len(g.edges)


def test_graph_counts_small_example():
    noise = cf.UniformNoise([0.1])
    m0 = cf.LinearPhaseModel([[1.0]], [0.0], noise, cf.Box([-1.0], [1.0]))
    m1 = cf.LinearPhaseModel([[1.0]], [0.0], noise, cf.Box([0.0], [2.0]))
    bank = cf.ModelBank([m0, m1])
    f = cf.ContextFilter(bank)
    r1 = f.run([[0.5], [0.5], [0.55]], 0)       # stays {0, 1}
    r2 = f.run([[0.5], [0.45], [-0.5]], 0)      # -0.5 is outside the second domain; the jump empties the set
    r3 = f.run([[0.5], [0.45], [1.5]], 0)       # 1.5 is outside the first domain
    g = cf.ContextGraph([r1, r2, r3], bank)
    assert g.starts[(0, frozenset({0, 1}))] == 3
    assert g.visits[(0, frozenset({0, 1}))] == 3 + 2 + 2
    assert set(g.successors((0, frozenset({0, 1})))) <= {(0, frozenset({0})), (0, frozenset({1})),
                                                          (0, frozenset())}


def test_tarjan_finds_cycles():
    adj = {"a": ["b"], "b": ["c"], "c": ["a", "d"], "d": []}
    comps = sorted(sorted(c) for c in _tarjan(["a", "b", "c", "d"], adj))
    assert comps == [["a", "b", "c"], ["d"]]


def test_graph_plot(results, system, tmp_path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    g = cf.ContextGraph(results, system.bank)
    axes = g.plot()
    assert len(axes) == 2
    axes[0].figure.savefig(tmp_path / "g.png")
    plt.close("all")
    assert (tmp_path / "g.png").stat().st_size > 1000
    with pytest.raises(cf.ParameterTypeError):
        g.add("not a result")


def test_restart_edges_do_not_lead_out_of_attractors():
    noise = cf.UniformNoise([0.1])
    m0 = cf.LinearPhaseModel([[1.0]], [0.0], noise, cf.Box([-1.0], [1.0]))
    m1 = cf.LinearPhaseModel([[1.0]], [0.5], noise, cf.Box([-1.0], [1.0]))
    bank = cf.ModelBank([m0, m1])
    r = cf.ContextFilter(bank, on_empty="reset").run(np.array([[0.0], [0.0], [0.9], [0.9], [5.0], [0.2]]), 0)
    assert r.restarts.tolist() == [2, 4, 5]
    g = cf.ContextGraph([r], bank)
    assert g.restart_edges[((0, frozenset({0})), (0, frozenset({0, 1})))] == 1
    assert g.attractors(0) == [(0, frozenset({0})), (0, frozenset())]
    assert "style=dashed" in g.to_dot()


def test_phase_estimator_knows_nothing_before_the_first_measurement():
    """Review 10 #20: filtering reported the first measurement (5.0) at the steps before it."""
    from ctxfilter.phase import PhaseEstimator
    est = PhaseEstimator(measurement_std=0.01)
    m, c = est.estimate([np.nan, np.nan, 5.0, 4.9, 4.8], return_cov=True)
    assert np.isnan(m[:2]).all() and np.isnan(c[:2]).all()
    assert np.isfinite(m[2:]).all() and m[2, 0] == pytest.approx(5.0, abs=0.05)
    s = est.estimate([np.nan, np.nan, 5.0, 4.9, 4.8], smooth=True)
    assert np.isfinite(s).all()
