"""The benchmark script keeps working (it prints a table; timings are never asserted)."""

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
