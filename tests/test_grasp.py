"""The grasp world (§4.3): geometry, the friction quality against linear programming, the env, the reproduction."""

import json
import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import ctxfilter as cf
from ctxfilter.envs import GraspEnv, GraspParams
from ctxfilter.envs import grasp as G


def lp_min_friction(points, normals, size=1.0, mu_max=1.0, tol=1e-4):
    """Reference twin: the same bisection with every feasibility question answered by HiGHS."""
    A, b, k = G._equilibrium_system(points, normals, size)
    return G._least_mu(G._lp_feasibility(A, b, k), mu_max, tol)


def contacts(env, fingers):
    return env.points[list(fingers)].copy(), env.normals[list(fingers)].copy()


# ----------------------------------------------------------------------------- geometry

def test_grasp_error_of_known_grasps():
    R = 4 / np.pi
    assert G.grasp_error([[R, 0], [-R, 0]], [[1, 0], [-1, 0]]) == 0.0              # antipodal on the disc
    assert G.grasp_error([[1, 0.3], [0.2, 1]], [[1, 0], [0, 1]]) == pytest.approx(0.5 + (0.3 - 0.2) ** 2 / 4)
    assert G.grasp_error([[1, 0.5], [1, -0.5]], [[1, 0], [1, 0]]) == pytest.approx(1.0)   # same face
    # three normals 120 degrees apart on the disc: no net force, no moment
    a = np.pi / 2 + 2 * np.pi * np.arange(3) / 3
    n = np.column_stack([np.cos(a), np.sin(a)])
    assert G.grasp_error(R * n, n) == pytest.approx(0.0, abs=1e-15)


@given(seed=st.integers(0, 2 ** 32 - 1), angle=st.floats(0, 2 * np.pi))
def test_grasp_error_is_invariant_under_rotation(seed, angle):
    rng = np.random.default_rng(seed)
    k = int(rng.integers(2, 4))
    P = rng.uniform(-1.5, 1.5, size=(k, 2))
    phi = rng.uniform(0, 2 * np.pi, size=k)
    N = np.column_stack([np.cos(phi), np.sin(phi)])
    c, s = np.cos(angle), np.sin(angle)
    rot = np.array([[c, -s], [s, c]])
    assert G.grasp_error(P @ rot.T, N @ rot.T) == pytest.approx(G.grasp_error(P, N), abs=1e-12)


def test_fingers_sit_on_the_surface_with_unit_normals():
    env = GraspEnv()
    for obj in G.OBJECTS:
        env.reset(seed=1, options={"object": obj})
        for _ in range(5):
            env.step(1)
        shape = env._surface.shape
        for f, p, n in zip(env.fingers, env.points, env.normals):
            assert shape.point_query(tuple(p)).distance == pytest.approx(0.0, abs=1e-9)
            assert np.linalg.norm(n) == pytest.approx(1.0, abs=1e-12)
            np.testing.assert_allclose(f, p + env.params.standoff * env.params.size * n, atol=1e-12)


# ----------------------------------------------------------------------------- friction

def test_min_friction_of_known_grasps():
    R = 4 / np.pi
    assert G.min_friction([[R, 0], [-R, 0]], [[1, 0], [-1, 0]]) == 0.0
    # contacts on adjacent faces of the square, 45 degrees off both normals: mu = 1
    assert G.min_friction([[1, 0.5], [0.5, 1]], [[1, 0], [0, 1]], mu_max=2.0) == pytest.approx(1.0, abs=2e-4)
    assert G.min_friction([[1, 0.5], [0.5, 1]], [[1, 0], [0, 1]], mu_max=0.9) == math.inf
    # both on one face: no friction can hold it
    assert G.min_friction([[1, 0.5], [1, -0.5]], [[1, 0], [1, 0]], mu_max=10.0) == math.inf


@given(seed=st.integers(0, 2 ** 32 - 1), obj=st.sampled_from(G.OBJECTS), probes=st.integers(0, 12),
       ctrl=st.sampled_from([0, 1]), mu_max=st.sampled_from([0.5, 1.0, 2.0]))
def test_min_friction_matches_linear_programming(seed, obj, probes, ctrl, mu_max):
    env = GraspEnv()
    env.reset(seed=seed, options={"object": obj})
    for _ in range(probes):
        _, _, te, tr, _ = env.step(ctrl)
        if te or tr:
            break
    for S in G.CONTROLLERS:
        P, N = contacts(env, S)
        got = G.min_friction(P, N, mu_max=mu_max)
        want = lp_min_friction(P, N, mu_max=mu_max)
        assert (math.isinf(got) and math.isinf(want)) or abs(got - want) <= 2e-4, (got, want)


# ----------------------------------------------------------------------------- the env

def test_passes_gymnasium_env_checker():
    from gymnasium.utils.env_checker import check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(gym.make("ctxfilter/Grasp-v0").unwrapped)
        check_env(gym.make("ctxfilter/Grasp-v0", objects=("triangle",), probe_noise=0.0).unwrapped)


def run_trial(env, ctrl, seed, options=None):
    obs, info = env.reset(seed=seed, options=options)
    rows, total, done = [obs], 0.0, False
    while not done:
        obs, r, te, tr, info = env.step(ctrl)
        rows.append(obs)
        total += r
        done = te or tr
    return np.array(rows), total, te, info


def test_same_seed_same_trial_and_seeds_differ():
    a = run_trial(GraspEnv(), 1, seed=7)
    b = run_trial(GraspEnv(), 1, seed=7)
    c = run_trial(GraspEnv(), 1, seed=8)
    np.testing.assert_array_equal(a[0], b[0])
    assert a[3]["object"] == b[3]["object"] and a[1] == b[1]
    assert a[0].shape != c[0].shape or not np.array_equal(a[0], c[0])


def test_observation_is_both_errors_and_their_change():
    env = GraspEnv()
    obs, info = env.reset(seed=3)
    np.testing.assert_array_equal(obs[[1, 3]], 0.0)
    np.testing.assert_allclose(obs[[0, 2]], env.errors())
    prev = obs
    obs, *_ = env.step(0)
    np.testing.assert_allclose(obs[[0, 2]], env.errors())
    np.testing.assert_allclose(obs[[1, 3]], obs[[0, 2]] - prev[[0, 2]])
    np.testing.assert_array_equal(G.phase_of(0)(obs), obs[:2])
    np.testing.assert_array_equal(G.phase_of(1)(obs), obs[2:])


def test_rewards_add_up_to_the_performance():
    env = GraspEnv()
    for seed in range(6):
        rows, total, terminated, info = run_trial(env, seed % 2, seed)
        assert 0.0 <= info["performance"] <= 1.0
        assert total == pytest.approx(info["performance"], abs=1e-12)
        assert info["probes"] == len(rows) - 1 <= env.params.max_probes
        assert terminated or info["probes"] == env.params.max_probes
    with pytest.raises(cf.ValidationError, match="after the trial ended"):
        env.step(0)


def test_descent_never_makes_the_probing_sets_grasp_worse():
    env = GraspEnv()
    for seed in range(12):
        ctrl = seed % 2
        rows, _, terminated, info = run_trial(env, ctrl, seed, {"object": G.OBJECTS[seed % 3]})
        eps = rows[:, 2 * ctrl]
        assert np.all(np.diff(eps) <= 0.0)               # a worse probe is retracted
        np.testing.assert_array_equal(rows[1:, 2 * ctrl + 1], np.diff(eps))


def test_noise_free_descent_on_a_disc_ends_antipodal():
    env = GraspEnv(probe_noise=0.0, max_probes=300)
    for seed in range(6):
        rows, _, terminated, info = run_trial(env, 0, seed, {"object": "disc"})
        assert terminated and rows[-1, 0] < 1e-4            # on a disc every 2-finger optimum is antipodal
        assert info["mu_min"] <= 0.01
        p = env.points[:2]
        cos = np.dot(p[0], p[1]) / (np.linalg.norm(p[0]) * np.linalg.norm(p[1]))
        assert cos < np.cos(np.radians(178.0))              # within 2 degrees of antipodal


def test_bad_parameters_and_actions_are_refused():
    with pytest.raises(cf.ValidationError, match="objects"):
        GraspParams(objects=("cube",))
    with pytest.raises(cf.ValidationError, match="eta"):
        GraspParams(eta=-1.0)
    with pytest.raises(cf.ValidationError, match="standoff"):
        GraspParams(standoff=0.0)
    with pytest.raises(cf.ValidationError, match="fd_step"):
        GraspParams(fd_step=0.5)
    with pytest.raises(cf.ValidationError, match="max_probes"):
        GraspParams(max_probes=0)
    with pytest.raises(cf.ParameterTypeError, match="params"):
        GraspEnv(params={"eta": 1})
    env = GraspEnv(objects="disc")
    for caught in (gym.error.ResetNeeded, cf.ValidationError):      # the same error as ForagingEnv's (review 11)
        with pytest.raises(caught, match="before reset"):
            env.step(0)
    with pytest.raises(cf.ParameterTypeError, match="'seed' parameter of GraspEnv.reset"):
        env.reset(seed=1.5)
    obs, info = env.reset(seed=0)
    assert info["object"] == "disc"
    for bad in (2, -1, 0.5, "0"):
        with pytest.raises(cf.ValidationError, match="action"):
            env.step(bad)
    with pytest.raises(cf.ValidationError, match="options"):
        env.reset(seed=0, options={"colour": "red"})
    with pytest.raises(cf.ValidationError, match="fingers"):
        env.reset(seed=0, options={"fingers": np.zeros((2, 2))})
    with pytest.raises(cf.ValidationError, match="controller"):
        G.phase_of(2)


def test_sampling_records_each_controllers_phase_space():
    tr = cf.sample_behavior(GraspEnv, {1: G.grasp_controllers()[1]}, 3, seed=5, phase=G.phase_of(1),
                            annotate=lambda info: {"object": info["object"]}, progress=False)
    assert len(tr) == 3 and all(t.policy == 1 and t.observations.shape[1] == 2 for t in tr)
    assert all(t.annotations["object"] in G.OBJECTS for t in tr)


# ----------------------------------------------------------------------------- the reproduction

@pytest.fixture(scope="module")
def small():
    from ctxfilter.experiments.grasp import reproduce_grasp

    return reproduce_grasp(seed=1, n_model_trials=6, n_calibration=20, n_test=20, progress=False)


def test_reproduction_reports_models_contexts_and_object_identity(small):
    from ctxfilter.experiments.grasp import POINT_READINGS, READINGS, grasp_table

    assert small["n_models"] == sum(c["models"] for c in small["controllers"].values())
    segments = small["bank_config"]["max_segments"]
    for c in small["controllers"].values():
        # merging never adds models: at most one per segment, at most max_segments per trial
        assert 1 <= c["models"] <= c["model_segments"] <= 6 * segments
        assert c["context_sets"] >= 1 and c["attractors"] >= 1
        assert set(c["object_naming"]) == {"baseline_lookup", "baseline_sources", *READINGS, *POINT_READINGS}
        for v in c["object_naming"].values():
            assert v["n_trials"] == 20 and v["ci95"][0] <= v["accuracy"] <= v["ci95"][1]
        for v in c["catch_all"].values():
            assert 0.0 <= v["only_member_share"] <= v["max_share_of_final_sets"] <= 1.0
        assert 0.0 <= c["explained_trials"] <= 1.0
        for key in ("context", "majority", "final_point_knn", "context_and_final_point"):
            a = c["object_identity"][key]
            assert a["n_trials"] == 20 and a["ci95"][0] <= a["accuracy"] <= a["ci95"][1]
        p = c["performance"]
        assert p["n_trials"] == 20 and p["ci95"][0] <= p["mean"] <= p["ci95"][1]
        early = c["object_from_context_after_probes"]
        assert list(early) == ["0", "1", "2", "4", "8"] and all(0 <= v["accuracy"] <= 1 for v in early.values())
    text = grasp_table(small)
    assert "2-contact" in text and "3-contact" in text and "object from: final context" in text


def test_reproduction_is_reproducible(small):
    from ctxfilter.experiments.grasp import reproduce_grasp

    again = reproduce_grasp(seed=1, n_model_trials=6, n_calibration=20, n_test=20, progress=False)
    for name in small["controllers"]:
        a, b = small["controllers"][name], again["controllers"][name]
        assert a["models"] == b["models"] and a["context_sets"] == b["context_sets"]
        assert a["object_identity"] == b["object_identity"] and a["performance"] == b["performance"]


def test_wilson_interval():
    from ctxfilter.experiments.grasp import wilson_interval

    lo, hi = wilson_interval(50, 100)
    assert lo == pytest.approx(0.4038, abs=1e-4) and hi == pytest.approx(0.5962, abs=1e-4)
    assert wilson_interval(0, 10)[0] == pytest.approx(0.0, abs=1e-12)
    assert wilson_interval(10, 10)[1] == pytest.approx(1.0, abs=1e-12)


def test_cli_reproduce_grasp_writes_json_and_figures(tmp_path, capsys):
    from ctxfilter.__main__ import main

    out = tmp_path / "fig"
    js = tmp_path / "g.json"
    assert main(["reproduce", "grasp", "--model-trials", "4", "--n-calibration", "8", "--n-test", "8",
                 "--out", out, "--json", js, "--no-progress"]) == 0
    data = json.loads(js.read_text())
    assert data["experiment"] == "grasp" and set(data["controllers"]) == {"2-contact", "3-contact"}
    assert (out / "grasp_phase_portraits.png").stat().st_size > 0
    assert (out / "grasp_context_graph.dot").read_text().startswith("digraph")
    assert "object from: final context" in capsys.readouterr().out


def test_wrappers_follow_the_running_controllers_phase_space(small):
    from ctxfilter.rl import ContextWrapper, OptionsWrapper

    bank = small["_bank"]
    phases = {0: G.phase_of(0), 1: G.phase_of(1)}
    env = ContextWrapper(GraspEnv(), bank, 1, phase=phases)
    obs, info = env.reset(seed=11)
    raw = [obs["observation"]]
    ctx = [info["context_set"]]
    done = False
    while not done:
        obs, r, te, tr, info = env.step(1)
        raw.append(obs["observation"])
        ctx.append(info["context_set"])
        done = te or tr
    want = cf.ContextFilter(bank).run(np.array([phases[1](o) for o in raw]), 1)
    assert want.contexts() == ctx
    with pytest.raises(cf.ValidationError, match="phase"):
        OptionsWrapper(GraspEnv(), list(G.grasp_controllers().values()), bank, phase={0: phases[0]})
    with pytest.raises(cf.ParameterTypeError, match="phase"):
        OptionsWrapper(GraspEnv(), list(G.grasp_controllers().values()), bank, phase={0: phases[0], 1: "x"})
    with pytest.raises(cf.ValidationError, match="not a policy of the bank"):
        OptionsWrapper(GraspEnv(), list(G.grasp_controllers().values()), bank, phase={**phases, 7: phases[0]})


def test_grasp_composite_learns_and_reports(small):
    from ctxfilter.experiments.grasp import grasp_composite

    a = grasp_composite(small["_bank"], seed=3, n_learning=15, n_eval=12, progress=False)
    b = grasp_composite(small["_bank"], seed=3, n_learning=15, n_eval=12, progress=False)
    assert a == b
    assert set(a["policies"]) == {"2-contact", "3-contact", "composite", "object-oracle"}
    pol = a["policies"]
    # per object the oracle runs the better controller, so it is at least as good as either overall
    assert pol["object-oracle"]["mean"] >= max(pol["2-contact"]["mean"], pol["3-contact"]["mean"]) - 1e-12
    assert a["gain"] == pytest.approx(pol["composite"]["mean"] / pol[a["best_controller"]]["mean"] - 1)
    diff = a["paired_difference"]
    assert diff["mean"] == pytest.approx(pol["composite"]["mean"] - pol[a["best_controller"]]["mean"], abs=1e-12)
    assert a["gain_ci_above"] == (diff["ci95"][0] > 0)
    with pytest.raises(cf.ValidationError, match="n_eval"):
        grasp_composite(small["_bank"], n_eval=0, progress=False)
    with pytest.raises(cf.ValidationError, match="alpha"):
        grasp_composite(small["_bank"], alpha=0.1, progress=False)
    assert a["contexts_seen_while_learning"] >= 1 and a["switches_per_trial"] >= 0


def test_the_world_scales_with_its_size():
    """Every length is in units of ``size`` (eta too): a scaled world runs the same trial."""
    runs = []
    for size in (1.0, 2.5):
        env = GraspEnv(size=size)
        rows, total, terminated, info = run_trial(env, 1, seed=4, options={"object": "triangle", "angle": 0.3})
        runs.append((rows, info))
    (a, ia), (b, ib) = runs
    assert ia["probes"] == ib["probes"]
    np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-9)
    assert ia["performance"] == pytest.approx(ib["performance"], abs=1e-6)


def test_helpers_refuse_bad_input():
    import pickle

    P, N = [[1, 0], [-1, 0]], [[1, 0], [-1, 0]]
    for kwargs, word in (({"tol": 0.0}, "tol"), ({"tol": -1.0}, "tol"), ({"mu_max": 0.0}, "mu_max")):
        with pytest.raises(cf.ValidationError, match=word):
            G.min_friction(P, N, **kwargs)
    for fn in (G.grasp_error, G.min_friction):
        with pytest.raises(cf.ValidationError, match="normals"):
            fn([[1, 0], [2, 0], [3, 0.5]], [[1, 0], [-1, 0]])
        with pytest.raises(cf.ValidationError, match="unit"):
            fn(P, [[2, 0], [-1, 0]])
        with pytest.raises(cf.ValidationError, match="finite"):
            fn([[np.nan, 0], [-1, 0]], N)
    ph = pickle.loads(pickle.dumps(G.phase_of(1)))        # process executors need it
    np.testing.assert_array_equal(ph(np.arange(4.0)), [2.0, 3.0])
    for bad in (True, 1.5, "1", 2):
        with pytest.raises(cf.ValidationError, match="controller"):
            G.phase_of(bad)
    with pytest.raises(cf.ValidationError, match="shape"):
        G.phase_of(0)(np.zeros(2))
    with pytest.raises(cf.ValidationError, match="step_tol"):
        GraspParams(step_tol=0.2)
    env = GraspEnv()
    with pytest.raises(cf.ValidationError, match="angle"):
        env.reset(seed=0, options={"angle": np.nan})
    env.reset(seed=0)
    with pytest.raises(cf.ValidationError, match="action"):
        env.step(True)
    env.step(np.int64(1))
    from ctxfilter.experiments.grasp import wilson_interval

    with pytest.raises(cf.ValidationError, match="successes"):
        wilson_interval(5, 3)


def test_plot_grasp_takes_wrapped_envs_and_checks_fingers():
    import matplotlib

    matplotlib.use("Agg")
    from ctxfilter.envs.grasp import plot_grasp

    env = gym.make("ctxfilter/Grasp-v0")
    env.reset(seed=1)
    ax = plot_grasp(env, fingers=[0, 2])
    assert "eps2" in ax.get_title()
    with pytest.raises(cf.ValidationError, match="fingers"):
        plot_grasp(env, fingers=[1.5])
    with pytest.raises(cf.ValidationError, match="reset"):
        plot_grasp(GraspEnv())
    with pytest.raises(cf.ParameterTypeError, match="GraspEnv"):
        plot_grasp(object())


def test_cli_grasp_usage_errors(capsys, tmp_path):
    from ctxfilter.__main__ import main

    assert main(["reproduce", "grasp", "--model-trials", "1", "--out", tmp_path]) == 2
    assert "at least 2" in capsys.readouterr().err
    for bad in ("foo", "context,context", ""):
        assert main(["reproduce", "grasp", "--composite", "--composite-choices", bad, "--out", tmp_path]) == 2
        assert "context-window" in capsys.readouterr().err
    assert main(["reproduce", "foraging", "--composite-choices", "context", "--out", tmp_path]) == 2
    assert "--composite-choices" in capsys.readouterr().err


def test_reproduction_chooses_readings_on_calibration_trials_only(small):
    from ctxfilter.experiments.grasp import BANK_GRID, WINDOWS

    cal = small["calibration"]
    assert small["bank_config"] == {**cal["reset_lookup"]["config"], "window": None}
    for r, c in cal.items():
        cfg = {k: v for k, v in c["config"].items() if k not in ("window", "noise_scale")}
        assert c["config"]["noise_scale"] == "constant"          # the default run: today's noise model
        assert cfg in BANK_GRID
        assert (c["window"] is None) == r.startswith("reset") and (c["window"] is None or c["window"] in WINDOWS)
        assert c["calibration_accuracy"] == pytest.approx(np.mean(list(c["calibration_accuracy_per_controller"]
                                                                       .values())))
        for ctrl in small["controllers"].values():
            assert ctrl["object_naming"][r]["config"] == c["config"]


def test_composite_by_choice_json(tmp_path):
    from ctxfilter._files import write_json
    from ctxfilter.experiments.grasp import reproduce_grasp

    r = reproduce_grasp(seed=2, n_model_trials=4, n_calibration=8, n_test=8, composite=True, n_learning=(3, 5),
                        n_eval=6, progress=False)
    path = tmp_path / "g.json"
    write_json({k: v for k, v in r.items() if not k.startswith("_")}, path)
    data = json.loads(path.read_text())
    assert list(data["composite_by_learning"]) == ["3", "5"] and data["composite"] == data["composite_by_learning"]["5"]
    comp = data["composite"]
    pol = comp["policies"]
    assert set(pol) == {"2-contact", "3-contact", "object-oracle", "reset-15nn"}
    best = comp["best_controller"]
    assert pol[best]["mean"] == max(pol["2-contact"]["mean"], pol["3-contact"]["mean"])
    assert set(comp["by_choice"]) == {"tick", "context", "termination", "context-window"}
    # the windowed rule's window: chosen on the calibration trials, on the composite's bank
    from ctxfilter.experiments.grasp import WINDOWS
    wc = comp["window_calibration"]
    assert wc["window"] in WINDOWS and comp["settings"]["window"] == wc["window"]
    assert wc["config"] == {**comp["bank_config"], "window": wc["window"]} == {**data["bank_config"],
                                                                              "window": wc["window"]}
    assert wc["calibration_accuracy"] == pytest.approx(np.mean(list(wc["calibration_accuracy_per_controller"]
                                                                    .values())))
    # the windowed reading's own calibration (over all banks) can only score as well or better
    assert data["calibration"]["window_lookup"]["calibration_accuracy"] >= wc["calibration_accuracy"]
    for v in comp["by_choice"].values():
        d = v["paired_difference"]
        assert set(d) >= {"mean", "ci95"} and d["n_trials"] == 6 and d["ci95"][0] <= d["mean"] <= d["ci95"][1]
        assert d["mean"] == pytest.approx(v["performance"]["mean"] - pol[best]["mean"], abs=1e-12)
        assert v["gain"] == pytest.approx(v["performance"]["mean"] / pol[best]["mean"] - 1.0)
        assert v["gain_ci_above"] == (d["ci95"][0] > 0)
        assert v["decisions_per_trial"] >= 1 and 0.0 <= v["unseen_state_decisions"] <= 1.0
    for name, v in comp["references"].items():
        assert v["paired_difference"]["mean"] == pytest.approx(pol[name]["mean"] - pol[best]["mean"], abs=1e-12)
    assert comp["settings"]["reset_knn"] == 15 and comp["bank"] == "calibrated"
    base = reproduce_grasp(seed=2, n_model_trials=4, n_calibration=8, n_test=8, composite=True, n_learning=3,
                           n_eval=6, composite_bank="baseline", progress=False)["composite"]
    assert base["bank"] == "baseline" and base["policies"] == data["composite_by_learning"]["3"]["policies"]
    assert base["bank_config"] == {"max_segments": 1, "fixed_point_tol": None, "window": None, "noise_scale": "constant"}
    assert base["window_calibration"]["config"]["max_segments"] == 1
    with pytest.raises(cf.CtxfilterError, match="composite_bank"):
        reproduce_grasp(seed=2, n_model_trials=4, n_calibration=8, n_test=8, composite=True, composite_bank="x",
                        progress=False)


def test_composite_learner_option_writes_by_choice_json_and_keeps_the_default(tmp_path):
    """docs/grasp.md §14: the composite's learner is an option; the default stays one-step Q-learning bit for bit."""
    from ctxfilter._files import write_json
    from ctxfilter.experiments.grasp import COMPOSITE_LEARNERS, grasp_composite, grasp_composite_by_choice, \
        reproduce_grasp

    kw = dict(seed=2, n_model_trials=4, n_calibration=8, n_test=8, progress=False)
    bank = reproduce_grasp(**kw)["_bank"]
    comp = dict(seed=2, n_learning=20, n_eval=6, choices=("context", "termination"), progress=False)
    runs = {name: grasp_composite_by_choice(bank, **comp, **extra) for name, extra in (
        ("default", {}), ("q", {"learner": "q"}), ("sarsa-lambda", {"learner": "sarsa-lambda", "lam": 0.9}),
        ("watkins-lambda", {"learner": "watkins-lambda"}))}
    got = {k: [v["performance"]["mean"], v["paired_difference"]["mean"]] for k, v in runs["default"]["by_choice"].items()}
    # computed with the library before the learner became an option (main at 7ab97e6)
    assert got == {"context": [0.5949928792317708, -0.13107198079427082],
                   "termination": [0.564908447265625, -0.16115641276041662]}
    assert runs["q"] == runs["default"] and runs["default"]["settings"]["learner"] == "q"
    assert runs["default"]["settings"]["lam"] is None
    for name in ("sarsa-lambda", "watkins-lambda"):
        r = runs[name]
        assert r["settings"]["learner"] == name and r["settings"]["lam"] == 0.9
        assert r["policies"] == runs["q"]["policies"] and r["references"] == runs["q"]["references"]
    assert COMPOSITE_LEARNERS == ("q", "watkins-lambda", "sarsa-lambda")
    r = reproduce_grasp(**kw, composite=True, n_learning=(3, 5), n_eval=6, choices=("context", "termination"),
                        composite_bank="baseline", composite_learner="sarsa-lambda", composite_lambda=0.5)
    path = tmp_path / "g.json"
    write_json({k: v for k, v in r.items() if not k.startswith("_")}, path)
    data = json.loads(path.read_text())
    for n in ("3", "5"):
        c = data["composite_by_learning"][n]
        assert c["settings"]["learner"] == "sarsa-lambda" and c["settings"]["lam"] == 0.5
        assert set(c["by_choice"]) == {"context", "termination"}
        for v in c["by_choice"].values():
            d = v["paired_difference"]
            assert isinstance(v["gain"], float) and d["ci95"][0] <= d["mean"] <= d["ci95"][1]
    single = grasp_composite(bank, seed=3, n_learning=5, n_eval=4, learner="sarsa-lambda", lam=0.0, progress=False)
    assert single["settings"]["learner"] == "sarsa-lambda" and single["settings"]["lam"] == 0.0
    with pytest.raises(cf.ValidationError, match="'learner' parameter of grasp_composite_by_choice"):
        grasp_composite_by_choice(bank, n_learning=1, n_eval=2, learner="sarsa", progress=False)
    with pytest.raises(cf.ValidationError, match="'lam' parameter of grasp_composite must be in"):
        grasp_composite(bank, n_learning=1, n_eval=2, learner="sarsa-lambda", lam=1.5, progress=False)
    with pytest.raises(cf.ValidationError, match="'composite_learner' parameter of reproduce_grasp"):
        reproduce_grasp(**kw, composite=True, composite_learner=None)
    with pytest.raises(cf.CtxfilterError, match="'composite_lambda' parameter of reproduce_grasp"):
        reproduce_grasp(**kw, composite=True, composite_lambda=-0.1)


def test_composite_counts_rarely_visited_states_without_changing_the_run():
    """docs/grasp.md §15: rare_state_decisions / median_learning_visits / decision_states_while_learning."""
    from ctxfilter.experiments.grasp import RARE_VISITS, grasp_composite_by_choice, reproduce_grasp

    bank = reproduce_grasp(seed=2, n_model_trials=4, n_calibration=8, n_test=8, progress=False)["_bank"]
    comp = dict(seed=2, n_eval=6, choices=("context", "termination"), progress=False)
    r = grasp_composite_by_choice(bank, n_learning=20, **comp)
    # the counts leave the run as it was (values of main at 7ab97e6, as in the learner test)
    got = {k: [v["performance"]["mean"], v["paired_difference"]["mean"]] for k, v in r["by_choice"].items()}
    assert got == {"context": [0.5949928792317708, -0.13107198079427082],
                   "termination": [0.564908447265625, -0.16115641276041662]}
    assert RARE_VISITS == 10 and r["settings"]["rare_visits"] == RARE_VISITS
    for v in r["by_choice"].values():
        assert v["unseen_state_decisions"] <= v["rare_state_decisions"] <= 1.0
        assert 1 <= v["decision_states_while_learning"] <= v["contexts_seen_while_learning"]
    # termination: one decision per learning trial, so 20 trials make at most 20 decision states and
    # no state holds more than 20 visits; with 3 learning trials every state is rare
    t = r["by_choice"]["termination"]
    assert t["decision_states_while_learning"] <= 20 and t["median_learning_visits"] <= 20
    few = grasp_composite_by_choice(bank, n_learning=3, **comp)
    for v in few["by_choice"].values():
        assert v["rare_state_decisions"] == 1.0 and v["median_learning_visits"] <= 3
    assert few["by_choice"]["termination"]["decision_states_while_learning"] <= 3
    # many learning trials on one state space: some evaluation decisions are no longer rare
    many = grasp_composite_by_choice(bank, n_learning=200, seed=2, n_eval=6, choices=("termination",),
                                     progress=False)["by_choice"]["termination"]
    assert many["rare_state_decisions"] < 1.0 and many["median_learning_visits"] >= 1


def test_composite_keeps_per_trial_performance_for_paired_comparisons(tmp_path):
    """docs/grasp.md §16: per_trial holds every policy's and rule's evaluation-trial values; it changes nothing."""
    from ctxfilter._files import write_json
    from ctxfilter.experiments import paired_difference, summarize
    from ctxfilter.experiments.grasp import grasp_composite_by_choice, reproduce_grasp

    bank = reproduce_grasp(seed=2, n_model_trials=4, n_calibration=8, n_test=8, progress=False)["_bank"]
    r = grasp_composite_by_choice(bank, seed=2, n_learning=20, n_eval=6, choices=("context", "termination"),
                                  progress=False)
    # the run is the one pinned before the field existed (main at 7ab97e6, as in the learner test)
    got = {k: [v["performance"]["mean"], v["paired_difference"]["mean"]] for k, v in r["by_choice"].items()}
    assert got == {"context": [0.5949928792317708, -0.13107198079427082],
                   "termination": [0.564908447265625, -0.16115641276041662]}
    pt = r["per_trial"]
    assert set(pt) == {"policies", "by_choice"}
    assert set(pt["policies"]) == set(r["policies"]) and set(pt["by_choice"]) == set(r["by_choice"])
    # every summary is the summary of the stored values, bit for bit
    for name, xs in pt["policies"].items():
        assert len(xs) == 6 and all(isinstance(x, float) for x in xs)
        assert summarize(xs) == r["policies"][name]
    best = pt["policies"][r["best_controller"]]
    for rule, xs in pt["by_choice"].items():
        v = r["by_choice"][rule]
        assert summarize(xs) == v["performance"]
        assert summarize(np.subtract(xs, best)) == v["paired_difference"]
    for name, v in r["references"].items():
        assert summarize(np.subtract(pt["policies"][name], best)) == v["paired_difference"]
    # a rule against another rule, or against a reference, on the shared trials
    d = paired_difference(pt["by_choice"]["context"], pt["by_choice"]["termination"])
    assert d["mean"] == pytest.approx(r["by_choice"]["context"]["performance"]["mean"]
                                      - r["by_choice"]["termination"]["performance"]["mean"], abs=1e-12)
    # one key added beside the earlier ones (the values above are pinned from before it existed);
    # it is written to the JSON and survives the round trip exactly
    assert set(r) == {"policies", "best_controller", "references", "oracle_controller_per_object", "by_choice",
                      "per_trial", "settings"}
    full = reproduce_grasp(seed=2, n_model_trials=4, n_calibration=8, n_test=8, composite=True, n_learning=(3,),
                           n_eval=6, choices=("context",), composite_bank="baseline", progress=False)
    path = tmp_path / "g.json"
    write_json({k: v for k, v in full.items() if not k.startswith("_")}, path)
    data = json.loads(path.read_text())
    c = data["composite_by_learning"]["3"]
    assert c["per_trial"] == full["composite_by_learning"]["3"]["per_trial"]
    assert summarize(c["per_trial"]["by_choice"]["context"]) == c["by_choice"]["context"]["performance"]


def test_cli_composite_learner_options(capsys, tmp_path):
    from ctxfilter.__main__ import _COMPOSITE_LEARNERS, main
    from ctxfilter.experiments.grasp import COMPOSITE_LEARNERS

    assert _COMPOSITE_LEARNERS == COMPOSITE_LEARNERS
    assert main(["reproduce", "grasp", "--composite-learner", "sarsa-lambda", "--out", tmp_path]) == 2
    assert "--composite-learner applies with --composite only" in capsys.readouterr().err
    assert main(["reproduce", "grasp", "--composite", "--composite-lambda", "0.5", "--out", tmp_path]) == 2
    assert "--composite-lambda applies with --composite-learner" in capsys.readouterr().err
    assert main(["reproduce", "foraging", "--composite-learner", "q", "--out", tmp_path]) == 2
    assert "--composite-learner applies to the grasp experiment only" in capsys.readouterr().err
    for bad in ("1.5", "x"):
        assert main(["reproduce", "grasp", "--composite", "--composite-learner", "sarsa-lambda", "--composite-lambda",
                     bad, "--out", tmp_path]) == 2
        assert "[0, 1]" in capsys.readouterr().err
    js = tmp_path / "g.json"
    assert main(["reproduce", "grasp", "--model-trials", "4", "--n-calibration", "8", "--n-test", "8", "--composite",
                 "--composite-bank", "baseline", "--composite-choices", "context", "--composite-learner",
                 "sarsa-lambda", "--n-learning", "3", "--out", tmp_path / "fig", "--json", js, "--no-progress"]) == 0
    data = json.loads(js.read_text())
    comp = data["composite"]
    assert comp["settings"]["learner"] == "sarsa-lambda" and comp["settings"]["lam"] == 0.9
    assert set(comp["by_choice"]["context"]["paired_difference"]) >= {"mean", "ci95"}


def test_windowed_composite_chooses_at_windowed_context_changes(small):
    """OptionsWrapper(window=W, choice="context"): each option ends where the windowed context of the
    trial's phase points (filter_batch(window=W)) changes, and its state is that set's id."""
    from ctxfilter.envs.grasp import GraspEnv, grasp_controllers, phase_of
    from ctxfilter.rl import OptionsWrapper

    bank = small["_bank"]

    class Recording(GraspEnv):
        def reset(self, **kw):
            obs, info = super().reset(**kw)
            self.seen = [np.array(obs, dtype=float)]
            return obs, info

        def step(self, action):
            out = super().step(action)
            self.seen.append(np.array(out[0], dtype=float))
            return out

    ctrls = grasp_controllers()
    checked = 0
    for W in (1, 3):
        for seed in range(3):
            env = OptionsWrapper(Recording(), [ctrls[0], ctrls[1]], bank, choice="context", state="context",
                                 phase={0: phase_of(0), 1: phase_of(1)}, window=W)
            env.reset(seed=seed)
            ends, states, done = [], [], False
            while not done:
                state, _, term, trunc, info = env.step(0)      # one controller throughout: no switch resets
                done = term or trunc
                ends.append((ends[-1] if ends else 0) + info["duration"])
                states.append(state)
            zs = [phase_of(0)(o) for o in env.unwrapped.seen]
            res = cf.filter_batch(bank, [np.array(zs)], 0, window=W, registry=env.tracker.registry)[0]
            want = res.change_points.tolist()
            # every change ends an option, and only changes do (the last option ends with the episode)
            assert want in (ends[:-1], ends) and ends[-1] == len(zs) - 1
            assert states == [int(res.context_ids[t]) for t in ends]
            checked += len(ends) > 1
    assert checked > 0


def test_step_scaled_noise_on_the_bank_grid_keeps_the_baseline_and_is_refused_when_unknown():
    from ctxfilter.experiments.grasp import BANK_GRID, _bank_grid, reproduce_grasp

    grid, choosable = _bank_grid("step")
    assert len(grid) == len(BANK_GRID) + 1 and grid[0]["noise_scale"] == "constant" and 0 not in choosable
    assert all(cfg["noise_scale"] == "step" for cfg in grid[1:]) and choosable == list(range(1, len(grid)))
    assert len(_bank_grid("both")[0]) == 2 * len(BANK_GRID)
    assert [c["noise_scale"] for c in _bank_grid("constant")[0]] == ["constant"] * len(BANK_GRID)
    with pytest.raises(cf.ValidationError, match="'noise_scale'"):
        reproduce_grasp(seed=1, n_model_trials=6, n_calibration=20, n_test=20, noise_scale="steps", progress=False)
    r = reproduce_grasp(seed=1, n_model_trials=6, n_calibration=20, n_test=20, noise_scale="step", progress=False)
    assert r["bank_config"]["noise_scale"] == "step" and r["settings"]["noise_scale"] == "step"
    for v in r["controllers"].values():
        assert v["object_naming"]["baseline_lookup"]["config"]["noise_scale"] == "constant"
        assert v["object_naming"]["reset_lookup"]["config"]["noise_scale"] == "step"
        assert v["catch_all"]["reset"]["step_scale_of_that_model"] >= 0.0


def test_trimmed_bound_grid_chooses_quantile_and_filter_rule_on_calibration_trials_and_keeps_per_trial_correctness():
    from ctxfilter.__main__ import main
    from ctxfilter.experiments.grasp import BANK_GRID, BOUND_QUANTILES, ON_EMPTY_RULES, _bank_grid, reproduce_grasp

    grid, choosable = _bank_grid("constant", "quantile")
    assert len(grid) == len(BANK_GRID) * len(BOUND_QUANTILES) + 1 and 0 not in choosable
    assert grid[0] == {**BANK_GRID[0], "noise_scale": "constant"}          # the baseline: the paper's fit
    assert {cfg["bound_quantile"] for cfg in grid[1:]} == set(BOUND_QUANTILES)
    with pytest.raises(cf.ValidationError, match="'bound' parameter of reproduce_grasp must be one of"):
        reproduce_grasp(seed=1, n_model_trials=6, n_calibration=20, n_test=20, bound="median", progress=False)
    with pytest.raises(cf.ValidationError, match="needs noise_scale='constant'"):
        reproduce_grasp(seed=1, n_model_trials=6, n_calibration=20, n_test=20, bound="quantile", noise_scale="step",
                        progress=False)
    assert main(["reproduce", "grasp", "--bound", "quantile", "--noise-scale", "step", "--out", "unused"]) == 2
    r = reproduce_grasp(seed=1, n_model_trials=4, n_calibration=10, n_test=10, bound="quantile", progress=False)
    assert r["settings"]["bound"] == "quantile"
    from ctxfilter.experiments.grasp import grasp_composite_by_choice
    with pytest.raises(cf.ValidationError, match="'on_empty' parameter of grasp_composite_by_choice"):
        grasp_composite_by_choice(r["_bank"], n_learning=1, n_eval=2, on_empty="keep", progress=False)
    for name, c in r["calibration"].items():
        assert c["config"]["bound"] == "quantile" and c["config"]["bound_quantile"] in BOUND_QUANTILES
        assert c["on_empty"] in (ON_EMPTY_RULES if name.startswith("reset") else ("reset",))
    for v in r["controllers"].values():
        assert "bound" not in v["object_naming"]["baseline_lookup"]["config"]
        knn = v["object_identity"]["final_point_knn"]
        assert len(knn["correct"]) == 10 and np.mean(knn["correct"]) == knn["accuracy"]
        for reading in v["object_naming"].values():
            assert len(reading["correct"]) == 10 and np.mean(reading["correct"]) == pytest.approx(reading["accuracy"])
            assert reading["filter"]["skipped_per_trial"] >= 0.0
            if reading["config"].get("on_empty") != "skip":
                assert reading["filter"]["skipped_per_trial"] == 0.0


# ----------------------------------------------------------------------------- the context with the final point (§12)

def _fake_naming_data(rng, n_calib, n_test, objects, n_ctx):
    """Trials (final point, object) and filter results (final context set) drawn at random."""
    from types import SimpleNamespace

    def trials(n):
        return [SimpleNamespace(observations=rng.normal(size=(int(rng.integers(1, 4)), 2)),
                                annotations={"object": objects[int(rng.integers(len(objects)))]}) for _ in range(n)]

    def results(n):
        return [SimpleNamespace(context_ids=np.array([0, 1]),
                                context_sets=[frozenset(), frozenset([int(rng.integers(n_ctx))])]) for _ in range(n)]
    return trials(n_calib), results(n_calib), trials(n_test), results(n_test)


def _combined_reference(calib, calib_res, test, test_res, objects, overall, lam, k):
    """A plain reference: products of the smoothed shares (no logarithms), the nearest by a full sort."""
    out = []
    for t, r in zip(test, test_res):
        point = t.observations[-1]
        order = sorted(range(len(calib)), key=lambda i: (float(np.sum((calib[i].observations[-1] - point) ** 2)), i))
        near = [calib[i].annotations["object"] for i in order[:k]]
        same = [c.annotations["object"] for c, cr in zip(calib, calib_res) if cr.context_sets[-1] == r.context_sets[-1]]
        n = len(objects)
        score = {o: (near.count(o) + 1) / (k + n) * ((same.count(o) + 1) / (len(same) + n)) ** lam for o in objects}
        out.append((score, max(objects, key=lambda o: (score[o], overall[o], -objects.index(o)))))
    return out


@given(st.integers(0, 2 ** 32 - 1), st.sampled_from([0.0, 0.5, 1.0, 2.0]))
def test_context_and_final_point_naming_matches_a_plain_reference(seed, lam):
    from collections import Counter

    from ctxfilter.experiments.grasp import _name_by_context_and_point

    rng = np.random.default_rng(seed)
    objects = ["square", "disc", "triangle"]
    calib, calib_res, test, test_res = _fake_naming_data(rng, 15, 10, objects, 3)
    overall = Counter(t.annotations["object"] for t in calib)
    got = _name_by_context_and_point(calib, calib_res, test, test_res, objects, overall, (lam,), k_nn=5)[lam]
    for g, (score, ref) in zip(got, _combined_reference(calib, calib_res, test, test_res, objects, overall, lam, 5)):
        top = sorted(score.values())
        if top[-1] - top[-2] > 1e-9 * top[-1] or top[-1] == top[-2]:       # exact ties are broken alike
            assert g == ref


def test_context_and_final_point_naming_at_weight_zero_is_the_final_point_5nn():
    from collections import Counter

    from ctxfilter.experiments.grasp import _name_by_context_and_point, _vote

    rng = np.random.default_rng(3)
    objects = ["square", "disc", "triangle"]
    calib, calib_res, test, test_res = _fake_naming_data(rng, 30, 25, objects, 4)
    overall = Counter(t.annotations["object"] for t in calib)
    got = _name_by_context_and_point(calib, calib_res, test, test_res, objects, overall, (0.0, 1e9), k_nn=5)
    X = np.array([t.observations[-1] for t in calib])
    for j, t in enumerate(test):
        near = np.argsort(np.linalg.norm(X - t.observations[-1], axis=1), kind="stable")[:5]
        assert got[0.0][j] == _vote(Counter(calib[i].annotations["object"] for i in near), overall, objects)
        # a huge weight: the lookup's majority wherever the final set was seen with a unique majority
        same = Counter(c.annotations["object"] for c, cr in zip(calib, calib_res)
                       if cr.context_sets[-1] == test_res[j].context_sets[-1])
        top = same.most_common()
        if top and (len(top) == 1 or top[0][1] > top[1][1]):
            assert got[1e9][j] == top[0][0]


def test_combined_readings_choose_their_weight_on_calibration_trials(small):
    from ctxfilter.experiments.grasp import POINT_READINGS, POINT_WEIGHTS

    cal = small["point_calibration"]
    assert set(cal) == set(POINT_READINGS)
    for name, c in cal.items():
        by_w = c["calibration_accuracy_by_weight"]
        assert c["base"] == POINT_READINGS[name] and c["weight"] in POINT_WEIGHTS
        assert c["calibration_accuracy"] == max(by_w.values()) == by_w[str(c["weight"])]
        # ties go to the smaller weight
        assert all(by_w[str(w)] < c["calibration_accuracy"] for w in POINT_WEIGHTS if w < c["weight"])
        assert c["config"] == small["calibration"][c["base"]]["config"]
        for ctrl in small["controllers"].values():
            v = ctrl["object_naming"][name]
            assert v["config"] == {**c["config"], "point_weight": c["weight"], "k_nn": 5}
            assert np.mean(v["correct"]) == pytest.approx(v["accuracy"])
            if c["weight"] == 0.0:          # the final point's 5-NN itself
                assert v["correct"] == ctrl["object_identity"]["final_point_knn"]["correct"]


def test_lower_quantile_grid_is_recorded_and_refused_without_the_trimmed_bound():
    from ctxfilter.experiments.grasp import _bank_grid, reproduce_grasp

    grid, choosable = _bank_grid("constant", "quantile", "lower")
    assert "quantile_method" not in grid[0] and all(grid[i]["quantile_method"] == "lower" for i in choosable)
    assert all("quantile_method" not in cfg for cfg in _bank_grid("constant", "quantile")[0])
    with pytest.raises(cf.ValidationError, match="'quantile_method' parameter of reproduce_grasp applies to "
                                                 "bound='quantile'"):
        reproduce_grasp(seed=1, n_model_trials=4, n_calibration=10, n_test=10, quantile_method="lower",
                        progress=False)
    with pytest.raises(cf.ValidationError, match="'quantile_method' parameter of reproduce_grasp must be one of"):
        reproduce_grasp(seed=1, n_model_trials=4, n_calibration=10, n_test=10, bound="quantile",
                        quantile_method="midpoint", progress=False)
    r = reproduce_grasp(seed=1, n_model_trials=4, n_calibration=10, n_test=10, bound="quantile",
                        quantile_method="lower", progress=False)
    assert r["settings"]["quantile_method"] == "lower"
    for c in r["calibration"].values():
        assert c["config"]["quantile_method"] == "lower"
    for v in r["controllers"].values():
        assert "quantile_method" not in v["object_naming"]["baseline_lookup"]["config"]
