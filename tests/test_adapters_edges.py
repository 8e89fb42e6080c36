"""Issue 13, adapters: every state space is one Stable-Baselines3 takes (checked without
installing SB3), the composite state works with the tabular learners, and a bank that
does not fit the env is refused at construction."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env

import ctxfilter as cf
from ctxfilter.rl import ContextWrapper, OptionsWrapper, QLearning, run_options

WRAPPED = pytest.mark.filterwarnings("ignore:.*is different from the unwrapped version:UserWarning")

# the observation spaces SB3's preprocessing handles (stable_baselines3/common/preprocessing.py):
# Box, Discrete, MultiDiscrete, MultiBinary, and a Dict of those (nested Dicts and Tuples refused)
SB3_LEAVES = (spaces.Box, spaces.Discrete, spaces.MultiDiscrete, spaces.MultiBinary)


def sb3_supported(space) -> bool:
    if isinstance(space, spaces.Dict):
        return all(isinstance(s, SB3_LEAVES) for s in space.spaces.values())
    return isinstance(space, SB3_LEAVES)


def test_sb3_kind_checker_refuses_what_sb3_refuses():
    assert not sb3_supported(spaces.Tuple((spaces.Discrete(3), spaces.Discrete(4))))
    assert not sb3_supported(spaces.Dict({"a": spaces.Dict({"b": spaces.Discrete(2)})}))
    assert sb3_supported(spaces.Dict({"a": spaces.Discrete(2), "b": spaces.MultiBinary(3)}))


class Line(gym.Env):
    """Positions 0..5; action 0 left, 1 right; reward 1 and the end at 5."""

    observation_space = spaces.Discrete(6)
    action_space = spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.pos = int(self.np_random.integers(0, 4))
        self.t = 0
        return self.pos, {}

    def step(self, action):
        self.pos = max(0, min(5, self.pos + (1 if action == 1 else -1)))
        self.t += 1
        done = self.pos == 5
        return self.pos, float(done), done, self.t >= 60, {"performance": float(done)}


class Plane(gym.Env):
    """A point in the unit square drifting right: Box observations."""

    observation_space = spaces.Box(-2.0, 2.0, shape=(2,), dtype=np.float64)
    action_space = spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.y = self.np_random.uniform(-0.5, 0.5, size=2)
        self.t = 0
        return self.y.copy(), {}

    def step(self, action):
        self.y = 0.9 * self.y + self.np_random.uniform(-0.05, 0.05, size=2)
        self.t += 1
        return self.y.copy(), 0.0, False, self.t >= 20, {"performance": 0.0}


def left(obs):
    return 0


def right(obs):
    return 1


@pytest.fixture(scope="module")
def line_bank():
    trials = cf.sample_behavior(Line, {0: left, 1: right}, 6, seed=0, max_steps=30, progress=False)
    return cf.fit_bank(trials, merge=True, n_symbols=6)


@pytest.fixture(scope="module")
def plane_bank():
    model = cf.LinearPhaseModel(0.9 * np.eye(2), np.zeros(2), cf.UniformNoise([0.05, 0.05]),
                                cf.Box([-2.0, -2.0], [2.0, 2.0]))
    return cf.ModelBank([model, model.with_policy(1)])


def _all_adapters(env_cls, bank):
    yield ContextWrapper(env_cls(), bank, 0)
    yield ContextWrapper(env_cls(), bank, 0, include_observation=False)
    for state in ("context", "observation+context", "observation"):
        yield OptionsWrapper(env_cls(), [left, right], bank, state=state, max_option_steps=10)


@WRAPPED
@pytest.mark.parametrize("which", ["line", "plane"])
def test_every_adapter_state_space_is_one_sb3_takes(which, line_bank, plane_bank):
    env_cls, bank = (Line, line_bank) if which == "line" else (Plane, plane_bank)
    for env in _all_adapters(env_cls, bank):
        assert sb3_supported(env.observation_space), (type(env).__name__, env.observation_space)
        check_env(env, skip_render_check=True)
        state, _ = env.reset(seed=1)
        assert env.observation_space.contains(state)


def test_composite_state_is_multidiscrete_and_learnable(line_bank, tmp_path):
    env = OptionsWrapper(Line(), [left, right], line_bank, state="observation+context")
    assert env.observation_space == spaces.MultiDiscrete([6, 4096])
    state, info = env.reset(seed=3)
    assert state.dtype == np.int64 and state.tolist() == [int(env._obs), info["context_id"]]
    # the tabular learner sees the pair (observation, context id): the same rows as a tuple state would give
    learner = QLearning(None, 2, alpha=0.5, gamma=0.9, epsilon=0.3, seed=0)
    perf = run_options(env, learner, range(30), learn=True)
    assert perf.shape == (30,)
    assert all(isinstance(s, tuple) and len(s) == 2 and all(type(x) is int for x in s) for s in learner.states)
    greedy = learner.freeze(default=0)
    s, _ = env.reset(seed=5)
    assert greedy(s) == greedy(tuple(s.tolist()))
    greedy.save(tmp_path / "policy.npz")                     # tuple labels survive a save / load
    back = type(greedy).load(tmp_path / "policy.npz")
    assert back.states == greedy.states and back(s) == greedy(s)
    assert learner.q_values(s).tolist() == learner.q_values(tuple(s.tolist())).tolist()


def test_composite_state_same_learning_as_tuple_states(line_bank):
    """The container changed (Tuple -> MultiDiscrete array); the learner's results did not:
    learning on the tuple of the new state gives the same Q-table bit for bit."""
    class AsTuple(gym.Wrapper):
        def reset(self, **kw):
            s, info = self.env.reset(**kw)
            return tuple(int(x) for x in s), info

        def step(self, a):
            s, r, te, tr, info = self.env.step(a)
            return tuple(int(x) for x in s), r, te, tr, info

    def learn(env):
        learner = QLearning(None, 2, alpha=0.3, gamma=0.9, epsilon=0.2, seed=4)
        perf = run_options(env, learner, range(40), learn=True)
        return perf, learner.states, learner.q_table

    a = learn(OptionsWrapper(Line(), [left, right], line_bank, state="observation+context"))
    b = learn(AsTuple(OptionsWrapper(Line(), [left, right], line_bank, state="observation+context")))
    assert np.array_equal(a[0], b[0]) and a[1] == b[1] and np.array_equal(a[2], b[2])


def test_multidiscrete_and_dict_envs():
    class Grid(Line):
        observation_space = spaces.MultiDiscrete([3, 4])

    inner = spaces.MultiDiscrete([3, 4])
    from ctxfilter.rl.adapters import _joint_space
    space, join = _joint_space(inner, spaces.Discrete(10))
    assert space == spaces.MultiDiscrete([3, 4, 10]) and join(np.array([2, 1]), 7).tolist() == [2, 1, 7]
    d = spaces.Dict({"pos": spaces.Box(0, 1, (2,)), "flag": spaces.MultiBinary(1)})
    space, join = _joint_space(d, spaces.Discrete(10))
    assert sb3_supported(space) and set(space.spaces) == {"pos", "flag", "context_id"}
    space, join = _joint_space(spaces.Box(0, 1, (3,)), spaces.Discrete(10))
    assert sb3_supported(space) and set(space.spaces) == {"observation", "context_id"}
    with pytest.raises(cf.ValidationError, match="already has a 'context_id'"):
        _joint_space(spaces.Dict({"context_id": spaces.Discrete(2)}), spaces.Discrete(10))


# ----------------------------------------------------------------------------- construction checks
class Wide(Line):
    observation_space = spaces.Discrete(40)


def test_symbol_bank_of_another_env_refused_at_construction(line_bank):
    for make in (lambda: ContextWrapper(Wide(), line_bank, 0),
                 lambda: OptionsWrapper(Wide(), [left, right], line_bank)):
        with pytest.raises(cf.ValidationError,
                           match=r"observations 0\.\.39 .*outside the bank's alphabet of 6 symbols"):
            make()
    with pytest.raises(cf.ValidationError, match="must have a Discrete observation space for a symbol bank"):
        ContextWrapper(Plane(), line_bank, 0)


def test_phase_bank_of_another_dimension_refused(plane_bank, line_bank):
    class Cube(Plane):
        observation_space = spaces.Box(-2.0, 2.0, shape=(3,), dtype=np.float64)

    with pytest.raises(cf.ValidationError, match=r"must have a Box observation space of shape \(2,\).*got Box"):
        OptionsWrapper(Cube(), [left, right], plane_bank)
    with pytest.raises(cf.ValidationError, match=r"must have a Box observation space of shape \(2,\)"):
        ContextWrapper(Line(), plane_bank, 0)
    # a phase map that gives points of the wrong dimension is named, with the observation it was given
    with pytest.raises(cf.ValidationError, match=r"'phase' map of policy 0 in ContextWrapper turns the env's "
                                                 r"observation .* into .*shape \(2,\)"):
        ContextWrapper(Cube(), plane_bank, 0, phase=lambda o: o[:1])
    ContextWrapper(Cube(), plane_bank, 0, phase=lambda o: o[:2])           # fits
    # symbols through a phase: every Discrete value is tried
    with pytest.raises(cf.ValidationError, match=r"'phase' map of policy 1 .* observation 5 into 12"):
        OptionsWrapper(Line(), [left, right], line_bank, phase={0: lambda o: o, 1: lambda o: o + 7 if o == 5 else o})


def test_mismatch_found_at_step_names_the_phase(plane_bank):
    class Sometimes(Plane):
        def step(self, action):
            out = super().step(action)
            return (np.append(out[0], 1.0) if self.t == 3 else out[0]),  *out[1:]

    env = ContextWrapper(Sometimes(), plane_bank, 0, phase=lambda o: o)
    env.reset(seed=0)
    env.step(0)
    env.step(0)
    with pytest.raises(cf.ValidationError, match=r"ContextWrapper.step: the env's observation .* mapped by the phase "
                                                 r"of policy 0, .* does not fit the bank"):
        env.step(0)


def test_run_options_records_the_decision_states(line_bank):
    env = OptionsWrapper(Line(), [left, right], line_bank, choice="tick", state="observation")
    learner = QLearning(None, 2, alpha=0.5, gamma=0.9, epsilon=0.3, seed=1)
    run_options(env, learner, range(5), learn=True)
    actions, durations, states = [], [], []
    run_options(env, learner, range(3), learn=False, actions=actions, durations=durations, states=states)
    assert [len(s) for s in states] == [len(a) for a in actions] == [len(d) for d in durations]
    # choice at every tick from the observed position: each state is the position before the decision
    for seed, ep, acts in zip(range(3), states, actions):
        pos, _ = Line().reset(seed=seed)
        for s, a in zip(ep, acts):
            assert s == pos
            pos = max(0, min(5, pos + (1 if a == 1 else -1)))
