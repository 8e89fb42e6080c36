"""The foraging world: Gymnasium contract, observations, dynamics, seeding, speed, pictures."""

import math
import time

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from hypothesis import given
from hypothesis import strategies as st

import ctxfilter as cf
from ctxfilter.envs import ForagingEnv, ForagingParams
from ctxfilter.envs import foraging as F

STATIC = ForagingParams.static("v1")   # the geometry tests are written for the 20 x 20 pond of the first reconstruction
DYNAMIC = ForagingParams.dynamic("v1")
CENTRE = (10.0, 10.0)


# ----------------------------------------------------------------------------- helpers
def polar_xy(frog_xy, heading, n_headings, dist, bearing):
    """A point at ``dist`` and signed ``bearing`` (rad, left positive) from a frog."""
    th = 2 * math.pi * heading / n_headings + bearing
    return (frog_xy[0] + dist * math.cos(th), frog_xy[1] + dist * math.sin(th))


def lone_prey_state(p, *, dist, bearing, heading=0, energy=0.5, second=False, ptype=0):
    """One living prey at (dist, bearing); optionally a second one farther away but in range."""
    n = p.n_prey
    xy = np.zeros((n, 2))
    alive = np.zeros(n, bool)
    types = np.repeat(np.arange(p.n_types), [t.count for t in p.prey])
    xy[0] = polar_xy(CENTRE, heading, p.n_headings, dist, bearing)
    alive[0] = True
    types[0] = ptype
    if second:
        xy[1] = polar_xy(CENTRE, heading, p.n_headings, p.perception - 0.2, 2.0)
        alive[1] = True
    return F.make_state(p, frog_xy=CENTRE, heading=heading, energy=energy, prey_xy=xy, prey_types=types,
                        prey_alive=alive)


def reference_observation(p, state):
    """A plain-Python twin of the perception kernel, written from the documentation."""
    L = p.arena
    fx, fy = state.frog[F.F_X], state.frog[F.F_Y]
    th = 2 * math.pi * state.frog[F.F_H] / p.n_headings
    seen, alive_d = [], []
    for k, row in enumerate(state.prey):
        if not row[F.Q_ALIVE]:
            continue
        dx = (row[0] - fx + L / 2) % L - L / 2
        dy = (row[1] - fy + L / 2) % L - L / 2
        d = math.hypot(dx, dy)
        alive_d.append(d)
        if d <= p.perception:
            b = abs(math.atan2(-dx * math.sin(th) + dy * math.cos(th), dx * math.cos(th) + dy * math.sin(th)))
            seen.append((d, k, b))
    e = state.frog[F.F_E]
    elev = 0 if e < p.energy_max / 3 else (1 if e < 2 * p.energy_max / 3 else 2)
    if not seen:
        return F.encode_observation(2, 1, 0, elev, 0), ([], alive_d)
    d, k, b = min(seen)
    dist = 0 if d <= p.near else (1 if d <= p.mid else 2)
    zone = 0 if b <= p.centre_half_angle else 1
    ptype = int(state.prey[k, F.Q_TYPE]) if p.observe_type else 0
    return F.encode_observation(dist, zone, int(len(seen) >= 2), elev, ptype), (seen, alive_d)


def near_boundary(p, info, tol=1e-9):
    seen, alive_d = info
    # a prey just outside the perception radius is not seen, yet rounding may put it inside
    if any(abs(d - p.perception) < tol for d in alive_d):
        return True
    if not seen:
        return False
    ds = sorted(s[0] for s in seen)
    if len(ds) >= 2 and ds[1] - ds[0] < tol:
        return True
    # (a prey on top of the frog, d ~ 0, has no defined bearing)
    return any(min(abs(d - r) for r in (0.0, p.near, p.mid, p.perception)) < tol
               or abs(b - p.centre_half_angle) < tol for d, _, b in seen)


# ----------------------------------------------------------------------------- Gymnasium contract
@pytest.mark.parametrize("world", ["static", "dynamic"])
def test_check_env_passes(world):
    env = gym.make("ctxfilter/Foraging-v0", world=world, render_mode="rgb_array")
    check_env(env.unwrapped)
    check_env(ForagingEnv(world), skip_render_check=True)


def test_spaces():
    assert ForagingEnv("static").observation_space == gym.spaces.Discrete(36)
    assert ForagingEnv("dynamic").observation_space == gym.spaces.Discrete(108)
    assert ForagingEnv().action_space == gym.spaces.Discrete(5)
    assert STATIC.n_observations == 36 and DYNAMIC.n_observations == 108


def test_bad_arguments():
    with pytest.raises(cf.ValidationError, match="'world' parameter of ForagingEnv"):
        ForagingEnv("windy")
    with pytest.raises(cf.ValidationError, match="render_mode"):
        ForagingEnv(render_mode="human")
    env = ForagingEnv()
    with pytest.raises(gym.error.ResetNeeded):
        env.step(0)
    with pytest.raises(cf.ValidationError, match="before reset"):     # one error for both envs (review 11)
        env.step(0)
    with pytest.raises(cf.ParameterTypeError, match="'seed' parameter of ForagingEnv.reset"):
        env.reset(seed=1.5)
    env.reset(seed=0)
    with pytest.raises(cf.ValidationError, match="'action' parameter of ForagingEnv.step must be in"):
        env.step(5)
    with pytest.raises(cf.ParameterTypeError, match="'action' parameter"):
        env.step(1.0)
    with pytest.raises(cf.ValidationError, match="near < mid < perception"):
        ForagingParams.static(mid=0.5)
    with pytest.raises(cf.ValidationError, match="below half the arena"):
        ForagingParams.static(perception=10.0)
    with pytest.raises(cf.ValidationError, match="'behaviour' parameter of PreyType"):
        F.PreyType("x", 1.0, 1, behaviour="teleport")


# ----------------------------------------------------------------------------- observations
@pytest.mark.parametrize("p", [STATIC, DYNAMIC], ids=["static", "dynamic"])
def test_every_symbol_is_reachable(p):
    """Drive the world into each symbol by building states through the functional core."""
    reached = set()
    rng = np.random.default_rng(1)
    for ptype in range(p.n_types if p.observe_type else 1):
        for elev, energy in enumerate((0.1, 0.5, 0.9)):
            for second in (0, 1):
                for dist, d in enumerate((1.0, 2.5, 5.0)):
                    for zone, b in enumerate((0.1, 1.7)):
                        h = int(rng.integers(p.n_headings))
                        sign = rng.choice([-1.0, 1.0])
                        s = lone_prey_state(p, dist=d, bearing=sign * b, heading=h, energy=energy,
                                            second=bool(second), ptype=ptype)
                        obs = F.observe(p, s)
                        assert obs == F.encode_observation(dist, zone, second, elev, ptype)
                        assert F.decode_observation(obs) == (dist, zone, second, elev, ptype)
                        reached.add(obs)
    assert reached == set(range(p.n_observations))


@pytest.mark.parametrize("p", [STATIC, DYNAMIC], ids=["static", "dynamic"])
def test_no_prey_in_range_reads_as_far_off_centre(p):
    n = p.n_prey
    far = np.array([[CENTRE[0] + p.perception + 0.5, CENTRE[1]]] * n)   # every prey just out of range
    for elev, energy in enumerate((0.0, 0.4, 1.0)):
        s = F.make_state(p, frog_xy=CENTRE, heading=0, energy=energy, prey_xy=far,
                         prey_types=np.full(n, p.n_types - 1))
        assert F.observe(p, s) == F.encode_observation(2, 1, 0, elev, 0)
        dead = F.make_state(p, frog_xy=CENTRE, energy=energy, prey_xy=np.full((n, 2), 10.5),
                            prey_alive=np.zeros(n, bool))
        assert F.observe(p, dead) == F.encode_observation(2, 1, 0, elev, 0)


def test_level_boundaries_are_closed():
    p = STATIC
    for d, level in ((p.near, 0), (p.near + 1e-9, 1), (p.mid, 1), (p.mid + 1e-9, 2)):
        s = lone_prey_state(p, dist=d, bearing=0.0)
        assert F.decode_observation(F.observe(p, s)).dist == level
    # exactly at the perception radius (frog at the origin of a dyadic grid) is in range
    xy = np.full((p.n_prey, 2), 15.0)
    xy[0] = (8.0 + p.perception, 8.0)
    s = F.make_state(p, frog_xy=(8.0, 8.0), prey_xy=xy, prey_alive=[True] + [False] * (p.n_prey - 1))
    assert F.decode_observation(F.observe(p, s)) == (2, 0, 0, 1, 0)


@pytest.mark.parametrize("p", [STATIC, DYNAMIC], ids=["static", "dynamic"])
def test_mirrored_states_exact(p):
    """Frog facing east (north): mirroring across y (x) with dyadic offsets is exact."""
    rng = np.random.default_rng(3)
    for heading, axis in ((0, 1), (2, 0), (4, 1), (6, 0)):
        for _ in range(200):
            off = rng.integers(-7 * 64, 7 * 64, size=(p.n_prey, 2)) / 64.0
            xy = np.array(CENTRE) + off
            mirrored = xy.copy()
            mirrored[:, axis] = 2 * CENTRE[axis] - xy[:, axis]
            alive = rng.random(p.n_prey) < 0.7
            e = float(rng.random())
            a = F.make_state(p, frog_xy=CENTRE, heading=heading, energy=e, prey_xy=xy, prey_alive=alive)
            b = F.make_state(p, frog_xy=CENTRE, heading=heading, energy=e, prey_xy=mirrored, prey_alive=alive)
            assert F.observe(p, a) == F.observe(p, b)


@given(fx=st.floats(0, 20, exclude_max=True), fy=st.floats(0, 20, exclude_max=True),
       heading=st.integers(0, 7), energy=st.floats(0, 1),
       polar=st.lists(st.tuples(st.floats(0, 9), st.floats(-math.pi, math.pi)), min_size=6, max_size=6),
       alive=st.lists(st.booleans(), min_size=6, max_size=6), dynamic=st.booleans())
def test_mirrored_states_and_reference_twin(fx, fy, heading, energy, polar, alive, dynamic):
    """Any heading: a prey at signed bearing b and one at -b read the same (away from level edges),
    and the kernel agrees with the plain-Python twin."""
    p = DYNAMIC if dynamic else STATIC
    xy = np.array([polar_xy((fx, fy), heading, p.n_headings, d, b) for d, b in polar])
    mxy = np.array([polar_xy((fx, fy), heading, p.n_headings, d, -b) for d, b in polar])
    a = F.make_state(p, frog_xy=(fx, fy), heading=heading, energy=energy, prey_xy=xy, prey_alive=alive)
    m = F.make_state(p, frog_xy=(fx, fy), heading=heading, energy=energy, prey_xy=mxy, prey_alive=alive)
    ref_a, seen_a = reference_observation(p, a)
    ref_m, seen_m = reference_observation(p, m)
    if not near_boundary(p, seen_a):
        assert F.observe(p, a) == ref_a
    if not (near_boundary(p, seen_a, 1e-7) or near_boundary(p, seen_m, 1e-7)):
        assert F.observe(p, a) == F.observe(p, m)


# ----------------------------------------------------------------------------- dynamics
def test_actions_by_hand():
    p = STATIC
    s = lone_prey_state(p, dist=1.2, bearing=0.1, heading=1, energy=0.5)
    s1, r, term, trunc = F.step(p, s, F.TURN_LEFT)
    assert s1.heading == 2 and s1.energy == pytest.approx(0.5 - p.cost_turn) and r == 0.0
    assert s.heading == 1 and s.energy == 0.5          # pure: the input state is unchanged
    s2, *_ = F.step(p, s1, F.TURN_RIGHT)
    s3, *_ = F.step(p, s2, F.TURN_RIGHT)
    assert (s2.heading, s3.heading) == (1, 0)
    s4, *_ = F.step(p, F.step(p, s3, F.TURN_RIGHT)[0], F.HOP)   # heading 7 = south-east
    assert s4.heading == 7
    np.testing.assert_allclose(s4.position, np.array(CENTRE) + [math.sqrt(0.5), -math.sqrt(0.5)])
    rest, *_ = F.step(p, s, F.REST)
    assert rest.energy == pytest.approx(0.5 - p.cost_rest)
    # a strike at a prey near and in the centre eats it
    ate, r, term, trunc = F.step(p, s, F.STRIKE)
    assert ate.event == "ate" and not ate.prey_alive[0] and term and not trunc   # it was the only prey
    assert r == pytest.approx(1.0 / p.total_value) and ate.eaten_value == 1.0
    assert ate.energy == pytest.approx(0.5 - p.cost_strike + p.energy_per_value)
    # off-centre or out of reach: a miss
    for d, b in ((1.2, 0.6), (-1.2, 0.0), (1.6, 0.0)):
        miss, r, term, _ = F.step(p, lone_prey_state(p, dist=abs(d), bearing=b if d > 0 else math.pi), F.STRIKE)
        assert miss.event == "missed" and miss.prey_alive[0] and r == 0.0 and not term


def test_energy_is_capped_and_starvation_ends_the_trial():
    p = STATIC
    full = lone_prey_state(p, dist=1.0, bearing=0.0, energy=1.0, second=True)
    s, *_ = F.step(p, full, F.STRIKE)
    assert s.energy == p.energy_max
    weak = lone_prey_state(p, dist=4.0, bearing=0.0, energy=0.015)
    s, r, term, trunc = F.step(p, weak, F.HOP)
    assert term and not trunc and s.status == "starved" and s.energy == 0.0
    with pytest.raises(cf.ValidationError, match="running state"):
        F.step(p, s, F.REST)
    # a last meal on the last breath saves the frog
    s, r, term, _ = F.step(p, lone_prey_state(p, dist=1.0, bearing=0.0, energy=0.01, second=True), F.STRIKE)
    assert not term and s.energy == pytest.approx(0.01 - p.cost_strike + p.energy_per_value)


def _types_layout(p):
    return np.repeat(np.arange(p.n_types), [t.count for t in p.prey])


def test_dynamic_prey_behaviours():
    p = DYNAMIC
    beetle, fly, cricket = (p.prey[k] for k in range(3))
    n = p.n_prey
    types = _types_layout(p)
    far = np.array([CENTRE[0] + 8.0, CENTRE[1]])
    # beetle: crawls `speed` when the frog is far, freezes when it is within its radius
    xy = np.tile(far, (n, 1))
    xy[0] = polar_xy(CENTRE, 0, 8, beetle.react_radius + 1.0, 1.0)
    xy[1] = polar_xy(CENTRE, 0, 8, beetle.react_radius - 1.0, -1.0)
    alive = np.zeros(n, bool)
    alive[[0, 1]] = True
    s = F.make_state(p, frog_xy=CENTRE, prey_xy=xy, prey_types=types, prey_alive=alive, rng_seed=5)
    s1, *_ = F.step(p, s, F.REST)
    moved = np.hypot(*(s1.prey_positions - s.prey_positions).T)
    assert moved[0] == pytest.approx(beetle.speed) and moved[1] == 0.0
    # fly: moves `speed` every step whatever the frog does
    alive = np.zeros(n, bool)
    alive[2] = True
    xy = np.tile(far, (n, 1))
    s = F.make_state(p, frog_xy=CENTRE, prey_xy=xy, prey_types=types, prey_alive=alive, rng_seed=6)
    for _ in range(5):
        s1, *_ = F.step(p, s, F.REST)
        assert np.hypot(*(s1.prey_positions[2] - s.prey_positions[2])) == pytest.approx(fly.speed)
        s = s1
    # fly: dodges a good strike with probability react_prob (then jumps `jump`)
    dodged = 0
    trials = 2000
    for seed in range(trials):
        xy = np.tile(far, (n, 1))
        xy[2] = polar_xy(CENTRE, 0, 8, 1.0, 0.0)
        s = F.make_state(p, frog_xy=CENTRE, prey_xy=xy, prey_types=types, prey_alive=[1, 1, 1, 0, 0, 0],
                         rng_seed=seed)
        s1, r, *_ = F.step(p, s, F.STRIKE)
        if s1.event == "dodged":
            dodged += 1
            assert s1.prey_alive[2] and r == 0.0
        else:
            assert s1.event == "ate" and not s1.prey_alive[2] and r == pytest.approx(2.0 / p.total_value)
    assert abs(dodged / trials - fly.react_prob) < 4 * math.sqrt(0.3 * 0.7 / trials)
    # cricket: sits still unless the frog hops to within its radius; then flees `jump` straight-ish away
    fled = 0
    for seed in range(trials):
        xy = np.tile(far, (n, 1))
        xy[4] = (CENTRE[0] + cricket.react_radius + 0.5, CENTRE[1])     # ahead of a frog facing east
        s = F.make_state(p, frog_xy=CENTRE, heading=0, prey_xy=xy, prey_types=types,
                         prey_alive=[0, 0, 0, 0, 1, 0], rng_seed=seed)
        still, *_ = F.step(p, s, F.TURN_LEFT)
        np.testing.assert_array_equal(still.prey_positions[4], s.prey_positions[4])
        s1, *_ = F.step(p, s, F.HOP)                                     # now within the radius
        step_vec = s1.prey_positions[4] - s.prey_positions[4]
        if np.any(step_vec != 0):
            fled += 1
            assert np.hypot(*step_vec) == pytest.approx(cricket.jump)
            assert abs(math.atan2(step_vec[1], step_vec[0])) <= cricket.wander + 1e-12
    assert abs(fled / trials - cricket.react_prob) < 4 * math.sqrt(0.25 / trials)


def test_positions_wrap_on_the_torus():
    p = STATIC
    s = lone_prey_state(p, dist=4.0, bearing=math.pi)
    s = F.make_state(p, frog_xy=(19.6, 0.2), heading=0, prey_xy=s.prey_positions, prey_alive=s.prey_alive)
    s1, *_ = F.step(p, s, F.HOP)
    np.testing.assert_allclose(s1.position, (0.6, 0.2), atol=1e-12)
    # distances are measured the short way round
    xy = np.full((p.n_prey, 2), 10.0)
    xy[0] = (0.5, 0.2)
    s = F.make_state(p, frog_xy=(19.6, 0.2), prey_xy=xy, prey_alive=[True] + [False] * 5)
    assert F.decode_observation(F.observe(p, s))[:2] == (0, 0)


@pytest.mark.parametrize("world", ["static", "dynamic"])
def test_energy_termination_and_performance_invariants(world):
    p = ForagingParams.for_world(world)
    env = ForagingEnv(world)
    rng = np.random.default_rng(0)
    biased = np.array([0.2, 0.2, 0.3, 0.25, 0.05])
    for ep in range(60):
        obs, info = env.reset(seed=ep)
        assert info["energy"] == p.energy_start and info["eaten_value"] == 0.0 and "performance" not in info
        total = 0.0
        while True:
            obs, r, term, trunc, info = env.step(int(rng.choice(5, p=biased)))
            total += r
            assert 0.0 <= info["energy"] <= p.energy_max
            assert env.observation_space.contains(obs)
            assert F.decode_observation(obs).energy == info["energy_level"]
            if term or trunc:
                break
            assert "performance" not in info and info["status"] == "running"
        perf = info["performance"]
        assert 0.0 <= perf <= 1.0
        assert perf == pytest.approx(total) == pytest.approx(F.performance_index(info))
        assert perf == pytest.approx(F.performance_index(info["state"]))
        assert term == (info["status"] in ("starved", "cleared"))
        assert (info["energy"] == 0.0) == (info["status"] == "starved")
        assert (perf == 1.0) == (info["status"] == "cleared")


def test_step_cap_truncates():
    p = ForagingParams.static(max_steps=7)
    env = ForagingEnv(p)
    env.reset(seed=1)
    for _k in range(7):
        obs, r, term, trunc, info = env.step(F.REST)
    assert trunc and not term and info["status"] == "truncated" and info["steps"] == 7
    assert 0.0 <= info["performance"] <= 1.0


def test_performance_helpers():
    assert F.performance_index(3.0, 6.0) == 0.5
    with pytest.raises(cf.ValidationError, match="<= total_value"):
        F.performance_index(7.0, 6.0)
    s = F.summarize_performance([0.0, 1.0, 0.5, 0.5])
    assert s.mean == 0.5 and s.ci_low < 0.5 < s.ci_high and s.n == 4
    # the half-width is t_{0.975, n-1} * sd / sqrt(n)
    assert s.ci_high - s.mean == pytest.approx(3.182446305284263 * np.std([0, 1, .5, .5], ddof=1) / 2)


# ----------------------------------------------------------------------------- seeding and replay
@pytest.mark.parametrize("world", ["static", "dynamic"])
def test_seeded_resets_reproduce(world):
    env_a, env_b = ForagingEnv(world), ForagingEnv(world)
    actions = np.random.default_rng(5).integers(0, 5, 300)
    for seed in (0, 1, 2**31 - 1):
        oa, ia = env_a.reset(seed=seed)
        ob, ib = env_b.reset(seed=seed)
        assert oa == ob
        np.testing.assert_array_equal(ia["state"].prey, ib["state"].prey)
        for a in actions:
            ra = env_a.step(int(a))
            rb = env_b.step(int(a))
            assert ra[:4] == rb[:4]
            np.testing.assert_array_equal(ra[4]["state"].prey, rb[4]["state"].prey)
            if ra[2] or ra[3]:
                break
    s0 = env_a.reset(seed=0)[1]["state"]
    s1 = env_a.reset(seed=1)[1]["state"]
    assert not np.array_equal(s0.prey, s1.prey)


def test_state_in_info_replays_exactly():
    """info['state'] is a complete state: the functional core continues it exactly like the env."""
    env = ForagingEnv("dynamic")
    obs, info = env.reset(seed=11)
    for _ in range(5):
        obs, *_, info = env.step(F.HOP)
    saved = info["state"]
    expected = [env.step(a) for a in (F.TURN_LEFT, F.HOP, F.HOP, F.REST)]
    s = saved
    for a, (o, r, term, trunc, inf) in zip((F.TURN_LEFT, F.HOP, F.HOP, F.REST), expected):
        s, r2, t2, tr2 = F.step("dynamic", s, a)
        assert (F.observe("dynamic", s), r2, t2, tr2) == (o, r, term, trunc)
        np.testing.assert_array_equal(s.prey, inf["state"].prey)
    env2 = ForagingEnv("dynamic")
    env2.set_state(saved)
    assert env2.step(F.TURN_LEFT)[0] == expected[0][0]


@pytest.mark.parametrize("world", ["static", "dynamic"])
def test_batched_rollout_equals_env_loop(world):
    p = ForagingParams.for_world(world)
    table = np.random.default_rng(2).integers(0, 5, p.n_observations)
    table[[o for o in range(p.n_observations) if F.decode_observation(o)[:2] == (0, 0)]] = F.STRIKE
    res = F.rollout_table(table, world, 25, seed=9)
    env = ForagingEnv(world)
    for k, seed in enumerate(res.seeds):
        obs, info = env.reset(seed=int(seed))
        n = 0
        while True:
            obs, r, term, trunc, info = env.step(int(table[obs]))
            n += 1
            if term or trunc:
                break
        assert info["performance"] == res.performance[k]
        assert n == res.length[k] and F.STATUS[res.status[k]] == info["status"]
    q = np.zeros((p.n_observations, 5))
    q[np.arange(p.n_observations), table] = 1.0
    again = F.rollout_greedy(q, world, 25, seed=9)
    np.testing.assert_array_equal(again.performance, res.performance)


# ----------------------------------------------------------------------------- speed
def test_step_and_batched_evaluation_are_fast():
    env = ForagingEnv("dynamic")
    env.reset(seed=0)
    actions = np.random.default_rng(0).integers(0, 5, 20000).tolist()
    env.step(0)
    t0 = time.perf_counter()
    for a in actions:
        *_, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    per_step = (time.perf_counter() - t0) / len(actions)
    assert per_step < 100e-6, f"env.step costs {per_step * 1e6:.1f} us"
    table = np.full(108, F.HOP)
    F.rollout_table(table, "dynamic", 2, seed=0)                       # compile / load the cache
    t0 = time.perf_counter()
    F.rollout_table(table, "dynamic", 2000, seed=0)
    assert time.perf_counter() - t0 < 3.0


# ----------------------------------------------------------------------------- pictures
def test_render_frame():
    env = ForagingEnv(DYNAMIC, render_mode="rgb_array")
    env.reset(seed=4)
    img = env.render()
    assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3
    bar = img.shape[0] - img.shape[1]
    size = img.shape[1]
    st_ = env.state
    th = 2 * math.pi * st_.heading / DYNAMIC.n_headings
    x, y = st_.position - 0.3 * np.array([math.cos(th), math.sin(th)])   # just behind the frog's centre
    col = int((x % DYNAMIC.arena) / DYNAMIC.arena * size)
    row = bar + int((1 - (y % DYNAMIC.arena) / DYNAMIC.arena) * size)
    np.testing.assert_array_equal(img[row, col], (30, 140, 40))            # the frog's body colour
    x, y = st_.position + 0.8 * np.array([math.cos(th), math.sin(th)])   # on its heading line
    col = int((x % DYNAMIC.arena) / DYNAMIC.arena * size)
    row = bar + int((1 - (y % DYNAMIC.arena) / DYNAMIC.arena) * size)
    np.testing.assert_array_equal(img[row, col], (10, 60, 15))
    assert ForagingEnv("static").render() is None


def test_trial_png(tmp_path):
    states = F.record_trial("dynamic", lambda obs: F.HOP if obs % 6 != 0 else F.STRIKE, seed=3)
    assert states[-1].status != "running" and len(states) == states[-1].steps + 1
    path = tmp_path / "trial.png"
    F.save_trial_png(path, "dynamic", states)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    F.save_frame_png(tmp_path / "frame.png", "dynamic", states[0])
    assert (tmp_path / "frame.png").read_bytes()[:4] == b"\x89PNG"
    assert sorted(x.name for x in tmp_path.iterdir()) == ["frame.png", "trial.png"]   # no temp files left


# ----------------------------------------------------------------------------- presets and the oracle
def test_presets():
    assert ForagingParams.static("v1").arena == 20.0 and ForagingParams.dynamic("v1").arena == 20.0
    assert ForagingParams.static() == ForagingParams.static(F.DEFAULT_PRESET)
    assert ForagingParams.for_world("static", "v1") == ForagingParams.static("v1")
    assert ForagingParams.for_world("dynamic") == ForagingParams.dynamic()
    assert ForagingParams.static("v1", arena=17.0).arena == 17.0
    with pytest.raises(cf.ValidationError, match="preset"):
        ForagingParams.static("v2")
    with pytest.raises(cf.ValidationError, match="preset"):
        ForagingParams.for_world(STATIC, "v1")


def twin_oracle(p, state, empty_hops, search_every):
    """The oracle, written from its documentation in plain Python."""
    frog, prey = state.frog, state.prey
    L = p.arena
    th = 2 * math.pi * frog[F.F_H] / p.n_headings
    best = None
    for i in range(prey.shape[0]):
        if not prey[i, F.Q_ALIVE]:
            continue
        dx = (prey[i, F.Q_X] - frog[F.F_X] + L / 2) % L - L / 2
        dy = (prey[i, F.Q_Y] - frog[F.F_Y] + L / 2) % L - L / 2
        d = math.hypot(dx, dy)
        if d <= p.perception and (best is None or d < best[0]):
            best = (d, dx * math.cos(th) + dy * math.sin(th), -dx * math.sin(th) + dy * math.cos(th))
    if best is None:
        return F.TURN_LEFT if search_every and empty_hops >= search_every else F.HOP
    d, ahead, left = best
    if math.atan2(abs(left), ahead) <= p.centre_half_angle:
        return F.STRIKE if d <= p.near else F.HOP
    return F.TURN_RIGHT if left < 0 else F.TURN_LEFT


@pytest.mark.parametrize("world", ["static", "dynamic"])
@pytest.mark.parametrize("search_every", [0, 5])
def test_oracle_rollout_matches_the_twin(world, search_every):
    p = ForagingParams.for_world(world)
    seeds = F.episode_seeds(11, 6)
    got = F.rollout_oracle(world, seeds=seeds, search_every=search_every)
    env = ForagingEnv(world)
    for i, s in enumerate(seeds):
        _, info = env.reset(seed=int(s))
        empty, done = 0, False
        while not done:
            st_ = info["state"]
            a = twin_oracle(p, st_, empty, search_every)
            assert a == F.oracle_action(world, st_, empty, search_every)
            if twin_oracle(p, st_, 0, 0) == F.HOP and all(      # nothing in range?
                    math.hypot((st_.prey[j, 0] - st_.frog[0] + p.arena / 2) % p.arena - p.arena / 2,
                               (st_.prey[j, 1] - st_.frog[1] + p.arena / 2) % p.arena - p.arena / 2) > p.perception
                    for j in range(p.n_prey) if st_.prey[j, F.Q_ALIVE]):
                empty = empty + 1 if a == F.HOP else 0
            else:
                empty = 0
            _, _, term, trunc, info = env.step(a)
            done = term or trunc
        assert info["performance"] == got.performance[i] and info["steps"] == got.length[i]


@pytest.mark.parametrize("preset", ["v1", "calibrated"])
def test_the_searching_oracle_beats_the_straight_hopping_one(preset):
    p = ForagingParams.static(preset)
    seeds = F.episode_seeds(2024, 400)
    search = F.rollout_oracle(p, seeds=seeds, search_every=5).performance
    straight = F.rollout_oracle(p, seeds=seeds, search_every=0).performance
    assert search.mean() > straight.mean() + 0.02
    # it is the search rule: the straight-hopping oracle starves far more often
    assert (F.rollout_oracle(p, seeds=seeds, search_every=0).status == 1).sum() > \
        (F.rollout_oracle(p, seeds=seeds, search_every=5).status == 1).sum()


def test_functional_core_checks_the_state():
    """Review 10 #19: observe/step took any object (raw AttributeError) and a state of the other world."""
    sd = F.initial_state("dynamic", 3)
    ss = F.initial_state("static", 3)
    assert F.observe("static", ss) == F.observe("static", ss._replace(frog=ss.frog.copy()))
    with pytest.raises(cf.ValidationError, match="prey types"):
        F.observe("static", sd)
    with pytest.raises(cf.ValidationError, match="prey types"):
        F.step("static", sd, 2)
    with pytest.raises(cf.ParameterTypeError, match="ForagingState"):
        F.observe("static", None)
    with pytest.raises(cf.ValidationError, match="prey"):
        F.step("static", ss._replace(prey=ss.prey[:3]), 2)


def test_reset_seed_is_checked_by_name():
    """Review 11 #7c: a float seed gave gymnasium's raw error."""
    with pytest.raises(cf.ParameterTypeError, match="'seed'.*ForagingEnv.reset"):
        ForagingEnv().reset(seed=1.5)
    with pytest.raises(cf.ValidationError, match="'seed'"):
        ForagingEnv().reset(seed=-1)
    assert ForagingEnv().reset(seed=np.int64(3))[0] == ForagingEnv().reset(seed=3)[0]
