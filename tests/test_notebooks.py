"""The tutorial notebooks run without errors or warnings, and each .ipynb matches its .py.

The percent script (``notebooks/*.py``) is the source of truth: it is read with
jupytext and executed with nbclient in a real IPython kernel.  The kernel is started
from a kernelspec written to a temporary folder that names *this* interpreter
(``sys.executable``), so whatever kernelspecs the machine has installed, the notebook
runs with the same environment as the tests.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import pytest

jupytext = pytest.importorskip("jupytext")
nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
pytest.importorskip("ipykernel")

NOTEBOOKS = Path(__file__).resolve().parent.parent / "notebooks"
SCRIPTS = sorted(NOTEBOOKS.glob("*.py"))
TIMEOUT = 120        # seconds per cell


def _ids(paths):
    return [p.stem for p in paths]


def test_the_tutorial_exists():
    assert (NOTEBOOKS / "01_context_filter.py").is_file()
    assert (NOTEBOOKS / "01_context_filter.ipynb").is_file()


KERNEL_NAME = "ctxfilter-tests"


def _install_kernelspec(tmp_path, monkeypatch):
    """A kernelspec that runs ipykernel under the current interpreter, first on JUPYTER_PATH."""
    share = tmp_path / "jupyter"
    spec_dir = share / "kernels" / KERNEL_NAME
    spec_dir.mkdir(parents=True)
    (spec_dir / "kernel.json").write_text(json.dumps({
        "argv": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
        "display_name": "ctxfilter tests",
        "language": "python",
    }))
    old = os.environ.get("JUPYTER_PATH")
    monkeypatch.setenv("JUPYTER_PATH", str(share) + (os.pathsep + old if old else ""))


@pytest.mark.parametrize("script", SCRIPTS, ids=_ids(SCRIPTS))
def test_notebook_executes(script, tmp_path, monkeypatch):
    nb = jupytext.read(script)
    assert any(c.cell_type == "code" for c in nb.cells), "no code cells: not a percent script?"
    # the kernel inherits the environment: draw inline (images in the outputs) even when
    # the test run itself was started with e.g. MPLBACKEND=Agg
    monkeypatch.setenv("MPLBACKEND", "module://matplotlib_inline.backend_inline")
    _install_kernelspec(tmp_path, monkeypatch)
    # a first cell proves which interpreter runs the kernel
    nb.cells.insert(0, nbformat.v4.new_code_cell("import sys; print('KERNEL:' + sys.executable)"))
    client = nbclient.NotebookClient(nb, kernel_name=KERNEL_NAME, timeout=TIMEOUT, allow_errors=False,
                                     resources={"metadata": {"path": str(script.parent)}})
    try:
        client.execute()
    except nbclient.exceptions.CellExecutionError as exc:   # pragma: no cover - shown on failure
        pytest.fail(f"{script.name} failed:\n{exc}")
    # no cell may report an error or write to stderr (warnings land there)
    problems = []
    n_images = 0
    for i, cell in enumerate(nb.cells):
        if cell.cell_type != "code":
            continue
        for out in cell.get("outputs", []):
            if out.output_type == "error":
                problems.append(f"cell {i}: {out.ename}: {out.evalue}")
            elif out.output_type == "stream" and out.name == "stderr" and out.text.strip():
                problems.append(f"cell {i} wrote to stderr:\n{out.text}")
            elif out.output_type in ("display_data", "execute_result") and "image/png" in out.get("data", {}):
                n_images += 1
    assert not problems, "\n".join(problems)
    first = "".join(out.get("text", "") for out in nb.cells[0].outputs)
    assert first.strip() == "KERNEL:" + sys.executable, f"the kernel ran under another interpreter: {first!r}"
    if script.stem == "01_context_filter":
        # the hand-built bank + beliefs, beliefs of one trial, phase portraits, context graph
        assert n_images >= 4, f"expected at least 4 figures, got {n_images}"
        text = "".join(out.get("text", "") for c in nb.cells if c.cell_type == "code"
                       for out in c.get("outputs", []) if out.output_type == "stream")
        assert "K={slow, fast, plateau}" in text      # the step-by-step run starts with every model
        assert "identical filter results: True" in text
    if script.stem == "05_measured_data":
        # the trajectory, the beliefs with and without obs_noise, the glitch, the accuracy curves
        assert n_images >= 4, f"expected at least 4 figures, got {n_images}"
        text = "".join(out.get("text", "") for c in nb.cells if c.cell_type == "code"
                       for out in c.get("outputs", []) if out.output_type == "stream")
        assert "the filter runs on these models: True" in text      # ContextFilter(obs_noise=V) == effective_bank
        assert "carry changes the context sets: False" in text      # carry changes beliefs only


@pytest.mark.parametrize("script", SCRIPTS, ids=_ids(SCRIPTS))
def test_ipynb_in_sync_with_script(script):
    ipynb = script.with_suffix(".ipynb")
    assert ipynb.is_file(), f"{ipynb.name} is missing: run `jupytext --to ipynb {script.name}`"
    from_py = jupytext.read(script)
    stored = nbformat.read(ipynb, as_version=4)
    nbformat.validate(stored)

    def cells(nb):
        return [(c.cell_type, c.source.strip()) for c in nb.cells]

    a, b = cells(from_py), cells(stored)
    assert len(a) == len(b), (f"{ipynb.name} has {len(b)} cells, {script.name} {len(a)}: "
                              f"run `jupytext --to ipynb {script.name}`")
    for i, (x, y) in enumerate(zip(a, b)):
        assert x == y, f"cell {i} differs between {script.name} and {ipynb.name}: run `jupytext --to ipynb {script.name}`"
    for i, c in enumerate(stored.cells):
        if c.cell_type == "code":
            assert not c.get("outputs") and c.get("execution_count") is None, \
                f"{ipynb.name} cell {i} holds outputs: store notebooks without outputs"


def test_notebooks_are_paired_percent_scripts():
    for script in SCRIPTS:
        head = script.read_text(encoding="utf-8").splitlines()[:12]
        assert "#       format_name: percent" in head, f"{script.name} lacks the jupytext percent header"
        assert any("formats: ipynb,py:percent" in line for line in head), f"{script.name} is not paired with an ipynb"


if os.environ.get("CTXFILTER_SKIP_NOTEBOOKS"):      # pragma: no cover - opt-out for quick local runs
    pytestmark = pytest.mark.skip(reason="CTXFILTER_SKIP_NOTEBOOKS is set")
