"""Diagnostics of the foraging reproduction: the hidden feature, the context information, the ceiling."""

import functools

import numpy as np
import pytest

import ctxfilter as cf
from ctxfilter.experiments import diagnostics as D
from ctxfilter.envs import ForagingEnv, ForagingParams
from ctxfilter.envs import foraging as F
from ctxfilter.envs.foraging import episode_seeds

from test_foraging_env import CENTRE, lone_prey_state

STATIC = ForagingParams.static()


@pytest.mark.parametrize("heading", range(STATIC.n_headings))
def test_hidden_feature_reads_what_the_observation_hides(heading):
    env = ForagingEnv("static")
    empty = F.make_state(STATIC, frog_xy=CENTRE, heading=heading, prey_xy=np.full((STATIC.n_prey, 2), 0.0),
                         prey_alive=[False] * STATIC.n_prey)
    ahead = lone_prey_state(STATIC, dist=3.0, bearing=0.1, heading=heading)
    left = lone_prey_state(STATIC, dist=3.0, bearing=1.2, heading=heading)
    right = lone_prey_state(STATIC, dist=3.0, bearing=-1.2, heading=heading)
    far_left = lone_prey_state(STATIC, dist=5.5, bearing=2.0, heading=heading)
    assert [D.hidden_feature(env, s) for s in (empty, ahead, left, right, far_left)] == [0, 1, 2, 3, 2]
    # mirror images look the same to the frog and differ only in the hidden feature
    env.set_state(left)
    o_left = env.observe()
    env.set_state(right)
    assert env.observe() == o_left
    # "nothing in range" and "far prey to the side" alias in the observation, not in the feature
    env.set_state(empty)
    o_empty = env.observe()
    env.set_state(far_left)
    assert env.observe() == o_empty


def test_hidden_feature_defaults_to_the_current_state():
    env = ForagingEnv("dynamic")
    env.reset(seed=4)
    assert D.hidden_feature(env) == D.hidden_feature(env, env.state)


@pytest.fixture(scope="module")
def small_setup():
    from ctxfilter.fitting import fit_bank
    from ctxfilter.rl.foraging import foraging_component_policies
    from ctxfilter import sample_behavior

    comps = foraging_component_policies(seed=1, n_episodes=3000, progress=False, names=("P1", "P2"))
    ctrls = [comps[n].policy for n in ("P1", "P2")]
    trials = sample_behavior(functools.partial(ForagingEnv, "static"), dict(enumerate(ctrls)), 4, seed=3,
                             progress=False)
    return ctrls, fit_bank(trials, merge=False, n_symbols=36)


def test_context_information_is_a_held_out_comparison(small_setup):
    ctrls, bank = small_setup
    r = D.context_information("static", ctrls[0], bank, 0, episode_seeds(5, 30))
    assert set(r) >= {"H_h", "H_h_given_obs", "H_h_given_obs_context", "info_bits", "steps_train", "steps_test",
                      "info_bits_previous_obs", "info_bits_last_three_obs",
                      "contexts"}
    assert 0.0 < r["H_h_given_obs"] < r["H_h"] <= 2.0 + 1e-9      # the observation tells a lot, not all
    assert r["info_bits"] == pytest.approx(r["H_h_given_obs"] - r["H_h_given_obs_context"])
    assert r["steps_train"] > 0 and r["steps_test"] > 0 and r["contexts"] >= 1
    again = D.context_information("static", ctrls[0], bank, 0, episode_seeds(5, 30))
    assert again == r
    with pytest.raises(cf.ValidationError, match="seeds"):
        D.context_information("static", ctrls[0], bank, 0, [1])
    with pytest.raises(cf.ValidationError, match="world"):
        D.context_information("pond", ctrls[0], bank, 0, [1, 2])


def test_selector_ceiling_runs_and_is_reproducible(small_setup):
    ctrls, bank = small_setup
    seeds = episode_seeds(7, 8)
    a = D.selector_ceiling("static", ctrls, bank, n_learning=30, test_seeds=seeds, seed=2)
    b = D.selector_ceiling("static", ctrls, bank, n_learning=30, test_seeds=seeds, seed=2)
    assert a.shape == (8,) and np.all((a >= 0) & (a <= 1))
    np.testing.assert_array_equal(a, b)
    c = D.selector_ceiling("static", ctrls, bank, n_learning=30, test_seeds=seeds, seed=2, extra="previous")
    assert c.shape == (8,)
    with pytest.raises(cf.ValidationError, match="extra"):
        D.selector_ceiling("static", ctrls, bank, n_learning=1, test_seeds=seeds, extra="future")
    # a constant schedule is documented ("float or (start, end)"): it used to fail with a TypeError
    const = D.selector_ceiling("static", ctrls, bank, n_learning=30, test_seeds=seeds, seed=2,
                               alpha=0.1, epsilon=0.2)
    pair = D.selector_ceiling("static", ctrls, bank, n_learning=30, test_seeds=seeds, seed=2,
                              alpha=(0.1, 0.1), epsilon=(0.2, 0.2))
    np.testing.assert_array_equal(const, pair)
    with pytest.raises(cf.CtxfilterError, match="alpha"):
        D.selector_ceiling("static", ctrls, bank, n_learning=1, test_seeds=seeds, alpha="fast")


def test_cross_entropy_credits_only_held_out_information():
    def uniform(k):
        return np.full(2, 0.5)
    # h equals the key: perfectly predictable from the key, 1 bit without it
    pairs = [(k % 2, k % 2) for k in range(200)]
    with_key = D._cross_entropy(D._fit(pairs, 2, uniform, 1.0), pairs)
    without = D._cross_entropy(D._fit([(0, h) for _, h in pairs], 2, uniform, 1.0), [(0, h) for _, h in pairs])
    assert without == pytest.approx(1.0, abs=1e-3)
    assert with_key < 0.02
    # keys never seen in training fall back to the coarser estimate: no information, and no penalty
    rng = np.random.default_rng(0)
    noise_train = [(int(k), int(rng.integers(2))) for k in rng.integers(0, 1000, 400)]
    noise_test = [(int(k), int(rng.integers(2))) for k in rng.integers(1000, 2000, 400)]
    assert D._cross_entropy(D._fit(noise_train, 2, uniform, 1.0), noise_test) == pytest.approx(1.0)
    # seen keys with random labels cost a little on held-out data (information cannot be faked)
    noise_test2 = [(k, int(rng.integers(2))) for k, _ in noise_train]
    assert D._cross_entropy(D._fit(noise_train, 2, uniform, 1.0), noise_test2) > 1.0


# ----------------------------------------------------------------------------- go / no-go diagnostics
def test_filter_statistics_on_constructed_cases():
    """Known answers: a repeating symbol, and a context that carries memory on one step of three."""
    one = cf.fit_bank([cf.Trial(np.array([0, 0, 0, 1]), policy=0)], merge=False, n_symbols=2)
    r = D.filter_statistics(one, 0, [[0, 0, 0, 0, 0]])
    # first order: 0 -> 0 was seen, the single model explains any run of 0s; its context is the restart set of 0
    assert r == {"restarts_per_trial": 0.0, "empty_context_share": 0.0, "symbol_function_share": 1.0,
                 "mean_trial_steps": 5.0, "steps": 5}
    dw = cf.fit_bank([cf.Trial(np.array([0, 0, 0, 1]), policy=0)], merge=False, n_symbols=2, dwell=4)
    r = D.filter_statistics(dw, 0, [[0, 0, 0, 0, 0]], dwell=4)
    # dwell: the trial held 0 for 3 steps only; the 4th and 5th 0 are (0, >=4), in no model: ruled out, restarted
    # into an empty context twice (steps 3 and 4)
    assert r["restarts_per_trial"] == 2.0 and r["empty_context_share"] == pytest.approx(2 / 5)
    two = cf.fit_bank([cf.Trial(np.array([0, 0, 1]), policy=0), cf.Trial(np.array([0, 1]), policy=0)], merge=False,
                      n_symbols=2)
    r = D.filter_statistics(two, 0, [[0, 0, 1]])
    # t0: both models = restart set of 0; t1: 0 -> 0 rules out the second, {m1} != {m1, m2}; t2: {m1} != restart set of 1
    assert r["symbol_function_share"] == pytest.approx(1 / 3) and r["restarts_per_trial"] == 0.0
    with pytest.raises(cf.ValidationError, match="sequences"):
        D.filter_statistics(two, 0, [])


def test_component_disagreement_merges_mirror_images():
    rng = np.random.default_rng(0)
    table = rng.integers(0, 5, size=36)
    table[5] = 2                      # "nothing in range": hop, so trials move
    mirror = np.where(table == 0, 1, np.where(table == 1, 0, table))
    left = lambda o: int(table[o])           # noqa: E731
    right = lambda o: int(mirror[o])         # noqa: E731
    seeds = episode_seeds(3, 10)
    r = D.component_disagreement("static", [left, right], seeds)
    assert r["mirror_merged"] == 0.0 and r["observations_differing_mirror_merged"] == 0
    assert r["observations_differing_raw"] == int(np.isin(table, (0, 1)).sum())
    # raw: the visited steps whose observation the table maps to a turn, counted by a plain loop
    env = ForagingEnv("static")
    turns = total = 0
    for ctrl in (left, right):
        for s in seeds:
            o, _ = env.reset(seed=int(s))
            done = False
            while not done:
                total += 1
                turns += table[o] in (0, 1)
                o, _, term, trunc, _ = env.step(ctrl(o))
                done = term or trunc
    assert r["raw"] == pytest.approx(turns / total) and r["steps"] == total
    assert D.component_disagreement("static", [left, left], seeds)["raw"] == 0.0
    with pytest.raises(cf.ValidationError, match="two callables"):
        D.component_disagreement("static", [left], seeds)


def test_context_information_reports_the_dwell_baseline_and_filter_statistics(small_setup):
    ctrls, bank = small_setup
    seeds = episode_seeds(5, 20)
    r = D.context_information("static", ctrls[0], bank, 0, seeds)
    assert r["info_bits_dwell"] == pytest.approx(r["H_h_given_obs"] - r["H_h_given_obs_dwell"])
    for k in ("restarts_per_trial", "empty_context_share", "symbol_function_share"):
        assert r[k] >= 0.0
    assert 0.0 <= r["symbol_function_share"] <= 1.0 and 0.0 <= r["empty_context_share"] <= 1.0
    # the same statistics come from the offline filter on the recorded symbols
    env = ForagingEnv("static")
    seqs = []
    for s in seeds:
        o, _ = env.reset(seed=int(s))
        seq, done = [o], False
        while not done:
            o, _, term, trunc, _ = env.step(ctrls[0](o))
            done = term or trunc
            if not done:
                seq.append(o)
        seqs.append(seq)
    want = D.filter_statistics(bank, 0, seqs)
    assert {k: r[k] for k in want} == want
