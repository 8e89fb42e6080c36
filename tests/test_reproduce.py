"""A small end-to-end foraging reproduction (the paper-scale run is `--full`, see README)."""

import json

import numpy as np
import pytest

from ctxfilter.__main__ import main
from ctxfilter.envs import ForagingParams
from ctxfilter.errors import CtxfilterError
from ctxfilter.experiments import summarize
from ctxfilter.experiments.foraging import SELECTION, reproduce_foraging, spread, table


def test_summarize():
    from scipy import stats

    s = summarize([0.0, 1.0, 0.5, 0.5])
    assert s["mean"] == 0.5 and s["n_trials"] == 4
    half = stats.t.ppf(0.975, 3) * np.std([0.0, 1.0, 0.5, 0.5], ddof=1) / 2
    assert s["ci95"] == pytest.approx([0.5 - half, 0.5 + half])


SMALL = dict(n_test=60, n_learning=60, eval_every=30, n_eval=20, component_episodes=3000, n_component_runs=3,
             n_calibration=30, progress=False)


@pytest.fixture(scope="module")
def small():
    """A small end-to-end run of the default (calibrated) world."""
    return reproduce_foraging("static", seed=1, **SMALL)


def test_small_reproduction_structure(small):
    r = small
    assert r["world"] == "static" and r["components"] == ["P1", "P2"] and r["composite"] == "M2"
    assert r["preset"] == "calibrated" and r["world_params"]["arena"] == ForagingParams.static().arena
    names = {"P1", "P2", "M2", "M2-first-order", "M2-tick", "M2-termination", "M2-no-context", "M2-hidden-state",
             "M2-previous-observation", "M2-observation-dwell", "oracle-search", "oracle-straight"}
    assert set(r["policies"]) == names
    for _name, p in r["policies"].items():
        assert p["n_trials"] == 60 and len(p["performance"]) == 60
        assert 0.0 <= p["mean"] <= 1.0 and p["ci95"][0] <= p["mean"] <= p["ci95"][1]
        assert all(0.0 <= x <= 1.0 for x in p["performance"])
    best = max(r["components"], key=lambda n: r["policies"][n]["mean"])
    assert r["gain"] == pytest.approx(r["policies"]["M2"]["mean"] / r["policies"][best]["mean"] - 1)
    # learning curves: evaluated before learning and after each block
    assert [row["learning_trials"] for row in r["learning_curves"]["M2"]] == [0, 30, 60]
    assert r["bank"]["n_models"] == 8 and r["bank"]["dwell_buckets"] == 4
    # the paired difference is the per-trial composite - best component on the same test trials
    diff = np.array(r["policies"]["M2"]["performance"]) - np.array(r["policies"][best]["performance"])
    assert r["paired_difference"]["mean"] == pytest.approx(diff.mean())
    assert r["paired_difference"]["ci95"] == pytest.approx(summarize(diff)["ci95"])
    assert r["paired_differences"]["M2"] == r["paired_difference"] and best not in r["paired_differences"]
    assert r["std_smaller"] == (r["policies"]["M2"]["std"] < r["policies"][best]["std"])
    d = r["diagnostics"]
    assert set(d) >= {"disagreement", "context", "selector_gain", "oracle_gain"}
    assert d["selector_gain"]["hidden_state"] == pytest.approx(
        r["policies"]["M2-hidden-state"]["mean"] / r["policies"][best]["mean"] - 1)
    for cname in ("P1", "P2"):
        for kind in ("dwell", "first-order"):
            v = d["context"][cname][kind]
            assert set(v) >= {"info_bits", "info_bits_previous_obs", "info_bits_dwell", "symbol_function_share",
                              "restarts_per_trial", "empty_context_share"}
    assert 0.0 <= d["disagreement"]["mirror_merged"] <= d["disagreement"]["raw"] <= 1.0
    # the oracles are the stated upper references
    assert r["policies"]["oracle-search"]["mean"] >= r["policies"][best]["mean"]
    text = table(r)
    assert "M2-no-context" in text and "gain of M2" in text and "oracle-search" in text
    assert text.index("go / no-go diagnostics") < text.index("M2-first-order")
    json.dumps(r)   # JSON-ready


def test_components_are_selected_by_the_protocol_rule(small):
    sel = small["selection"]
    assert sel["n_runs"] == 3 and sel["n_calibration_trials"] == 30
    for name, (alg, target) in SELECTION["static"].items():
        v = sel["selected"][name]
        means = sel["population"][alg]["calibration_means"]
        assert v["learner"] == alg and v["target"] == target and v["calibration_mean"] == means[v["run"]]
        assert abs(means[v["run"]] - target) == min(abs(m - target) for m in means)


def test_the_protocol_declares_the_default_world():
    """docs/foraging_protocol.md §6 declares the calibrated world; it is the one the default world uses."""
    import pathlib
    import re

    text = (pathlib.Path(__file__).parent.parent / "docs" / "foraging_protocol.md").read_text(encoding="utf-8")
    block = re.search(r"```text\ndeclared world parameters\n(.*?)```", text, re.S)
    assert block, "the protocol has no declared-parameters block"
    declared = {}
    for line in block.group(1).strip().splitlines():
        key, value = (x.strip() for x in line.split("="))
        declared[key] = float(value)
    worlds = {"static": ForagingParams.static(), "dynamic": ForagingParams.dynamic()}
    assert {k.split(".")[0] for k in declared} == set(worlds)
    for key, value in declared.items():
        world, field = key.split(".")
        assert float(getattr(worlds[world], field)) == value, key
    # every parameter the protocol may calibrate is declared, for both worlds
    for world in worlds:
        for field in ("arena", "perception", "n_prey", "energy_start", "energy_max", "energy_per_value",
                      "cost_turn", "cost_hop", "cost_strike", "cost_rest", "max_steps"):
            assert f"{world}.{field}" in declared


def test_same_seed_same_result(small):
    again = reproduce_foraging("static", seed=1, **SMALL)
    assert again["policies"]["M2"]["performance"] == small["policies"]["M2"]["performance"]
    assert again["gain"] == small["gain"]


def test_spread(small):
    sp = spread([small, small])
    assert sp["M2"]["std_of_means"] == 0.0 and sp["gain"]["mean"] == pytest.approx(small["gain"])
    pd = sp["paired_difference"]
    assert pd["mean"] == pytest.approx(small["paired_difference"]["mean"]) and pd["std"] == 0.0
    assert pd["seeds_above_zero"] == 2 * (small["paired_difference"]["ci95"][0] > 0)


def test_cli_writes_json_and_figures(tmp_path, capsys):
    out = tmp_path / "rep"
    js = tmp_path / "r.json"
    code = main(["reproduce", "foraging", "--world", "dynamic", "--seed", "2", "--out", str(out), "--json", str(js),
                 "--n-test", "40", "--n-learning", "30", "--component-episodes", "3000", "--model-trials", "2",
                 "--component-runs", "2", "--n-calibration", "20", "--no-progress"])
    assert code == 0
    data = json.loads(js.read_text())
    assert data["world"] == "dynamic" and data["composite"] == "M4" and data["components"] == ["P3", "P4"]
    for name in ("P3", "P4", "M4", "M4-first-order", "M4-tick", "M4-termination", "M4-no-context", "oracle-search"):
        p = data["policies"][name]
        assert set(p) >= {"mean", "ci95", "std", "n_trials"}
    assert "gain" in data and set(data["paired_difference"]) >= {"mean", "ci95"} and "diagnostics" in data
    assert data["bank"]["trials_per_controller"] == 2 and data["bank"]["n_models"] == 4
    assert (out / "foraging_dynamic_learning_curve.png").stat().st_size > 1000
    assert (out / "foraging_dynamic_histograms.png").stat().st_size > 1000
    out = capsys.readouterr().out
    assert "gain of M4 over the best component" in out
    assert out.index("go / no-go diagnostics") < out.index("M4-first-order: mean")


def test_cli_diagnose_adds_the_references_and_the_information(tmp_path, capsys):
    js = tmp_path / "d.json"
    code = main(["reproduce", "foraging", "--world", "static", "--seed", "3", "--out", str(tmp_path / "d"),
                 "--json", str(js), "--n-test", "30", "--n-learning", "20", "--component-episodes", "2000",
                 "--component-runs", "2", "--n-calibration", "20", "--preset", "v1", "--diagnose", "--no-progress"])
    assert code == 0
    data = json.loads(js.read_text())
    assert data["preset"] == "v1" and data["world_params"]["arena"] == 20.0      # the first reconstruction
    for name in ("M2-hidden-state", "M2-previous-observation", "M2-observation-dwell"):
        assert data["policies"][name]["n_trials"] == 30 and "diagnostic" in data["variants"][name]
    ci = data["context_information"]
    assert set(ci) == {"P1", "P2"}
    for v in ci.values():
        assert v["H_h_given_obs"] < v["H_h"] and v["info_bits"] == pytest.approx(v["H_h_given_obs"]
                                                                                 - v["H_h_given_obs_context"])
    out = capsys.readouterr().out
    assert "go / no-go diagnostics" in out and "removed by the context" in out and "M2-hidden-state" in out


def test_cli_full_reports_the_spread_across_seeds(tmp_path, capsys):
    js = tmp_path / "full.json"
    code = main(["reproduce", "foraging", "--full", "--seeds", "2", "--out", str(tmp_path / "f"), "--json", str(js),
                 "--n-test", "30", "--n-learning", "20", "--component-episodes", "2000", "--component-runs", "2",
                 "--n-calibration", "20", "--no-progress"])
    assert code == 0
    data = json.loads(js.read_text())
    assert set(data["spread"]["paired_difference"]) >= {"mean", "ci95", "values"}
    assert data["paired_difference"] == data["runs"][0]["paired_difference"]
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


def test_constant_schedules_are_accepted_and_bad_ones_named():
    # alpha / epsilon are documented as "float or (start, end)"; a float used to fail with a TypeError
    # deep inside the learner set-up, after the component populations had been trained
    with pytest.raises(CtxfilterError, match="'alpha'"):
        reproduce_foraging("static", alpha="fast", **SMALL)
    with pytest.raises(CtxfilterError, match="'epsilon'"):
        reproduce_foraging("static", epsilon=(0.2, 1.5), **SMALL)
    tiny = dict(SMALL, n_test=4, n_learning=4, eval_every=2, n_eval=2, component_episodes=20, n_calibration=4)
    const = reproduce_foraging("static", seed=3, alpha=0.05, epsilon=0.1, diagnose=False, **tiny)
    pair = reproduce_foraging("static", seed=3, alpha=(0.05, 0.05), epsilon=(0.1, 0.1), diagnose=False, **tiny)
    assert const["settings"]["alpha"] == [0.05, 0.05]
    assert const["policies"] == pair["policies"]


def test_summarize_names_itself_and_an_empty_sample_is_undefined():
    """Review 11 #7d: the error named summarize_performance; an empty sample had std 0.0 beside a NaN mean."""
    with pytest.raises(CtxfilterError, match="of summarize must be finite"):
        summarize([0.1, float("nan")])
    s = summarize([])
    assert s["n_trials"] == 0 and all(np.isnan(v) for v in (s["mean"], s["std"], *s["ci95"]))
