"""Gymnasium adapters: the context wrapper and the options wrapper's SMDP bookkeeping."""

import numpy as np
import pytest
import gymnasium as gym
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env

import ctxfilter as cf
from ctxfilter.rl import ContextWrapper, OptionsWrapper

# check_env on a wrapper warns that it is not the raw env; checking the wrapper is the point here
WRAPPED = pytest.mark.filterwarnings("ignore:.*is different from the unwrapped version:UserWarning")


class Line(gym.Env):
    """Positions 0..5; action 0 left, 1 right; reward 1 on reaching 5 (terminal); cap 200 steps."""

    observation_space = spaces.Discrete(6)
    action_space = spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.pos = int(self.np_random.integers(0, 4)) if not options else int(options["start"])
        self.t = 0
        return self.pos, {}

    def step(self, action):
        self.pos = max(0, min(5, self.pos + (1 if action == 1 else -1)))
        self.t += 1
        done = self.pos == 5
        return self.pos, float(done), done, self.t >= 200, {}


def left(obs):
    return 0


def right(obs):
    return 1


class RightUntil3:
    def __call__(self, obs):
        return 1

    def terminated(self, obs):
        return obs >= 3


@pytest.fixture(scope="module")
def bank():
    trials = cf.sample_behavior(Line, {0: left, 1: right}, 6, seed=0, max_steps=30, progress=False)
    return cf.fit_bank(trials, merge=True, n_symbols=6)


@WRAPPED
def test_context_wrapper(bank):
    env = ContextWrapper(Line(), bank, policy=1)
    check_env(env, skip_render_check=True)
    o, info = env.reset(seed=3)
    assert info["context_set"] == env.tracker.filter.context and info["policy"] == 1
    assert env.tracker.registry[o["context_id"]] == (1, info["context_set"])
    assert set(np.flatnonzero(o["context_set"])) == set(info["context_set"])   # the set is observed too
    o2, r, term, trunc, info = env.step(1)
    assert o2["observation"] == o["observation"] + 1
    env.set_policy(0)
    assert env.tracker.filter.policy == 0
    only = ContextWrapper(Line(), bank, policy=0, include_observation=False)
    c, _ = only.reset(seed=1)
    assert set(c) == {"context_id", "context_set"} and only.observation_space.contains(c)


@WRAPPED
@pytest.mark.parametrize("choice", ["tick", "context", "termination"])
@pytest.mark.parametrize("state", ["context", "observation+context", "observation"])
def test_options_wrapper_passes_check_env(bank, choice, state):
    env = OptionsWrapper(Line(), [left, right], bank, choice=choice, state=state, gamma=0.9, max_option_steps=20)
    check_env(env, skip_render_check=True)


def test_smdp_bookkeeping(bank):
    gamma = 0.5
    env = OptionsWrapper(Line(), [left, RightUntil3()], bank, choice="termination", state="observation",
                         gamma=gamma)
    obs, _ = env.reset(seed=0, options={"start": 0})
    # run right until position >= 3: three primitive steps
    obs, R, term, trunc, info = env.step(1)
    assert obs == 3 and info["duration"] == 3
    assert info["discount"] == gamma ** 3 and R == 0.0
    # again: one step from 3 reaches 4 (>= 3 at once), then 5 with reward 1
    obs, R, term, trunc, info = env.step(1)
    assert info["duration"] == 1 and obs == 4 and R == 0.0
    obs, R, term, trunc, info = env.step(1)
    assert term and R == 1.0 and info["duration"] == 1
    # the reward of the last primitive step of a longer option is discounted by γ^(τ-1)
    env2 = OptionsWrapper(Line(), [left, right], bank, choice="termination", state="observation", gamma=gamma)
    obs, _ = env2.reset(seed=0, options={"start": 1})
    obs, R, term, trunc, info = env2.step(1)          # right never terminates: runs to the goal
    assert term and info["duration"] == 4 and R == gamma ** 3


def test_switching_resets_the_filter(bank):
    env = OptionsWrapper(Line(), [left, right], bank, choice="tick", state="context", gamma=0.9)
    start, _ = OptionsWrapper(Line(), [left, right], bank, state="observation").reset(seed=2)
    env.reset(seed=2)
    calls = []
    original = env.tracker.reset
    env.tracker.reset = lambda policy, obs: calls.append((policy, obs)) or original(policy, obs)
    env.step(1)
    assert calls == [(1, start)]                  # the first choice resets at the current observation
    f = env.tracker.filter
    assert f.policy == 1
    before = f.context
    env.step(1)                                   # same controller: no reset, the set can only shrink
    assert f.context <= before and len(calls) == 1
    here = env.unwrapped.pos
    env.step(0)                                   # switch: reset to controller 0's models, here
    assert f.policy == 0 and calls[-1] == (0, here)
    assert all(bank.models[k].policy == 0 for k in f.context)


def test_context_choice_points_are_context_changes(bank):
    env = OptionsWrapper(Line(), [left, right], bank, choice="context", state="context", gamma=1.0,
                         max_option_steps=100)
    env.reset(seed=4)
    for _ in range(5):
        _, _, term, trunc, info = env.step(1)
        assert info["context_changed"] or term or trunc or info["duration"] == 100
        if term or trunc:
            break


def test_bad_arguments(bank):
    with pytest.raises(cf.ValidationError, match="'choice'"):
        OptionsWrapper(Line(), [left, right], bank, choice="sometimes")
    with pytest.raises(cf.ValidationError, match="'state'"):
        OptionsWrapper(Line(), [left, right], bank, state="everything")
    with pytest.raises(cf.ValidationError, match="policies"):
        OptionsWrapper(Line(), [left, right, left], bank)
    with pytest.raises(cf.ParameterTypeError, match="'bank'"):
        OptionsWrapper(Line(), [left, right], [1, 2])
    for wrapper, args in ((OptionsWrapper, ([left, right], bank)), (ContextWrapper, (bank, 0))):   # review 11 #10f
        with pytest.raises(cf.ParameterTypeError, match=f"'env' parameter of {wrapper.__name__} must be a "
                                                        r"gymnasium.Env .*; got 'env' \(str\)"):
            wrapper("env", *args)
    with pytest.raises(cf.ValidationError, match="'gamma'"):
        OptionsWrapper(Line(), [left, right], bank, gamma=None)
    with pytest.raises(cf.ValidationError, match="'max_option_steps'"):
        OptionsWrapper(Line(), [left, right], bank, max_option_steps=-3)
    env = OptionsWrapper(Line(), [left, right], bank)
    env.reset(seed=0)
    with pytest.raises(cf.ValidationError, match="controller index"):
        env.step(7)


# ----------------------------------------------------------------------------- dwell-aware banks
@pytest.fixture(scope="module")
def dwell_bank():
    trials = cf.sample_behavior(Line, {0: left, 1: right}, 6, seed=0, max_steps=30, progress=False)
    return trials, cf.fit_bank(trials, merge=False, n_symbols=6, dwell=3)


def test_context_wrapper_feeds_dwell_encoded_symbols(dwell_bank):
    from ctxfilter.dwell import dwell_encode

    _, bank = dwell_bank
    env = ContextWrapper(Line(), bank, policy=0, dwell=3)
    out, info = env.reset(seed=3)
    obs, sets = [out["observation"]], [info["context_set"]]
    for _ in range(12):            # left: runs of 0 at the wall, so dwell buckets grow
        out, _, term, trunc, info = env.step(0)
        obs.append(out["observation"])
        sets.append(info["context_set"])
        if term or trunc:
            break
    res = cf.filter_batch(bank, [dwell_encode(np.array(obs), 3)], [0], on_empty="reset")[0]
    assert [res.context_sets[int(i)] for i in res.context_ids] == sets


def test_options_wrapper_keeps_the_dwell_across_a_switch(dwell_bank):
    _, bank = dwell_bank
    env = OptionsWrapper(Line(), [left, right], bank, choice="tick", state="observation", dwell=3)
    env.reset(options={"start": 0})
    enc = env.tracker.encoder
    env.step(0)                       # at the wall: 0 -> 0, dwell 2
    assert (enc.symbol, enc.dwell) == (0, 2)
    env.step(1)                       # switch to "right": the tracker resets at 0 with dwell 2, then steps to 1
    assert (enc.symbol, enc.dwell) == (1, 1)
    assert env.tracker.filter.policy == 1


def test_dwell_option_is_checked(dwell_bank, bank):
    _, dbank = dwell_bank
    with pytest.raises(cf.ValidationError, match="dwell"):
        ContextWrapper(Line(), dbank, policy=0, dwell=2)         # 18 symbols are not 6 x 2
    with pytest.raises(cf.ValidationError, match="dwell"):
        ContextWrapper(Line(), bank, policy=0, dwell=3)          # a first-order bank
    with pytest.raises(cf.ParameterTypeError, match="dwell"):
        OptionsWrapper(Line(), [left, right], dbank, dwell="3")
