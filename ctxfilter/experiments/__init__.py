"""The experiments wing: the paper's reproductions and their diagnostics.

* :mod:`ctxfilter.experiments.foraging` — :func:`reproduce_foraging` (paper §4.1–4.2),
  its table, spread over seeds and figures;
* :mod:`ctxfilter.experiments.grasp` — :func:`reproduce_grasp` and
  :func:`grasp_composite` (§4.3 and its extension);
* :mod:`ctxfilter.experiments.diagnostics` — where a foraging composite could gain
  (hidden-state selectors, the information a context carries);
* :func:`summarize`, :func:`wilson_interval`, :func:`paired_difference` — the intervals
  every table reports.

Needs the ``[envs]`` extra (gymnasium, pymunk) and, for figures, ``[plot]``.
"""

from __future__ import annotations

from ._stats import paired_difference, summarize, wilson_interval
from .foraging import reproduce_foraging
from .grasp import grasp_composite, reproduce_grasp

__all__ = ["reproduce_foraging", "reproduce_grasp", "grasp_composite", "summarize", "wilson_interval",
           "paired_difference"]
