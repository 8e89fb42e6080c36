"""Sarsa(λ) (SMDP form): the kernel against a plain NumPy twin (hypothesis), the kept next action,
traces not cut on exploratory actions (and what a revisit does to replacing ones), the ε-greedy
draws of an ordinary run, convergence on a tiny MDP, and the checks of its input."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import ctxfilter as cf
from ctxfilter.rl import learners as L
from ctxfilter.rl import sarsa_lambda_update


def sarsa_lambda_reference(Q, E, s, a, reward, discount, s_next, a_next, done, alpha, lam, replacing):
    """Plain NumPy twin of ``sarsa_lambda_update_kernel`` (whole-table operations)."""
    Q, E = Q.copy(), E.copy()
    target = reward + (0.0 if done else discount * Q[s_next, a_next])
    delta = target - Q[s, a]
    if replacing:
        E[s, :] = 0.0
        E[s, a] = 1.0
    else:
        E[s, a] += 1.0
    Q = Q + alpha * delta * E
    E = E * (0.0 if done else discount * lam)
    return Q, E, delta


finite = st.floats(-5, 5, allow_nan=False)


@settings(max_examples=150, deadline=None)
@given(st.integers(1, 5), st.integers(1, 4), st.data())
def test_kernel_equals_the_numpy_twin(n, m, data):
    Q = np.array(data.draw(st.lists(finite, min_size=n * m, max_size=n * m)), dtype=float).reshape(n, m)
    E = np.array(data.draw(st.lists(st.floats(0, 2), min_size=n * m, max_size=n * m)), dtype=float).reshape(n, m)
    s, s_next = data.draw(st.integers(0, n - 1)), data.draw(st.integers(0, n - 1))
    a, a_next = data.draw(st.integers(0, m - 1)), data.draw(st.integers(0, m - 1))
    reward, discount = data.draw(finite), data.draw(st.floats(0, 1))
    alpha, lam = data.draw(st.floats(1e-3, 1)), data.draw(st.floats(0, 1))
    done, replacing = data.draw(st.booleans()), data.draw(st.booleans())
    Qr, Er, dr = sarsa_lambda_reference(Q, E, s, a, reward, discount, s_next, a_next, done, alpha, lam, replacing)
    d = sarsa_lambda_update(Q, E, s, a, reward, discount, s_next, a_next, done, alpha, lam, replacing)
    assert d == pytest.approx(dr, rel=1e-12, abs=1e-12)
    np.testing.assert_allclose(Q, Qr, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(E, Er, rtol=1e-12, atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 3), st.integers(0, 1), finite, st.integers(1, 5)), min_size=1,
                max_size=12), st.floats(0, 1), st.integers(0, 10 ** 6))
def test_learner_equals_the_twin_along_an_episode(steps, lam, seed):
    """The learner, driven like run_options (act, then update), applies the twin's update with the a' it returns."""
    learner = L.SarsaLambda(4, 2, alpha=0.3, gamma=0.9, epsilon=0.4, lam=lam, seed=seed)
    Q, E = np.zeros((4, 2)), np.zeros((4, 2))
    s = steps[0][0]
    a = learner.act(s)
    for k, (_, _, r, tau) in enumerate(steps):
        last = k == len(steps) - 1
        s_next = steps[k + 1][0] if not last else s
        learner.update(s, a, r, tau, s_next, last)
        a_next = learner.act(s_next) if not last else 0
        Q, E, _ = sarsa_lambda_reference(Q, E, s, a, r, 0.9 ** tau, s_next, a_next, last, 0.3, lam, True)
        np.testing.assert_allclose(learner.q_table, Q, atol=1e-12)
        np.testing.assert_allclose(learner.traces, E, atol=1e-12)
        s, a = s_next, a_next
    learner.end_episode()
    assert not learner.traces.any()


def test_by_hand_smdp_and_the_kept_action():
    g, lam, al = 0.9, 0.8, 0.5
    q = L.SarsaLambda(3, 2, alpha=al, gamma=g, lam=lam, epsilon=0.0, seed=0)
    q.set_q_table([[0, 0], [2.0, 1.0], [0.0, 3.0]])
    d1 = q.update(0, 1, 0.5, tau=2, s_next=1)            # a' = 0 (greedy at state 1), kept
    assert d1 == pytest.approx(0.5 + g ** 2 * 2.0)
    assert q.act(1) == 0
    d2 = q.update(1, 0, 1.0, tau=3, s_next=2)            # a' = 1 at state 2
    assert d2 == pytest.approx(1.0 + g ** 3 * 3.0 - 2.0)
    e01 = g ** 2 * lam
    np.testing.assert_allclose(q.q_table, [[0, al * d1 + al * d2 * e01], [2.0 + al * d2, 1.0], [0, 3.0]])
    np.testing.assert_allclose(q.traces, [[0, e01 * g ** 3 * lam], [g ** 3 * lam, 0], [0, 0]])
    q.update(2, 1, 0.0, tau=1, done=True)                # terminal: no bootstrap, traces cleared, nothing kept
    assert not q.traces.any() and q._next is None
    # the kept action is discarded by another state's act, by a greedy act, and at the end of an episode
    q.set_q_table([[0, 0], [0.0, 5.0], [5.0, 0.0]])
    q.epsilon = 1.0
    for seed in range(20):
        q.rng = np.random.default_rng(seed)
        q.update(0, 0, 0.0, 1, 1)
        kept = q._next
        assert kept is not None and kept[0] == 1
        assert q.act(1) == kept[1] and q._next is None
        q.update(0, 0, 0.0, 1, 1)
        assert q.act(2, greedy=True) == 0 and q._next is None
        q.update(0, 0, 0.0, 1, 1)
        assert q.act(1, greedy=True) == 1 and q._next is None
        q.update(0, 0, 0.0, 1, 1)
        q.end_episode()
        assert q._next is None and not q.traces.any()
    meta = q.freeze().meta
    assert meta["learner"] == "SarsaLambda" and meta["lam"] == lam and meta["traces"] == "replacing"


def test_traces_are_not_cut_on_exploratory_actions():
    """Watkins cuts them when a random pick is not greedy; Sarsa(λ) never does."""
    non_greedy = 0
    for seed in range(40):
        q = L.SarsaLambda(2, 3, epsilon=1.0, seed=seed)
        q.set_q_table([[0, 0, 0], [0.5, 0.0, 0.5]])
        q.update(0, 2, 0.0, 1, 1)
        a = q.act(1)
        non_greedy += a == 1
        assert q.traces.any()
        q.act(0)                                         # a fresh draw: never cuts either
        assert q.traces.any()
    assert non_greedy


def test_draws_are_those_of_an_epsilon_greedy_run():
    """With every reward 0 the tables stay 0, so the actions depend on the draws alone: drawing a' inside
    update must give the sequence QLearning's act draws (same seed, same calls)."""
    rng = np.random.default_rng(4)
    path = [(int(rng.integers(5)), int(rng.integers(1, 4))) for _ in range(200)]
    seqs = []
    for make in (lambda: L.QLearning(5, 3, epsilon=0.3, seed=11), lambda: L.SarsaLambda(5, 3, epsilon=0.3, seed=11)):
        learner, out = make(), []
        s = path[0][0]
        for k in range(len(path) - 1):
            a = learner.act(s)
            out.append(a)
            s_next = path[k + 1][0]
            done = k % 17 == 16
            learner.update(s, a, 0.0, path[k][1], s_next, done)
            if done:
                learner.end_episode()
            s = s_next
        seqs.append(out)
    assert seqs[0] == seqs[1] and len(set(seqs[0])) == 3


def test_deterministic_chain_greedy_values_converge_to_q_star():
    from test_learners import Chain, run

    mdp = Chain()
    q_star = mdp.q_star(0.9)
    learner = L.SarsaLambda(4, 2, alpha=0.5, gamma=0.9, epsilon=0.3, lam=0.8, seed=1)
    run(learner, mdp, 600, np.random.default_rng(0))
    learner.epsilon = 0.0                                # on-policy: with ε = 0 the target is the greedy value
    run(learner, mdp, 600, np.random.default_rng(1))
    assert [learner.greedy_action(s) for s in range(4)] == [1, 1, 1, 1]
    np.testing.assert_allclose(learner.q_table[:, 1], q_star[:, 1], atol=1e-6)


def test_lambda_one_credits_each_decision_with_its_discounted_return():
    """λ = 1, α = 1, replacing traces, a fresh table, no revisits: after the episode the first pair holds the
    episode's discounted return (the Monte-Carlo target), whatever the intermediate estimates."""
    g = 0.95
    q = L.SarsaLambda(4, 1, alpha=1.0, gamma=g, lam=1.0, epsilon=0.0, seed=0)
    rewards, taus = [0.3, -0.2, 1.0], [2, 1, 4]
    for k, (r, tau) in enumerate(zip(rewards, taus)):
        q.act(k)
        q.update(k, 0, r, tau, k + 1, k == 2)
    ret = rewards[0] + g ** 2 * (rewards[1] + g * rewards[2])
    assert q.q_table[0, 0] == pytest.approx(ret)
    assert q.q_table[1, 0] == pytest.approx(rewards[1] + g * rewards[2])


def test_validation():
    with pytest.raises(cf.ValidationError, match="'lam' parameter of SarsaLambda"):
        L.SarsaLambda(2, 2, lam=1.5)
    with pytest.raises(cf.ValidationError, match="'traces' parameter of SarsaLambda"):
        L.SarsaLambda(2, 2, traces="dutch")
    with pytest.raises(cf.ParameterTypeError, match="'lam' parameter of SarsaLambda"):
        L.SarsaLambda(2, 2, lam="high")
    q = L.SarsaLambda(2, 2)
    with pytest.raises(cf.ValidationError, match="'tau' parameter of SarsaLambda.update"):
        q.update(0, 0, 0.0, 0, 1)
    with pytest.raises(cf.ValidationError, match="'s' parameter of SarsaLambda.update"):
        q.update(7, 0, 0.0, 1, 1)
    Q, E = np.zeros((2, 2)), np.zeros((2, 2))
    with pytest.raises(cf.ValidationError, match="'a_next' parameter of sarsa_lambda_update"):
        sarsa_lambda_update(Q, E, 0, 0, 1.0, 0.5, 1, 2, False, 0.1, 0.9, True)
    with pytest.raises(cf.ValidationError, match="'E' parameter of sarsa_lambda_update .* shares memory with Q"):
        sarsa_lambda_update(Q, Q.view(), 0, 0, 1.0, 0.5, 1, 0, False, 0.1, 0.9, True)
    with pytest.raises(cf.ValidationError, match="'lam' parameter of sarsa_lambda_update"):
        sarsa_lambda_update(Q, E, 0, 0, 1.0, 0.5, 1, 0, False, 0.1, 1.5, True)
    with pytest.raises(cf.ParameterTypeError, match="'Q' parameter of sarsa_lambda_update"):
        sarsa_lambda_update([[0.0, 0.0]], E, 0, 0, 1.0, 0.5, 0, 0, False, 0.1, 0.9, True)
    with pytest.raises(cf.ParameterTypeError, match="'replacing' parameter of sarsa_lambda_update"):
        sarsa_lambda_update(Q, E, 0, 0, 1.0, 0.5, 1, 0, False, 0.1, 0.9, "yes")
    assert Q.tolist() == [[0.0, 0.0], [0.0, 0.0]] and not E.any()


def test_review16_1_a_revisit_with_another_action_clears_replacing_traces_not_accumulating_ones():
    """Review 16 #1: replacing traces clear the traces of a revisited state's other actions, so λ = 1 is the
    Monte-Carlo target only without such revisits; accumulating traces keep the trace of the first decision.
    One state, two actions, taken 0 then 1 then 0, α small so Q hardly moves within the episode: the first
    pair's change is α × (its every-visit Monte-Carlo errors) with accumulating traces, and misses the
    return after the second visit with replacing ones."""
    g, alpha = 1.0, 1e-4
    rewards = [1.0, 2.0, 8.0]
    moves = [(0, 0), (0, 1), (0, 0)]

    def episode(kind):
        q = L.SarsaLambda(1, 2, alpha=alpha, gamma=g, lam=1.0, epsilon=0.0, traces=kind, seed=0)
        for k, ((s, a), r) in enumerate(zip(moves, rewards)):
            done = k == len(moves) - 1
            q.update(s, a, r, 1, s, done, a_next=None if done else moves[k + 1][1])
        return q.q_table

    acc, rep = episode("accumulating"), episode("replacing")
    # every-visit Monte-Carlo errors of (0, 0): returns 11 (first visit) and 8 (third), Q = 0 before
    assert acc[0, 0] == pytest.approx(alpha * (11.0 + 8.0), rel=1e-3)
    assert rep[0, 0] == pytest.approx(alpha * (1.0 + 8.0), rel=1e-3)   # the trace cleared at the revisit
    assert rep[0, 1] == pytest.approx(alpha * 2.0, rel=1e-3)           # ... and (0, 1)'s at the third visit


def test_review16_2_non_finite_or_negative_traces_are_refused_naming_E():
    for fn, extra in ((sarsa_lambda_update, (1, 0)), (cf.rl.qlambda_update, (1,))):
        for bad in (np.nan, np.inf, -0.5):
            Q, E = np.zeros((2, 2)), np.zeros((2, 2))
            E[1, 0] = bad
            args = (Q, E, 0, 0, 1.0, 0.5, *extra, False, 0.1, 0.9, True)
            with pytest.raises(cf.ValidationError, match=r"'E' parameter of \w+ must hold finite, non-negative"):
                fn(*args)
            assert not Q.any()


def test_review16_3_update_takes_the_action_already_chosen_in_s_next():
    """Review 16 #3: with ``act(s')`` called before ``update`` (the textbook order) the update drew a second
    action to bootstrap on; ``a_next=`` gives it the one taken, and nothing is kept for the next act."""
    q = L.SarsaLambda(3, 2, alpha=1.0, gamma=1.0, lam=0.0, epsilon=0.0, seed=0)
    q.set_q_table([[0.0, 0.0], [1.0, 5.0], [0.0, 0.0]])
    assert q.update(0, 0, 0.0, 1, 1, False, a_next=0) == 1.0          # bootstraps on Q[1, 0], not the greedy 5
    assert q._next is None
    assert q.act(1) == 1                                              # a fresh greedy draw
    with pytest.raises(cf.ValidationError, match="'a_next' parameter of SarsaLambda.update"):
        q.update(0, 0, 0.0, 1, 1, False, a_next=7)
    assert q.update(0, 0, 0.0, 1, 1, False) == 5.0 - 1.0              # without it: drawn (greedy 1) and kept
    assert q.act(1) == 1 and q._next is None
