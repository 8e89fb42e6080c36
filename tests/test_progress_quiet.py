"""Issue 13: progress bars only on a terminal; elsewhere at most plain log lines.

Every long-running entry point draws its bar through ctxfilter._progress (checked with
ast), and with stderr not a terminal (as under pytest's capture) nothing is written there.
"""

import ast
import pathlib

import numpy as np

import ctxfilter as cf
from ctxfilter._progress import LogProgress, NoBar, progress_bar

PKG = pathlib.Path(cf.__file__).parent


def test_only_the_progress_module_imports_tqdm():
    users = []
    for path in PKG.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                names = [a.name for a in node.names] + ([node.module] if isinstance(node, ast.ImportFrom) else [])
                if any(n and n.split(".")[0] == "tqdm" for n in names):
                    users.append(path.relative_to(PKG).as_posix())
    assert users == ["_progress.py"]


def test_no_bar_off_a_terminal_and_log_lines_instead(capfd):
    lines = []
    assert isinstance(progress_bar(10, True, "x"), NoBar)
    bar = progress_bar(10, None, "phase", unit="trials", log=lines.append)
    assert isinstance(bar, LogProgress)
    for _ in range(10):
        bar.update(1)
    bar.close()
    assert len(lines) == 5 and lines[-1].startswith("  phase: 10/10 trials [")
    out, err = capfd.readouterr()
    assert out == "" and err == ""


def test_long_entry_points_write_nothing_to_a_non_tty_stderr(capfd):
    from ctxfilter.rl.foraging import train_foraging
    from ctxfilter.systems import figure1
    trials = cf.sample_behavior(figure1(), n_trials=3, seed=0, progress=True)
    cf.fit_bank(trials, on_degenerate="skip")
    train_foraging("static", n_episodes=20, seed=0, progress=True)
    out, err = capfd.readouterr()
    assert err == ""


def test_composite_phase_logs_progress_lines():
    from ctxfilter.envs.grasp import GraspParams
    from ctxfilter.experiments import grasp as G
    from ctxfilter.experiments.grasp import grasp_composite
    params = GraspParams()
    ctrls = G.grasp_controllers()
    trials = G._sample(params, ctrls, 0, 4, 0, 0, False) + G._sample(params, ctrls, 1, 4, 0, 0, False)
    bank = cf.fit_bank(trials, on_degenerate="skip", min_std=1e-3)
    lines = []
    res = grasp_composite(bank, params, seed=1, n_learning=10, n_eval=4, progress=True, log=lines.append)
    assert [ln.split(":")[0] for ln in lines] == ["  learning the grasp composite"] * 5
    assert lines[-1].startswith("  learning the grasp composite: 10/10 trials")
    assert np.isfinite(res["policies"]["composite"]["mean"])
