"""The public docstrings: their Examples run, and their numpydoc form is complete.

* Every ``Examples`` section of a public module's docstrings is executed with
  :mod:`doctest` (so an example cannot rot: a changed output or a raised exception fails).
* Every public name (the ``__all__`` of the public modules, and the public methods and
  properties of public classes) passes numpydoc's validation for the checks below: a
  docstring exists, sections are known and in order, every parameter is documented and no
  undocumented one is listed, and a function that returns something has a Returns section.
  These are the same docstrings the Sphinx site renders (numpydoc would otherwise only
  print a ``UserWarning`` for a non-standard section and drop its text).
"""

from __future__ import annotations

import doctest
import importlib
import inspect
import re
import warnings

import pytest

# the public modules whose docstrings are the API reference
MODULES = [
    "ctxfilter.noise", "ctxfilter.domains", "ctxfilter.models", "ctxfilter.bank", "ctxfilter.filter",
    "ctxfilter.graph", "ctxfilter.trials", "ctxfilter.sampling", "ctxfilter.phase", "ctxfilter.systems",
    "ctxfilter.fitting", "ctxfilter.effective", "ctxfilter.dwell", "ctxfilter.errors", "ctxfilter.plotting",
    "ctxfilter.rl.learners", "ctxfilter.rl._tabular", "ctxfilter.rl.options", "ctxfilter.rl.adapters",
    "ctxfilter.rl.foraging", "ctxfilter.envs.foraging", "ctxfilter.envs.grasp",
    "ctxfilter.experiments.foraging", "ctxfilter.experiments.grasp", "ctxfilter.experiments.diagnostics",
    "ctxfilter.experiments._stats",
]

# modules whose __all__ is the public API (names are documented where they are defined)
PUBLIC = ["ctxfilter", "ctxfilter.systems", "ctxfilter.plotting", "ctxfilter.errors", "ctxfilter.fitting",
          "ctxfilter.effective", "ctxfilter.dwell", "ctxfilter.envs", "ctxfilter.rl", "ctxfilter.experiments",
          "ctxfilter.envs.foraging", "ctxfilter.envs.grasp", "ctxfilter.rl.foraging", "ctxfilter.experiments.foraging",
          "ctxfilter.experiments.grasp", "ctxfilter.experiments.diagnostics"]

# numpydoc validation codes that must not occur in a public docstring
CHECKS = {
    "GL06": "unknown section",
    "GL07": "sections in the wrong order",
    "GL08": "no docstring",
    "PR01": "a parameter is not documented",
    "PR02": "a documented parameter does not exist",
    "RT01": "no Returns section although the function returns a value",
}


def _examples():
    finder = doctest.DocTestFinder(exclude_empty=True)
    out = []
    for name in MODULES:
        mod = importlib.import_module(name)
        for test in finder.find(mod, name):
            # only the names defined in this module (not the ones it imports)
            if test.examples:
                out.append(test)
    seen, unique = set(), []
    for t in out:
        if t.name not in seen:
            seen.add(t.name)
            unique.append(t)
    return unique


EXAMPLES = _examples()


def test_there_are_examples():
    # the docstrings of the central classes carry runnable examples
    names = {t.name for t in EXAMPLES}
    for wanted in ["ctxfilter.filter.ContextFilter", "ctxfilter.filter.FilterResult",
                   "ctxfilter.models.LinearPhaseModel", "ctxfilter.bank.ModelBank"]:
        assert wanted in names, f"{wanted} has no Examples section"


@pytest.mark.parametrize("test", EXAMPLES, ids=[t.name for t in EXAMPLES])
def test_docstring_example_runs(test, tmp_path, monkeypatch):
    import matplotlib

    matplotlib.use("Agg")
    monkeypatch.chdir(tmp_path)          # an example that writes a file writes it here
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    test.globs = dict(test.globs)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        failures: list[str] = []
        runner.run(test, out=failures.append, clear_globs=True)
    assert runner.failures == 0, "".join(failures)


def _public_objects():
    seen = {}
    for modname in PUBLIC:
        mod = importlib.import_module(modname)
        for name in mod.__all__:
            if name.startswith("__"):
                continue
            obj = getattr(mod, name)
            home = getattr(obj, "__module__", None)
            if not isinstance(home, str) or not home.startswith("ctxfilter") or not (
                    inspect.isclass(obj) or inspect.isfunction(obj)):
                continue          # constants (tuples, dicts) are documented by their module
            qual = f"{home}.{obj.__qualname__}"
            seen[qual] = obj
            if inspect.isclass(obj):
                # the members the site shows: the class's own and those it inherits from
                # ctxfilter's (private) base classes
                for base in reversed(obj.__mro__):
                    if not base.__module__.startswith("ctxfilter"):
                        continue
                    for attr, value in vars(base).items():
                        if attr.startswith("_"):
                            continue
                        if inspect.isfunction(value) or isinstance(value, (property, classmethod, staticmethod)):
                            seen[f"{qual}.{attr}"] = value
    return sorted(seen)


def _only_private(message: str) -> bool:
    # a keyword reserved for the library itself (``_vertices=``) is not part of the API
    names = re.findall(r"'([^']+)'", message)
    return bool(names) and all(n.startswith("_") for n in names)


@pytest.mark.parametrize("qualname", _public_objects())
def test_public_docstring_is_complete_numpydoc(qualname):
    numpydoc_validate = pytest.importorskip("numpydoc.validate")
    with warnings.catch_warnings():
        warnings.simplefilter("error")          # numpydoc warns of an unknown section name
        result = numpydoc_validate.validate(qualname)
    bad = [f"{code} ({CHECKS[code]}): {msg}" for code, msg in result["errors"]
           if code in CHECKS and not (code == "PR01" and _only_private(msg))]
    assert not bad, f"{qualname}:\n" + "\n".join(bad)


def _docstrings():
    out = []
    for qualname in _public_objects():
        obj = pytest.importorskip("numpydoc.validate").Validator._load_obj(qualname)
        doc = (obj.fget if isinstance(obj, property) else obj).__doc__
        out.append((qualname, doc or ""))
    for name in MODULES:
        out.append((name, importlib.import_module(name).__doc__ or ""))
    return out


def test_docstrings_hold_no_control_characters():
    # a LaTeX command in a non-raw docstring loses its backslash to an escape: "\frac" becomes
    # a form feed and "rac", "\text" a tab and "ext" — the page then shows broken math
    bad = re.compile(r"[\x07\x08\x0b\x0c\t\r]")
    hits = [f"{name}: {doc[max(0, m.start() - 25):m.start() + 10]!r}"
            for name, doc in _docstrings() if (m := bad.search(doc))]
    assert not hits, "control characters in docstrings (use r-strings for LaTeX):\n" + "\n".join(hits)
