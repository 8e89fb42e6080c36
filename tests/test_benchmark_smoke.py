"""The benchmark script keeps working (it prints a table; timings are never asserted)."""

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_benchmark_quick_runs(tmp_path):
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "filter_throughput.py"), "--quick",
                          "--json", str(tmp_path / "b.json")], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    text = out.stdout
    for heading in ("ContextFilter.update", "ContextFilter.run", "filter_batch", "filterpy", "targets"):
        assert heading in text
    assert "OK" in text                        # the worst-case checks (every model alive) held
    assert (tmp_path / "b.json").stat().st_size > 100


def test_window_cost_benchmark_quick_runs(tmp_path):
    """benchmarks/window_cost.py --quick: the cost table (this checkout) and the accuracy check against exact sums
    (its own assertions: same sets and windows as the exact twin) run; no timing is asserted."""
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "window_cost.py"), "--quick",
                          "--json", str(tmp_path / "w.json")], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    assert "update@" in out.stdout and "worst error" in out.stdout
    assert (tmp_path / "w.json").stat().st_size > 100


def test_percall_floor_runs(tmp_path):
    """benchmarks/percall_floor.py (review 18 #7): its layers run against this checkout's run() internals (the
    kernel's entry point and buffer layout) and write their JSON; no timing is asserted."""
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "percall_floor.py"), "--rounds", "1",
                          "--json", str(tmp_path / "f.json")], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    for row in ("kernel, buffers reused", "+ its fields as views", "run(), every field read",
                "filter_batch, every field read"):
        assert row in out.stdout
    got = json.loads((tmp_path / "f.json").read_text())
    assert len(got["us_per_trajectory"]) == 9 and all(v > 0 for v in got["us_per_trajectory"].values())
