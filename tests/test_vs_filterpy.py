"""The filterpy comparison keeps working: --quick runs in CI and prints every table (numbers never asserted)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

pytest.importorskip("filterpy")


def test_vs_filterpy_quick_runs(tmp_path):
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "vs_filterpy.py"), "--quick",
                          "--json", str(tmp_path / "v.json")], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    text = out.stdout
    for heading in ("figure1 | exact | true", "figure1 | noisy | true", "4d-8mode | noisy | fitted",
                    "filterpy MMAE", "filterpy IMM", "skip + obs_noise", "outlier probe", "paired differences",
                    "fitted (greedy=False, jackknife=policy)", "reset - true bank reset", "### speed: figure1",
                    "### speed: 4d-8mode"):
        assert heading in text
    res = json.loads((tmp_path / "v.json").read_text())
    table = res["tables"]["figure1 | noisy | true"]
    for method in ("reset", "keep", "skip", "skip+carry", "skip + obs_noise", "filterpy MMAE", "filterpy IMM"):
        row = table[method]
        for col in ("acc@1", "acc@2", "acc@5", "acc@10", "acc_final", "mean_logp_true", "share_true_below_1e-6",
                    "us_per_model_step"):
            assert col in row
        assert 0.0 <= row["acc_final"] <= 1.0
    # speed: both ctxfilter paths (per-trajectory run() and filter_batch) on short and on long trajectories, and the
    # peers on both, per model-step of the policy's models
    for sname in ("figure1", "4d-8mode"):
        rows = res["speed"][sname]["rows"]
        for length in ("short", "long"):
            for path in ("ctxfilter run() per trajectory, reset", "ctxfilter run() per trajectory, skip + obs_noise",
                         "ctxfilter filter_batch (1 thread), reset", "ctxfilter filter_batch (1 thread), reset, fields read",
                         "ctxfilter run() per trajectory, reset, fields read", "filterpy MMAE", "filterpy IMM"):
                assert rows[f"{path} | {length}"]["us_per_model_step"] > 0
    assert len(table["reset"]["acc_final_per_seed"]) == 1


def test_vs_filterpy_subsets(tmp_path):
    """--systems/--data/--banks/--no-peers/--no-probe/--no-speed select what runs; unknown names are refused."""
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "vs_filterpy.py"), "--quick", "--systems",
                          "4d-8mode", "--data", "exact", "--banks", "true,jackknife-policy", "--no-peers",
                          "--no-probe", "--no-speed", "--json", str(tmp_path / "s.json")],
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    res = json.loads((tmp_path / "s.json").read_text())
    assert sorted(res["tables"]) == ["4d-8mode | exact | fitted (greedy=False, jackknife=policy)",
                                     "4d-8mode | exact | true"]
    assert "filterpy MMAE" not in res["tables"]["4d-8mode | exact | true"]
    assert res["speed"] == {} and res["outlier"] == {}
    assert "4d-8mode | exact | fitted (greedy=False, jackknife=policy) | reset - true bank reset" in res["paired"]
    bad = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "vs_filterpy.py"), "--banks", "nope"],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode != 0 and "unknown bank" in bad.stderr
