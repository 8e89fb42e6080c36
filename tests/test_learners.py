"""Tabular Q-learning / Watkins Q(λ): optimum on tiny MDPs, SMDP discounting by hand, trace
cutting, hashable labels, frozen policies on disk, and the jitted foraging trainer."""

import json
import zipfile

import numpy as np
import pytest

import ctxfilter as cf
from ctxfilter.rl import foraging as RF
from ctxfilter.rl import learners as L
from ctxfilter.envs import ForagingParams
from ctxfilter.envs import foraging as F


# ----------------------------------------------------------------------------- a tiny MDP
class Chain:
    """States 0..3 on a line; actions 0 (left) and 1 (right); with probability ``slip`` the
    other action happens.  Right from 3 ends the episode with reward 1; left from 0 ends it
    with reward 0.2 (a tempting local optimum for a short horizon)."""

    n_states, n_actions = 4, 2

    def __init__(self, slip=0.0):
        self.slip = slip

    def outcomes(self, s, a):
        """[(prob, reward, s_next or None)]"""
        out = []
        for act, p in ((a, 1 - self.slip), (1 - a, self.slip)):
            if p == 0:
                continue
            if act == 1:
                out.append((p, 1.0, None) if s == 3 else (p, 0.0, s + 1))
            else:
                out.append((p, 0.2, None) if s == 0 else (p, 0.0, s - 1))
        return out

    def q_star(self, gamma):
        q = np.zeros((4, 2))
        for _ in range(2000):
            v = q.max(axis=1)
            q = np.array([[sum(p * (r + (0 if n is None else gamma * v[n])) for p, r, n in self.outcomes(s, a))
                           for a in range(2)] for s in range(4)])
        return q

    def sample(self, s, a, rng):
        outs = self.outcomes(s, a)
        k = 0 if len(outs) == 1 or rng.random() < outs[0][0] else 1
        return outs[k][1], outs[k][2]


def run(learner, mdp, episodes, rng, alpha=None):
    for ep in range(episodes):
        if alpha is not None:
            learner.alpha = alpha(ep)
        s = int(rng.integers(4))
        a = learner.act(s)
        for _ in range(200):
            r, s2 = mdp.sample(s, a, rng)
            learner.update(s, a, r, 1, s2, s2 is None)
            if s2 is None:
                break
            s, a = s2, learner.act(s2)
        learner.end_episode()


@pytest.mark.parametrize("make", [
    lambda: L.QLearning(4, 2, alpha=0.5, gamma=0.9, epsilon=0.3, seed=1),
    lambda: L.WatkinsQLambda(4, 2, alpha=0.5, gamma=0.9, epsilon=0.3, lam=0.8, seed=1),
    lambda: L.WatkinsQLambda(4, 2, alpha=0.5, gamma=0.9, epsilon=0.3, lam=0.8, traces="accumulating", seed=1),
], ids=["q", "qlambda-replacing", "qlambda-accumulating"])
def test_deterministic_chain_converges_to_q_star(make):
    mdp = Chain()
    q_star = mdp.q_star(0.9)
    learner = make()
    run(learner, mdp, 600, np.random.default_rng(0))
    np.testing.assert_allclose(learner.q_table, q_star, atol=1e-6)
    assert [learner.greedy_action(s) for s in range(4)] == [1, 1, 1, 1]


@pytest.mark.parametrize("make", [
    lambda: L.QLearning(4, 2, gamma=0.9, epsilon=0.3, seed=2),
    lambda: L.WatkinsQLambda(4, 2, gamma=0.9, epsilon=0.3, lam=0.7, seed=2),
], ids=["q", "qlambda"])
def test_slippery_chain_converges_to_q_star(make):
    mdp = Chain(slip=0.25)
    q_star = mdp.q_star(0.9)
    learner = make()
    run(learner, mdp, 4000, np.random.default_rng(3), alpha=lambda ep: 0.2 / (1 + ep / 400))
    np.testing.assert_allclose(learner.q_table, q_star, atol=0.05)
    assert learner.freeze().action_table(4).tolist() == np.argmax(q_star, axis=1).tolist()


def test_short_horizon_prefers_the_local_optimum():
    """With γ = 0.5 the 0.2 exit is optimal from state 0: the learner must find that too."""
    mdp = Chain()
    q_star = mdp.q_star(0.5)
    assert np.argmax(q_star[0]) == 0 and np.argmax(q_star[3]) == 1
    learner = L.QLearning(4, 2, alpha=0.5, gamma=0.5, epsilon=0.3, seed=4)
    run(learner, mdp, 600, np.random.default_rng(5))
    np.testing.assert_allclose(learner.q_table, q_star, atol=1e-6)


# ----------------------------------------------------------------------------- SMDP by hand
def test_smdp_discounting_q_learning_by_hand():
    learner = L.QLearning(3, 2, alpha=0.5, gamma=0.9)
    learner.set_q_table([[0, 0], [0, 0], [1.0, 2.0]])
    delta = learner.update(0, 1, reward=0.7, tau=3, s_next=2)
    assert delta == pytest.approx(0.7 + 0.9 ** 3 * 2.0)
    assert learner.q_table[0, 1] == pytest.approx(0.5 * (0.7 + 0.729 * 2.0))
    # terminal: no bootstrap, whatever s_next is
    learner.update(1, 0, reward=0.3, tau=2, s_next=None, done=True)
    assert learner.q_table[1, 0] == pytest.approx(0.15)
    # tau = 1 is the ordinary update
    learner.update(1, 1, reward=0.0, tau=1, s_next=2)
    assert learner.q_table[1, 1] == pytest.approx(0.5 * 0.9 * 2.0)


def test_smdp_discounting_qlambda_by_hand():
    lam, g, a = 0.8, 0.9, 0.5
    learner = L.WatkinsQLambda(3, 2, alpha=a, gamma=g, lam=lam)
    learner.set_q_table([[0, 0], [0, 0], [1.0, 2.0]])
    assert learner.update(0, 1, 0.0, tau=2, s_next=1) == 0.0
    np.testing.assert_allclose(learner.traces, [[0, g ** 2 * lam], [0, 0], [0, 0]])
    d2 = learner.update(1, 0, 1.0, tau=3, s_next=2)
    assert d2 == pytest.approx(1.0 + g ** 3 * 2.0)
    e01 = g ** 2 * lam
    expect_q = [[0, a * d2 * e01], [a * d2, 0], [1, 2]]
    np.testing.assert_allclose(learner.q_table, expect_q)
    np.testing.assert_allclose(learner.traces, [[0, e01 * g ** 3 * lam], [g ** 3 * lam, 0], [0, 0]])
    # a terminal update clears every trace
    learner.update(2, 1, 0.0, tau=1, done=True)
    assert not learner.traces.any()


def test_replacing_and_accumulating_traces():
    rep = L.WatkinsQLambda(2, 2, gamma=1.0, lam=1.0)
    acc = L.WatkinsQLambda(2, 2, gamma=1.0, lam=1.0, traces="accumulating")
    for learner in (rep, acc):
        learner.update(0, 1, 0.0, 1, 0)
        learner.update(0, 0, 0.0, 1, 0)
        learner.update(0, 0, 0.0, 1, 1)
    np.testing.assert_allclose(rep.traces[0], [1.0, 0.0])     # replacing clears the other action of s
    np.testing.assert_allclose(acc.traces[0], [2.0, 1.0])


def test_watkins_cut_on_exploratory_actions_only():
    cut = kept = 0
    for seed in range(40):
        learner = L.WatkinsQLambda(2, 3, epsilon=1.0, seed=seed)
        learner.set_q_table([[0, 0, 0], [0.5, 0.0, 0.5]])
        learner.update(0, 2, 0.0, 1, 1)
        assert learner.traces.any()
        a = learner.act(1)
        if a == 1:       # not greedy: traces cut
            assert not learner.traces.any()
            cut += 1
        else:            # a random pick that happens to be greedy (a tie is greedy): kept
            assert learner.traces.any()
            kept += 1
    assert cut and kept
    greedy = L.WatkinsQLambda(2, 3, epsilon=0.0, seed=0)
    greedy.update(0, 0, 0.0, 1, 1)
    greedy.act(1)
    assert greedy.traces.any()
    greedy.end_episode()
    assert not greedy.traces.any()


def test_epsilon_greedy_statistics():
    learner = L.QLearning(1, 4, epsilon=0.2, seed=7)
    learner.set_q_table([[0.0, 1.0, 0.0, 0.0]])
    acts = np.array([learner.act(0) for _ in range(20000)])
    assert abs(np.mean(acts != 1) - 0.2 * 3 / 4) < 0.01
    # ties are broken at random, not always towards the first action
    tied = L.QLearning(1, 3, epsilon=0.0, seed=8)
    counts = np.bincount([tied.act(0) for _ in range(3000)], minlength=3)
    assert counts.min() > 850
    assert tied.greedy_action(0) == 0                       # greedy_action is deterministic


def test_seeded_learners_reproduce():
    def go(seed):
        learner = L.WatkinsQLambda(4, 2, epsilon=0.3, seed=seed)
        run(learner, Chain(0.25), 50, np.random.default_rng(0))
        return learner.q_table
    np.testing.assert_array_equal(go(3), go(3))
    assert not np.array_equal(go(3), go(4))


# ----------------------------------------------------------------------------- labels
def test_hashable_states_and_actions_and_growth():
    learner = L.WatkinsQLambda(None, ["left", "right", "wait"], alpha=0.5, gamma=0.9, seed=0)
    assert learner.n_states == 0
    ctx_a, ctx_b = frozenset({1, 2}), ("ctx", 3)
    a = learner.act(ctx_a)
    assert a in ("left", "right", "wait") and learner.n_states == 1
    learner.update(ctx_a, "right", 1.0, 2, ctx_b)
    assert learner.states == (ctx_a, ctx_b)
    assert learner.q_values(ctx_a)[1] == pytest.approx(0.5)
    assert learner.q_values("never seen").tolist() == [0.0, 0.0, 0.0]
    assert learner.greedy_action(ctx_a) == "right"
    for k in range(40):                      # growth beyond the initial capacity keeps the table
        learner.update(("s", k), "wait", 0.0, 1, ("s", k + 1))
    assert learner.n_states == 43 and learner.q_values(ctx_a)[1] == pytest.approx(0.5)
    fixed = L.QLearning(["a", "b"], 2)
    # the message names the argument and the method (review 11 #10e)
    with pytest.raises(cf.ValidationError, match="'s' parameter of QLearning.update must be a known state; got 'c'"):
        fixed.update("c", 0, 0.0, 1, "a")
    with pytest.raises(cf.ValidationError, match=r"'a' parameter of QLearning.update must be a known action "
                                                 r"\(labels 0..1\); got 2"):
        fixed.update("a", 2, 0.0, 1, "b")
    with pytest.raises(cf.ValidationError, match="'s_next' parameter of QLearning.update must be a known state"):
        fixed.update("a", 0, 0.0, 1, "z")
    with pytest.raises(cf.ValidationError, match=r"'s' parameter of QLearning.q_values must be a known state "
                                                 r"\(labels 0..3\); got 7"):
        L.QLearning(4, 2).q_values(7)
    with pytest.raises(cf.ParameterTypeError, match="hashable"):
        L.QLearning([[1], [2]], 2)


def test_learner_validation():
    with pytest.raises(cf.ValidationError, match="'alpha' parameter of QLearning must be in"):
        L.QLearning(2, 2, alpha=1.5)
    with pytest.raises(cf.ValidationError, match="'lam' parameter of WatkinsQLambda"):
        L.WatkinsQLambda(2, 2, lam=2)
    with pytest.raises(cf.ValidationError, match="'traces' parameter"):
        L.WatkinsQLambda(2, 2, traces="dutch")
    learner = L.QLearning(2, 2)
    with pytest.raises(cf.ValidationError, match="'tau' parameter of QLearning.update"):
        learner.update(0, 0, 1.0, 0, 1)
    with pytest.raises(cf.ValidationError, match="'s_next' parameter"):
        learner.update(0, 0, 1.0, 1, None)
    with pytest.raises(cf.ParameterTypeError, match="'done' parameter"):
        learner.update(0, 0, 1.0, 1, 1, done=1)
    with pytest.raises(cf.ParameterTypeError, match="numpy.random.Generator"):
        L.QLearning(2, 2, seed="x")


# ----------------------------------------------------------------------------- frozen policies
def test_frozen_policy_save_load_round_trip(tmp_path):
    states = [0, "home", ("ctx", 1), frozenset({2, 3}), True, 2.5, None]
    q = np.random.default_rng(0).normal(size=(len(states), 3))
    pol = L.GreedyPolicy(q, states, ["a", 7, ("x", "y")], default=7, meta={"note": "test"})
    path = tmp_path / "p.npz"
    pol.save(path)
    back = L.GreedyPolicy.load(path)
    assert back == pol and back.meta == {"note": "test"}
    assert back.states == tuple(states) and [type(s) for s in back.states] == [type(s) for s in states]
    for s in states:
        assert back(s) == pol(s) == pol.actions[int(np.argmax(q[pol.states.index(s)]))]
    assert back("unknown") == 7
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.npz"]    # no temporary file left
    with np.load(path, allow_pickle=False) as npz:                    # loads without pickle
        assert all(npz[k].dtype != object for k in npz.files)


def test_frozen_policy_from_learner_and_errors(tmp_path):
    learner = L.QLearning(3, 2)
    learner.set_q_table([[0, 1], [1, 0], [0, 0]])
    pol = learner.freeze()
    assert [pol(s) for s in range(3)] == [1, 0, 0]        # ties -> first action
    assert pol.action_table(3).tolist() == [1, 0, 0]
    with pytest.raises(cf.ValidationError, match="unknown state 5"):
        pol(5)
    with pytest.raises(cf.ValidationError, match="state 3 is not in the policy"):
        pol.action_table(4)
    assert pol.meta["learner"] == "QLearning"
    with pytest.raises(cf.ParameterTypeError, match="can store labels"):
        L.GreedyPolicy(np.zeros((1, 2)), [object()], 2).save(tmp_path / "bad.npz")
    # a damaged or edited file is refused
    path = tmp_path / "p.npz"
    pol.save(path)
    raw = bytearray(path.read_bytes())
    raw[len(raw) // 2] ^= 0xFF
    (tmp_path / "damaged.npz").write_bytes(bytes(raw))
    with pytest.raises(cf.FileFormatError):
        L.GreedyPolicy.load(tmp_path / "damaged.npz")
    with np.load(path, allow_pickle=False) as npz:
        arrays = {k: npz[k] for k in npz.files}
    arrays["q"] = arrays["q"] + 1.0
    np.savez(tmp_path / "edited.npz", **arrays)
    with pytest.raises(cf.FileFormatError, match="checksum"):
        L.GreedyPolicy.load(tmp_path / "edited.npz")
    meta = json.loads(arrays["__meta__"].tobytes())
    assert meta["format"] == "ctxfilter.GreedyPolicy" and meta["version"] == 1
    with zipfile.ZipFile(path) as z:
        assert sorted(z.namelist()) == ["__meta__.npy", "greedy.npy", "q.npy"]


# ----------------------------------------------------------------------------- foraging trainer
def _twin_eps_greedy(row, eps, rng):
    n = row.size
    m = row.max()
    if F.uniform01(rng) < eps:
        a = min(int(F.uniform01(rng) * n), n - 1)
        return a, bool(row[a] < m)
    ties = np.flatnonzero(row == m)
    k = 0 if ties.size == 1 else min(int(F.uniform01(rng) * ties.size), ties.size - 1)
    return int(ties[k]), False


@pytest.mark.parametrize("algorithm", ["q", "qlambda"])
@pytest.mark.parametrize("world", ["static", "dynamic"])
def test_jitted_trainer_equals_python_learner_twin(algorithm, world):
    """The jitted loop is the Python learner classes run on the functional core, step for step."""
    p = ForagingParams.for_world(world)
    par, types = p.packed
    kw = dict(alpha=0.2, gamma=0.95, epsilon=0.3)
    n_ep = 60
    # jitted
    st = F.empty_state(p)
    st.rng[0] = np.uint64(123)
    Q = np.zeros((p.n_observations, 5))
    E = np.zeros_like(Q)
    perf = np.empty(n_ep)
    length = np.empty(n_ep, np.int64)
    RF._train_kernel(par, types, st.rng, st.frog, st.prey, Q, E, n_ep, kw["alpha"], kw["gamma"], kw["epsilon"],
                    0.8, algorithm == "qlambda", True, perf, length)
    # Python twin
    learner = (L.QLearning(p.n_observations, 5, **kw) if algorithm == "q" else
               L.WatkinsQLambda(p.n_observations, 5, lam=0.8, **kw))
    tw = F.empty_state(p)
    tw.rng[0] = np.uint64(123)
    for ep in range(n_ep):
        F.reset_kernel(par, types, tw.rng, tw.frog, tw.prey)
        learner.end_episode()
        s = F.observe(p, tw)
        a, _ = _twin_eps_greedy(learner.q_values(s), kw["epsilon"], tw.rng)
        steps = 0
        while True:
            r = F.step_kernel(par, types, tw.rng, tw.frog, tw.prey, a)
            steps += 1
            s2 = F.observe(p, tw)
            status = F.STATUS[int(tw.frog[F.F_STATUS])]
            learner.update(s, a, r, 1, s2, status in ("starved", "cleared"))
            if status != "running":
                break
            a2, explored = _twin_eps_greedy(learner.q_values(s2), kw["epsilon"], tw.rng)
            if explored:
                learner.cut_traces()
            s, a = s2, a2
        assert steps == length[ep]
        assert perf[ep] == tw.frog[F.F_EATEN] / tw.frog[F.F_TOTAL]
    np.testing.assert_array_equal(Q, learner.q_table)
    assert perf.sum() > 0 and Q.any()


def test_train_foraging_is_seeded_and_quiet(capsys):
    a = RF.train_foraging("static", algorithm="q", n_episodes=300, seed=5, progress=False)
    b = RF.train_foraging("static", algorithm="q", n_episodes=300, seed=5, progress=False)
    c = RF.train_foraging("static", algorithm="q", n_episodes=300, seed=6, progress=False)
    np.testing.assert_array_equal(a.learner.q_table, b.learner.q_table)
    assert not np.array_equal(a.learner.q_table, c.learner.q_table)
    assert a.performance.shape == (300,) and ((a.performance >= 0) & (a.performance <= 1)).all()
    assert a.policy.meta["world"] == "static" and a.policy.meta["epsilon"] == [0.2, 0.0]
    assert a.learner.epsilon == 0.0 and a.learner.alpha == 0.01
    assert capsys.readouterr().err == ""
    with pytest.raises(cf.ValidationError, match="'algorithm' parameter of train_foraging"):
        RF.train_foraging("static", algorithm="sarsa")
    with pytest.raises(cf.ValidationError, match="'epsilon' parameter of train_foraging must be in"):
        RF.train_foraging("static", epsilon=(0.2, 1.5))


def test_training_beats_a_random_table_and_evaluates_fast():
    res = RF.train_foraging("static", algorithm="qlambda", n_episodes=3000, seed=1, progress=False)
    learned = F.rollout_greedy(res.policy, "static", 1000, seed=77).summary()
    random_table = np.random.default_rng(0).integers(0, 5, 36)
    rand = F.rollout_table(random_table, "static", 1000, seed=77).summary()
    assert learned.mean > rand.mean + 0.2, (learned, rand)


def test_component_policies_structure():
    pols = RF.foraging_component_policies(seed=0, n_episodes=200, progress=False)
    assert list(pols) == ["P1", "P2", "P3", "P4"]
    assert [r.world for r in pols.values()] == ["static", "static", "dynamic", "dynamic"]
    assert [r.policy.meta["algorithm"] for r in pols.values()] == ["q", "qlambda", "qlambda", "qlambda"]
    assert isinstance(pols["P1"].learner, L.QLearning) and isinstance(pols["P2"].learner, L.WatkinsQLambda)
    assert pols["P3"].learner.q_table.shape == (108, 5)
    assert not np.array_equal(pols["P3"].learner.q_table, pols["P4"].learner.q_table)


def test_component_subset_matches_the_full_set():
    from ctxfilter.rl.foraging import foraging_component_policies

    full = foraging_component_policies(seed=3, n_episodes=1500, progress=False)
    some = foraging_component_policies(seed=3, n_episodes=1500, progress=False, names=("P2", "P4"))
    assert list(some) == ["P2", "P4"]
    for name in some:
        assert np.array_equal(full[name].policy.q_table, some[name].policy.q_table)
    with pytest.raises(cf.ValidationError, match="'names'"):
        foraging_component_policies(seed=3, n_episodes=10, names=("P9",))


def test_public_update_kernels_check_their_input():
    """Review 10 #18: q_update / qlambda_update wrote outside the table for a bad row (heap corruption),
    truncated updates into int tables, and raised numba TypingErrors for lists."""
    from ctxfilter.rl import q_update, qlambda_update
    Q = np.zeros((2, 2))
    Q[1] = [0.0, 2.0]
    assert q_update(Q, 0, 1, 1.0, 0.5, 1, False, 0.1) == 2.0 and Q[0, 1] == pytest.approx(0.2)
    bad = [((np.zeros((2, 2)), 5, 1, 1.0, 0.5, 1, False, 0.1), cf.ValidationError, "'s'"),
           ((np.zeros((2, 2)), -1, 0, 1.0, 0.5, 0, False, 0.1), cf.ValidationError, "'s'"),
           ((np.zeros((2, 2)), 0, 2, 1.0, 0.5, 0, False, 0.1), cf.ValidationError, "'a'"),
           ((np.zeros((2, 2)), 0, 0, 1.0, 0.5, 2, False, 0.1), cf.ValidationError, "'s_next'"),
           ((np.zeros((2, 2), dtype=np.int64), 0, 1, 1.0, 0.5, 1, False, 0.1), cf.ParameterTypeError, "float64"),
           (([[0.0, 0.0]], 0, 0, 1.0, 0.5, 0, False, 0.1), cf.ParameterTypeError, "'Q'"),
           ((np.zeros((2, 2)), 0, 0, np.nan, 0.5, 0, False, 0.1), cf.ValidationError, "'reward'"),
           ((np.zeros((2, 2)), 0, 0, 1.0, 0.5, 0, "no", 0.1), cf.ParameterTypeError, "'done'"),
           ((np.zeros((2, 2)), 0, 0, 1.0, 0.5, 0, False, -1.0), cf.ValidationError, "'alpha'"),
           ((np.zeros((2, 2)), 0, 0, 1.0, 1.5, 0, False, 0.1), cf.ValidationError, "'discount'"),
           ((np.zeros((0, 2)), 0, 0, 1.0, 0.5, 0, False, 0.1), cf.ValidationError, "at least one state")]
    ro = np.zeros((2, 2))
    ro.setflags(write=False)
    bad.append(((ro, 0, 0, 1.0, 0.5, 0, False, 0.1), cf.ValidationError, "writable"))
    for args, exc, match in bad:
        with pytest.raises(exc, match=match):
            q_update(*args)
    E = np.zeros((2, 2))
    Q = np.zeros((2, 2))
    assert qlambda_update(Q, E, 0, 1, 1.0, 0.5, 1, False, 0.1, 0.9, True) == 1.0
    np.testing.assert_allclose(E, [[0.0, 0.45], [0.0, 0.0]])
    with pytest.raises(cf.ValidationError, match="'E'"):
        qlambda_update(Q, np.zeros((3, 2)), 0, 1, 1.0, 0.5, 1, False, 0.1, 0.9, True)
    # review 12 #5: booleans as numbers, E aliasing Q, non-finite entries the update reads
    for i, name in ((3, "reward"), (4, "discount"), (7, "alpha")):
        args = [np.zeros((2, 2)), 0, 1, 1.0, 0.5, 1, False, 0.1]
        args[i] = True
        with pytest.raises(cf.ParameterTypeError, match=f"'{name}' parameter of q_update must be a real number, "
                                                        "not a boolean"):
            q_update(*args)
    with pytest.raises(cf.ParameterTypeError, match="'lam'"):
        qlambda_update(np.zeros((2, 2)), np.zeros((2, 2)), 0, 1, 1.0, 0.5, 1, False, 0.1, False, True)
    for alias in (lambda q: q, lambda q: q.view(), lambda q: q[:, :]):
        Q = np.zeros((2, 2))
        Q[1] = [0.0, 2.0]
        with pytest.raises(cf.ValidationError, match="'E' parameter of qlambda_update .* shares memory with Q"):
            qlambda_update(Q, alias(Q), 0, 1, 1.0, 0.5, 1, False, 0.1, 0.9, True)
        assert Q.tolist() == [[0.0, 0.0], [0.0, 2.0]]
    for value in (np.inf, np.nan):
        for where in ((1, 1), (0, 1)):
            Q = np.zeros((2, 2))
            Q[where] = value
            with pytest.raises(cf.ValidationError, match="'Q' parameter of q_update must hold finite values"):
                q_update(Q, 0, 1, 1.0, 0.5, 1, False, 0.1)
    Q = np.zeros((3, 2))
    Q[2, 0] = np.nan                    # an entry the update does not read: accepted, left alone
    assert q_update(Q, 0, 1, 1.0, 0.5, 1, False, 0.1) == 1.0 and np.isnan(Q[2, 0])
