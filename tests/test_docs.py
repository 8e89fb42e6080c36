"""The documentation site covers the API and shows the tutorials' figures.

CI builds the site first (``sphinx-build -W --keep-going -b html docs <dir>``) and
points ``CTXFILTER_DOCS_HTML`` at it; without a built site these tests are skipped.
"""

from __future__ import annotations

import importlib
import os
import re
from pathlib import Path

import pytest

HTML = os.environ.get("CTXFILTER_DOCS_HTML")
pytestmark = pytest.mark.skipif(not HTML, reason="no built documentation site (set CTXFILTER_DOCS_HTML)")

# every public module whose __all__ the reference must cover
MODULES = [
    "ctxfilter", "ctxfilter.systems", "ctxfilter.plotting", "ctxfilter.errors", "ctxfilter.fitting",
    "ctxfilter.effective", "ctxfilter.dwell", "ctxfilter.dwell",
    "ctxfilter.envs", "ctxfilter.envs.foraging", "ctxfilter.envs.grasp",
    "ctxfilter.rl", "ctxfilter.rl.learners", "ctxfilter.rl.options", "ctxfilter.rl.adapters", "ctxfilter.rl.foraging",
    "ctxfilter.experiments", "ctxfilter.experiments.foraging", "ctxfilter.experiments.grasp",
    "ctxfilter.experiments.diagnostics",
]


def _inventory() -> set[str]:
    from sphinx.util.inventory import InventoryFile

    path = Path(HTML) / "objects.inv"
    with open(path, "rb") as f:
        inv = InventoryFile.load(f, "", os.path.join)
    names = set()
    for kind, entries in inv.items():
        if kind.startswith("py:"):
            names.update(entries)
    return names


def test_every_public_name_has_an_api_entry():
    names = _inventory()
    missing = []
    for mod in MODULES:
        m = importlib.import_module(mod)
        for name in getattr(m, "__all__", []):
            if name.startswith("__"):
                continue
            parts = mod.split(".")
            homes = {".".join(parts[:i] + [name]) for i in range(1, len(parts) + 1)}
            defined_in = getattr(getattr(m, name), "__module__", None)
            if isinstance(defined_in, str):
                homes.add(f"{defined_in}.{name}")
            if not homes & names:
                missing.append(f"{mod}.{name}")
    assert not missing, "not in the site's object inventory: " + ", ".join(missing)


@pytest.mark.parametrize("page", ["01_context_filter", "02_learning_the_bank", "03_foraging", "04_grasp",
                                  "05_measured_data"])
def test_tutorial_pages_show_their_figures(page):
    html = (Path(HTML) / "tutorials" / f"{page}.html").read_text(encoding="utf-8")
    images = re.findall(r"<img[^>]+src=\"[^\"]+\.(?:png|svg)\"", html)
    assert len(images) >= 1, f"{page}: no figure on the page"
    assert "Traceback" not in html
