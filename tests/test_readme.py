"""The README's commands and example stay true."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
README = (ROOT / "README.md").read_text(encoding="utf-8")


def test_quick_start_commands_and_ci_agree():
    blocks = re.findall(r"```bash\n(.*?)```", README, re.S)
    assert len(blocks) >= 2
    install_and_run, tests = blocks[0].strip(), blocks[1].strip()
    assert 'pip install -e ".[envs,plot]"' in install_and_run      # the wings the reproduction needs
    assert install_and_run.endswith("python -m ctxfilter reproduce foraging --world static")
    assert "python -m ctxfilter demo" in README
    test_command = tests.split("&&")[-1].strip()
    assert test_command == "python -m pytest -q"
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    assert re.search(rf"^{re.escape(test_command)}\s*$", ci, re.M), ".ci/run must call the README's test command"
    extras = re.search(r'pip install -e "\.\[([^\]]*)\]"', tests).group(1)
    assert f'-e ".[{extras}]"' in ci


def test_usage_example_runs(tmp_path, monkeypatch):
    import matplotlib

    matplotlib.use("Agg")
    monkeypatch.chdir(tmp_path)
    code = re.findall(r"```python\n(.*?)```", README, re.S)[0]
    namespace = {}
    exec(compile(code, "README.md", "exec"), namespace)
    assert (tmp_path / "bank.npz").exists()
    assert namespace["f"].context == frozenset({0})
