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
                    "long trajectory"):
        assert heading in text
    res = json.loads((tmp_path / "v.json").read_text())
    table = res["tables"]["figure1 | noisy | true"]
    for method in ("reset", "keep", "skip", "skip+carry", "skip + obs_noise", "filterpy MMAE", "filterpy IMM"):
        row = table[method]
        for col in ("acc@1", "acc@2", "acc@5", "acc@10", "acc_final", "mean_logp_true", "share_true_below_1e-6",
                    "us_per_model_step"):
            assert col in row
        assert 0.0 <= row["acc_final"] <= 1.0
