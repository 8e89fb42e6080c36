"""Sphinx configuration of the ctxfilter documentation site.

Build (from the repository root, after ``pip install -e ".[docs]"``)::

    sphinx-build -W --keep-going -b html docs docs/_build/html

The tutorials are the jupytext percent scripts in ``notebooks/``: they are copied
into ``docs/tutorials/`` when the build starts and executed by myst-nb, so the pages
show the outputs and figures of this very build.
"""

from __future__ import annotations

import os
import shutil
import sys
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
# the notebook kernels inherit this environment: draw inline, so that every figure lands on
# its tutorial page (with "Agg" the figures would be drawn nowhere)
os.environ["MPLBACKEND"] = "module://matplotlib_inline.backend_inline"

import ctxfilter  # noqa: E402

# numpydoc reports a docstring it cannot render in full (a section name it does not know,
# whose text it then drops; a section underline of the wrong length) with a Python
# UserWarning, which Sphinx's -W does not see: make it an error that stops the build and
# names the docstring (tests/test_docstrings.py checks the same without a build).
warnings.filterwarnings("error", message=r"(Unknown section|potentially wrong underline length)",
                        category=UserWarning)

project = "ctxfilter"
author = "ctxfilter developers"
copyright = "2026, ctxfilter developers"
release = ctxfilter.__version__
version = release

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "numpydoc",
    "myst_nb",
]

# --------------------------------------------------------------------------- sources
source_suffix = {".rst": "restructuredtext", ".md": "myst-nb", ".py": "myst-nb"}
nb_custom_formats = {".py": ["jupytext.reads", {"fmt": "py:percent"}]}
exclude_patterns = ["_build", "**.ipynb_checkpoints", "tutorials/*.ipynb", "conf.py", "_templates"]
templates_path = ["_templates"]
myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence", "deflist"]
myst_heading_anchors = 3
suppress_warnings = ["myst.header"]        # the Markdown pages start at "##" under a title

# --------------------------------------------------------------------------- notebooks
nb_execution_mode = os.environ.get("CTXFILTER_DOCS_EXECUTE", "force")
nb_execution_timeout = 600
nb_execution_raise_on_error = True
nb_execution_show_tb = True
nb_merge_streams = True

# --------------------------------------------------------------------------- API pages
autosummary_generate = True
autodoc_typehints = "none"                 # numpydoc's Parameters sections carry the types
autodoc_default_options = {"members": True, "show-inheritance": True}
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False
add_module_names = False

# Every cross-reference to *our* names must resolve (nitpicky); this machine cannot
# download the intersphinx inventories of numpy, scipy, gymnasium or matplotlib, so
# references to those projects are listed here instead of silently failing.
nitpicky = True
nitpick_ignore_regex = [
    (r"py:.*", r"(numpy|np|scipy|gymnasium|gym|matplotlib|filterpy|numba|pymunk|concurrent|dask|tqdm)(\..*)?"),
    (r"py:.*", r"(int|float|str|bool|dict|list|tuple|set|frozenset|object|callable|type|None|bytes)"),
    (r"py:.*", r"(os\.PathLike|pathlib\..*|typing\..*|collections\..*|numbers\..*|Ellipsis)"),
    # private base classes (shown by show-inheritance) are not part of the API
    (r"py:class", r".*\._[A-Za-z].*"),
]
# gymnasium's Env attributes, named by the docstrings our envs inherit from gymnasium
nitpick_ignore_regex.append((r"py:(attr|meth)", r"(env|observation_space|action_space|render_mode|metadata|"
                                                r"np_random_seed|np_random|spec|unwrapped|close|render)"))

# --------------------------------------------------------------------------- HTML
html_theme = "pydata_sphinx_theme"
html_title = f"ctxfilter {release}"
html_theme_options = {
    "navigation_with_keys": False,
    "header_links_before_dropdown": 4,
    "show_toc_level": 2,
    "secondary_sidebar_items": ["page-toc"],
    "footer_start": ["copyright"],
    "footer_end": ["sphinx-version"],
}
html_context = {"default_mode": "light"}


def _copy_tutorials(app):
    """notebooks/*.py -> docs/tutorials/ (the percent scripts are the source of truth)."""
    src = ROOT / "notebooks"
    dst = Path(app.srcdir) / "tutorials"
    dst.mkdir(exist_ok=True)
    for script in sorted(src.glob("*.py")):
        shutil.copy2(script, dst / script.name)


def _resolve_reexport(app, env, node, contnode):
    """Resolve a reference to one of *our* names by where it is documented.

    Public names are documented where users import them (``ctxfilter.ContextFilter``,
    ``ctxfilter.rl.run_options``), while docstrings live in the defining modules and say
    ``run_options`` or ``ContextFilter``.  A reference that Sphinx cannot resolve is
    matched by its last name against the documented ``ctxfilter`` objects, preferring the
    one that shares the longest module prefix with where the reference stands; an
    ambiguous or unknown name stays unresolved (and fails the nitpicky build).
    """
    if node.get("refdomain") != "py":
        return None
    target = node["reftarget"].lstrip(".~")
    if target.startswith(("numpy", "scipy", "gymnasium", "matplotlib")):
        return None
    here = node.get("py:module") or ""
    domain = env.get_domain("py")
    parts = target.split(".")
    wanted = [p for p in (".".join(parts[-2:]) if len(parts) > 1 else None, parts[-1]) if p]
    for tail in wanted:
        cands = [name for name in domain.objects if name.startswith("ctxfilter.") and
                 (name == tail or name.endswith("." + tail))]
        if not cands:
            continue

        def score(name):
            common = 0
            for a, b in zip(name.split("."), here.split(".")):
                if a != b:
                    break
                common += 1
            return (common, -len(name))

        cands.sort(key=score, reverse=True)
        if len(cands) > 1 and score(cands[0]) == score(cands[1]):
            return None
        obj = domain.objects[cands[0]]
        from sphinx.util.nodes import make_refnode

        return make_refnode(app.builder, node["refdoc"], obj.docname, obj.node_id, contnode, cands[0])
    return None


def setup(app):
    app.connect("builder-inited", _copy_tutorials)
    app.connect("missing-reference", _resolve_reexport)
