"""The command line: ``python -m ctxfilter demo`` and ``main(argv)``."""

from __future__ import annotations

import re
import subprocess
import sys

import pytest

from ctxfilter.__main__ import main


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    """One small demo run shared by the tests: (exit code, stdout, out dir)."""
    out = tmp_path_factory.mktemp("demo")
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(["demo", "--trials", "30", "--out", out])
    return code, buf.getvalue(), out


def test_demo_exit_code(demo):
    code, _, _ = demo
    assert code == 0


def test_demo_writes_figures_and_dot(demo):
    _, text, out = demo
    for name in ("phase_portrait.png", "context_graph.png", "context_graph.dot"):
        path = out / name
        assert path.is_file(), f"{name} was not written"
        assert path.stat().st_size > 0, f"{name} is empty"
        assert str(path.resolve()) in text, f"the path of {name} is not printed"
    for name in ("phase_portrait.png", "context_graph.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", f"{name} is not a PNG"
    dot = (out / "context_graph.dot").read_text(encoding="utf-8")
    assert dot.startswith("digraph") and "cluster_0" in dot and "cluster_1" in dot


def test_demo_prints_context_sets_of_both_policies(demo):
    _, text, _ = demo
    for p in (0, 1):
        # the diagram (ContextGraph.summary) and the per-policy count line
        assert re.search(rf"^policy {p}: \d+ context sets, \d+ attractors$", text, re.M), text
        m = re.search(rf"^policy {p} \(.*?\): (\d+) context sets over (\d+) models; final context set == "
                      rf"\{{model of the true mode\}} in (\d+)/(\d+) trials", text, re.M)
        assert m, f"no summary line for policy {p}:\n{text}"
        n_sets, n_models, exact, n = map(int, m.groups())
        assert n == 30
        assert n_sets >= 1 and n_models >= 1 and 0 <= exact <= n
    # the demo fits its bank from sampled trials and says how many models it found
    m = re.search(r"fitted from (\d+) sampled trials .*: (\d+) models", text)
    assert m and int(m.group(1)) == 60 and int(m.group(2)) >= 2, text
    assert "held-out trials explained by the fitted bank" in text
    # fitted models are named after the true mode of their trials, e.g. "{A', B'}" and "{I'}"
    assert re.search(r"\{[A-E]'(, [A-E]')*\}", text)
    assert re.search(r"\{(I{1,3}|IV)'(, (I{1,3}|IV)')*\}", text)


def test_demo_is_reproducible(tmp_path, capsys):
    assert main(["demo", "--trials", "5", "--seed", "3", "--out", tmp_path / "a"]) == 0
    first = capsys.readouterr().out
    assert main(["demo", "--trials", "5", "--seed", "3", "--out", tmp_path / "b"]) == 0
    second = capsys.readouterr().out

    def strip(s):   # paths and timings differ
        return [ln for ln in s.splitlines() if not ln.startswith(("wrote ", "done in "))]

    assert strip(first) == strip(second)
    assert (tmp_path / "a" / "context_graph.dot").read_text() == (tmp_path / "b" / "context_graph.dot").read_text()


def test_usage_errors_return_2(capsys, tmp_path):
    assert main([]) == 2
    assert main(["demo", "--trials", "0", "--out", tmp_path]) == 2
    assert main(["demo", "--trials", "many"]) == 2
    assert main(["no-such-command"]) == 2
    err = capsys.readouterr().err
    assert "positive integer" in err and "invalid choice" in err
    assert not list(tmp_path.iterdir()), "a usage error must not write files"


def test_help_returns_0(capsys):
    assert main(["--help"]) == 0
    assert "demo" in capsys.readouterr().out
    assert main(["demo", "--help"]) == 0
    assert "--trials" in capsys.readouterr().out


def test_python_dash_m(tmp_path):
    """``python -m ctxfilter demo`` works as a program (own process, headless)."""
    proc = subprocess.run([sys.executable, "-W", "error", "-m", "ctxfilter", "demo", "--trials", "10",
                           "--out", str(tmp_path)], capture_output=True, text=True, timeout=120,
                          env={**_clean_env(), "MPLBACKEND": ""})
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == "", proc.stderr
    assert "policy 0" in proc.stdout and "policy 1" in proc.stdout
    assert (tmp_path / "phase_portrait.png").stat().st_size > 0


def _clean_env():
    import os

    env = dict(os.environ)
    env.pop("DISPLAY", None)
    env.pop("WAYLAND_DISPLAY", None)
    return env


def test_each_experiment_has_its_own_help(capsys):
    """Review 11 #13: `reproduce foraging --help` listed the grasp options too (and the reverse)."""
    assert main(["reproduce", "foraging", "--help"]) == 0
    foraging = capsys.readouterr().out
    assert main(["reproduce", "grasp", "--help"]) == 0
    grasp = capsys.readouterr().out
    assert main(["reproduce", "--help"]) == 0
    both = capsys.readouterr().out
    def listed(text):          # the options of the help's option list (not mentions in other options' texts)
        return set(re.findall(r"^  (--[a-z-]+)", text, flags=re.M))

    assert {"--world", "--preset", "--component-runs"} <= listed(foraging)
    assert not listed(foraging) & {"--composite", "--composite-bank", "--noise-scale", "--bound"}
    assert {"--composite", "--bound", "--noise-scale"} <= listed(grasp)
    assert not listed(grasp) & {"--world", "--preset", "--diagnose", "--component-runs"}
    assert {"--seed", "--full", "--n-test", "--json"} <= listed(foraging) & listed(grasp)
    assert "foraging" in both and "grasp" in both
    # a hidden option of the other experiment is still parsed, and refused with the clear message
    assert main(["reproduce", "foraging", "--composite", "--no-progress"]) == 2
    assert "--composite applies to the grasp experiment only" in capsys.readouterr().err
    assert main(["reproduce"]) == 2 and "EXPERIMENT" in capsys.readouterr().err
    # review 13 #6: --composite-bank on foraging was hidden from its help but silently ignored
    assert main(["reproduce", "foraging", "--composite-bank", "baseline", "--no-progress"]) == 2
    assert "--composite-bank applies to the grasp experiment only" in capsys.readouterr().err
    # review 13 #7: options before the experiment (the order before the sub-commands) get the order to use
    assert main(["reproduce", "--seed", "1", "grasp"]) == 2
    assert "options go after the experiment: ctxfilter reproduce grasp --seed 1" in capsys.readouterr().err
    # review 13 #8: a shared option's help describes this experiment only
    for text, other in ((foraging, "grasp"), (grasp, "foraging")):
        for opt in ("--n-test", "--n-calibration", "--n-learning", "--model-trials"):
            described = text.split(f"  {opt} N")[1].split("\n  --")[0]
            assert other not in described, (opt, described)
