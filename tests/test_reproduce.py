"""A small end-to-end foraging reproduction (the paper-scale run is `--full`, see README)."""

import json

import numpy as np
import pytest

from ctxfilter.__main__ import main
from ctxfilter.experiments import summarize
from ctxfilter.experiments.foraging import reproduce_foraging, spread, table


def test_summarize():
    from scipy import stats

    s = summarize([0.0, 1.0, 0.5, 0.5])
    assert s["mean"] == 0.5 and s["n_trials"] == 4
    half = stats.t.ppf(0.975, 3) * np.std([0.0, 1.0, 0.5, 0.5], ddof=1) / 2
    assert s["ci95"] == pytest.approx([0.5 - half, 0.5 + half])


@pytest.fixture(scope="module")
def small():
    return reproduce_foraging("static", seed=1, n_test=60, n_learning=60, eval_every=30, n_eval=20,
                              component_episodes=3000, progress=False)


def test_small_reproduction_structure(small):
    r = small
    assert r["world"] == "static" and r["components"] == ["P1", "P2"] and r["composite"] == "M2"
    names = {"P1", "P2", "M2", "M2-tick", "M2-termination", "M2-no-context"}
    assert set(r["policies"]) == names
    for name, p in r["policies"].items():
        assert p["n_trials"] == 60 and len(p["performance"]) == 60
        assert 0.0 <= p["mean"] <= 1.0 and p["ci95"][0] <= p["mean"] <= p["ci95"][1]
        assert all(0.0 <= x <= 1.0 for x in p["performance"])
    best = max(r["components"], key=lambda n: r["policies"][n]["mean"])
    assert r["gain"] == pytest.approx(r["policies"]["M2"]["mean"] / r["policies"][best]["mean"] - 1)
    # learning curves: evaluated before learning and after each block
    assert [row["learning_trials"] for row in r["learning_curves"]["M2"]] == [0, 30, 60]
    assert r["bank"]["n_models"] == 8
    text = table(r)
    assert "M2-no-context" in text and "gain of M2" in text
    json.dumps(r)   # JSON-ready


def test_same_seed_same_result(small):
    again = reproduce_foraging("static", seed=1, n_test=60, n_learning=60, eval_every=30, n_eval=20,
                               component_episodes=3000, progress=False)
    assert again["policies"]["M2"]["performance"] == small["policies"]["M2"]["performance"]
    assert again["gain"] == small["gain"]


def test_spread(small):
    sp = spread([small, small])
    assert sp["M2"]["std_of_means"] == 0.0 and sp["gain"]["mean"] == pytest.approx(small["gain"])


def test_cli_writes_json_and_figures(tmp_path, capsys):
    out = tmp_path / "rep"
    js = tmp_path / "r.json"
    code = main(["reproduce", "foraging", "--world", "dynamic", "--seed", "2", "--out", str(out), "--json", str(js),
                 "--n-test", "40", "--n-learning", "30", "--component-episodes", "3000", "--model-trials", "2",
                 "--no-progress"])
    assert code == 0
    data = json.loads(js.read_text())
    assert data["world"] == "dynamic" and data["composite"] == "M4" and data["components"] == ["P3", "P4"]
    for name in ("P3", "P4", "M4", "M4-tick", "M4-termination", "M4-no-context"):
        p = data["policies"][name]
        assert set(p) >= {"mean", "ci95", "std", "n_trials"}
    assert "gain" in data
    assert data["bank"]["trials_per_controller"] == 2 and data["bank"]["n_models"] == 4
    assert (out / "foraging_dynamic_learning_curve.png").stat().st_size > 1000
    assert (out / "foraging_dynamic_histograms.png").stat().st_size > 1000
    assert "gain of M4 over the best component" in capsys.readouterr().out


def test_cli_diagnose_adds_the_references_and_the_information(tmp_path, capsys):
    js = tmp_path / "d.json"
    code = main(["reproduce", "foraging", "--world", "static", "--seed", "3", "--out", str(tmp_path / "d"),
                 "--json", str(js), "--n-test", "30", "--n-learning", "20", "--component-episodes", "2000",
                 "--diagnose", "--no-progress"])
    assert code == 0
    data = json.loads(js.read_text())
    for name in ("M2-hidden-state", "M2-previous-observation"):
        assert data["policies"][name]["n_trials"] == 30 and "diagnostic" in data["variants"][name]
    ci = data["context_information"]
    assert set(ci) == {"P1", "P2"}
    for v in ci.values():
        assert v["H_h_given_obs"] < v["H_h"] and v["info_bits"] == pytest.approx(v["H_h_given_obs"]
                                                                                 - v["H_h_given_obs_context"])
    out = capsys.readouterr().out
    assert "context information about the hidden state" in out and "M2-hidden-state" in out


def test_cli_full_reports_the_spread_across_seeds(tmp_path, capsys):
    js = tmp_path / "full.json"
    code = main(["reproduce", "foraging", "--full", "--seeds", "2", "--out", str(tmp_path / "f"), "--json", str(js),
                 "--n-test", "30", "--n-learning", "20", "--component-episodes", "2000", "--no-progress"])
    assert code == 0
    data = json.loads(js.read_text())
    assert len(data["runs"]) == 2 and [r["seed"] for r in data["runs"]] == [0, 1]
    assert set(data["spread"]) >= {"P1", "P2", "M2", "gain"}
    assert len(data["spread"]["M2"]["means"]) == 2
    assert data["policies"] == data["runs"][0]["policies"] and "gain" in data
    assert (tmp_path / "f" / "seed1" / "foraging_static_histograms.png").exists()
    assert "across 2 seeds" in capsys.readouterr().out


def test_components_and_composites_are_scored_on_the_same_worlds():
    """An options env that always runs controller 0 replays rollout_greedy's trials exactly."""
    import functools

    import ctxfilter as cf
    from ctxfilter.rl import OptionsWrapper
    from ctxfilter.envs import ForagingEnv
    from ctxfilter.envs.foraging import episode_seeds, rollout_greedy
    from ctxfilter.rl.foraging import foraging_component_policies
    from ctxfilter.rl import run_options

    comps = foraging_component_policies(seed=5, n_episodes=2000, progress=False, names=("P1", "P2"))
    ctrls = [comps["P1"].policy, comps["P2"].policy]
    trials = cf.sample_behavior(functools.partial(ForagingEnv, "static"), dict(enumerate(ctrls)), 2, seed=0,
                                progress=False)
    bank = cf.fit_bank(trials, merge=False, n_symbols=36)
    seeds = episode_seeds(9, 25)
    want = rollout_greedy(ctrls[0].q_table, "static", seeds=seeds).performance

    class AlwaysFirst:
        n_states = 1

        def freeze(self, default=None):
            return lambda state: 0

    env = OptionsWrapper(ForagingEnv("static"), ctrls, bank, choice="termination", state="observation")
    got = run_options(env, AlwaysFirst(), seeds, learn=False)
    np.testing.assert_array_equal(got, want)
