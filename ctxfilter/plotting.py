r"""Matplotlib helpers: phase portraits with model domains, beliefs over time.

Only two-dimensional phase spaces (the paper's ``(ε, ε̇)`` plane) can be drawn as
portraits; other dimensions raise :class:`~ctxfilter.ValidationError` (a
``ValueError``).

matplotlib (the ``[plot]`` extra) is imported on first use, so ``import ctxfilter``
never needs it.  When no display is available (Linux without ``DISPLAY`` /
``WAYLAND_DISPLAY``), no backend was chosen (``MPLBACKEND`` unset) and pyplot is not
yet imported, the first helper that needs pyplot selects the non-interactive ``"Agg"``
backend.  Every helper takes an optional ``ax``; pass one to draw into your own figure
(no pyplot involved then).

Colours are consistent across helpers: model ``k`` of a policy gets the same colour in
:func:`plot_phase_portrait` (domain, trajectories of that true mode) and
:func:`plot_beliefs` (its belief), see :func:`model_colors`.
"""

from __future__ import annotations

import importlib
import warnings
from collections.abc import Iterable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from . import _validate as V
from ._mpl import matplotlib, new_axes, pyplot
from ._optional import require
from .bank import ModelBank
from .domains import Box, Domain, Ellipsoid, Polytope
from .errors import ParameterTypeError, ValidationError
from .filter import FilterResult
from .trials import Trial

__all__ = [
    "model_colors",
    "polytope_vertices",
    "domain_patch",
    "plot_domains",
    "plot_trajectories",
    "plot_phase_portrait",
    "plot_phase_portraits",
    "plot_beliefs",
]

EPS_LABEL = r"$\varepsilon$"
EPS_DOT_LABEL = r"$\dot{\varepsilon}$"


# ----------------------------------------------------------------------------- plumbing

def _check_bank(bank, owner: str, *, planar: bool = True) -> ModelBank:
    if not isinstance(bank, ModelBank):
        raise ParameterTypeError(f"The 'bank' parameter of {owner} must be a ModelBank; got {type(bank).__name__}.")
    if planar and (bank.kind != "linear" or bank.dim != 2):
        what = f"d={bank.dim}" if bank.kind == "linear" else f"symbol models (S={bank.n_symbols})"
        raise ValidationError(f"{owner} draws 2-D phase portraits only; the bank holds {what}.")
    return bank


def model_colors(bank: ModelBank, policy: int | None = None) -> dict:
    """Colour of each model (tab10 by position within its policy).

    Parameters
    ----------
    bank : ModelBank
        The bank.
    policy : int, optional
        Only that policy's models (default: all).

    Returns
    -------
    dict
        Model index -> RGBA tuple.
    """
    bank = _check_bank(bank, "model_colors", planar=False)
    cmap = matplotlib("model_colors").colormaps["tab10"]
    out = {}
    for p in bank.policies if policy is None else [bank.check_policy(policy, "model_colors")]:
        for j, k in enumerate(bank.indices(p).tolist()):
            out[int(k)] = cmap(j % 10)
    return out


# ----------------------------------------------------------------------------- geometry

def polytope_vertices(H: ArrayLike, h: ArrayLike, clip: tuple[ArrayLike, ArrayLike] | None = None) -> np.ndarray:
    """Vertices of the 2-D polygon ``{y : H y <= h}`` in counter-clockwise order.

    Every pair of facet lines is intersected and the feasible intersection points are
    kept.

    Parameters
    ----------
    H : array_like, shape (m, 2)
        Facet normals.
    h : array_like, shape (m,)
        Offsets.
    clip : tuple of array_like, shape (2,), optional
        ``(lo, hi)``: intersect the polygon with that box first, which makes unbounded
        polytopes drawable.

    Returns
    -------
    numpy.ndarray, shape (V, 2)
        The vertices.

    Raises
    ------
    ValidationError
        For other dimensions, an unbounded polygon without ``clip``, or an empty or
        degenerate one.

    Examples
    --------
    >>> from ctxfilter.plotting import polytope_vertices
    >>> polytope_vertices([[1, 0], [0, 1], [-1, -1]], [1, 1, 0])   # a triangle
    array([[ 1., -1.],
           [ 1.,  1.],
           [-1.,  1.]])
    """
    H = np.asarray(H, dtype=float)
    h = np.asarray(h, dtype=float)
    if H.ndim != 2 or H.shape[1] != 2 or h.shape != (H.shape[0],):
        raise ValidationError(f"polytope_vertices handles 2-D polytopes only: H must be (m, 2) and h (m,); "
                              f"got {H.shape} and {h.shape}.")
    if clip is not None:
        lo, hi = (np.asarray(c, dtype=float).reshape(2) for c in clip)
        H = np.vstack([H, np.eye(2), -np.eye(2)])
        h = np.concatenate([h, hi, -lo])
    norms = np.linalg.norm(H, axis=1)
    Hn, hn = H / norms[:, None], h / norms
    scale = max(1.0, float(np.max(np.abs(hn[np.isfinite(hn)]), initial=1.0)))
    tol = 1e-9 * scale
    pts = []
    m = Hn.shape[0]
    for i in range(m):
        for j in range(i + 1, m):
            M = Hn[[i, j]]
            det = M[0, 0] * M[1, 1] - M[0, 1] * M[1, 0]
            if abs(det) < 1e-12:
                continue
            v = np.linalg.solve(M, hn[[i, j]])
            if np.all(Hn @ v <= hn + tol):
                pts.append(v)
    if not pts:
        raise ValidationError("polytope_vertices found no vertex: the polygon is empty or unbounded "
                              "(pass clip=(lo, hi) to draw an unbounded one).")
    P = np.array(pts)
    # merge coincident points (several facets through one vertex)
    keep: list[np.ndarray] = []
    for p in P:
        if not any(np.linalg.norm(p - q) <= 10 * tol for q in keep):
            keep.append(p)
    P = np.array(keep)
    if P.shape[0] < 3:
        raise ValidationError("polytope_vertices found fewer than 3 vertices: the polygon is unbounded or has "
                              "no area (pass clip=(lo, hi) to draw an unbounded one).")
    c = P.mean(axis=0)
    order = np.argsort(np.arctan2(P[:, 1] - c[1], P[:, 0] - c[0]))
    return P[order]


def _domain_extent(domain: Domain):
    """Finite parts of a domain's bounding box (``nan`` where unbounded)."""
    lo, hi = domain.bounding_box()
    lo = np.where(np.isfinite(lo), lo, np.nan)
    hi = np.where(np.isfinite(hi), hi, np.nan)
    return lo, hi


def _view_box(domains, point_sets, margin: float = 0.06):
    """A box that holds every bounded part of the domains and every point, plus a margin."""
    los, his = [], []
    for dm in domains:
        lo, hi = _domain_extent(dm)
        los.append(lo)
        his.append(hi)
    for P in point_sets:
        P = np.asarray(P, dtype=float)
        if P.size:
            good = P[np.all(np.isfinite(P), axis=1)]
            if good.size:
                los.append(good.min(axis=0))
                his.append(good.max(axis=0))
    vals = np.vstack(los + his) if los else np.full((1, 2), np.nan)
    lo, hi = np.empty(2), np.empty(2)
    for i in range(2):
        col = vals[:, i]
        col = col[np.isfinite(col)]
        lo[i], hi[i] = (col.min(), col.max()) if col.size else (-1.0, 1.0)
    span = np.where(hi > lo, hi - lo, 1.0)
    lo, hi = lo - margin * span, hi + margin * span
    return lo, hi


def domain_patch(domain: Domain, clip: tuple[ArrayLike, ArrayLike] | None = None, **kwargs: Any) -> Any:
    """A matplotlib patch for a 2-D domain: ``Rectangle`` (Box), ``Ellipse`` (Ellipsoid), ``Polygon`` (Polytope).

    Parameters
    ----------
    domain : Domain
        A domain of dimension 2.
    clip : tuple of array_like, shape (2,), optional
        ``(lo, hi)`` bounding infinite box sides and unbounded polytopes (required for
        those).
    **kwargs
        Passed to the patch (``facecolor``, ``alpha``, ...).

    Returns
    -------
    matplotlib.patches.Patch
        The patch (not yet added to an axes).

    Raises
    ------
    ValidationError
        If the domain is not 2-D, or unbounded without ``clip``.
    """
    patches = require("matplotlib.patches", "domain_patch")
    Ellipse, Polygon, Rectangle = patches.Ellipse, patches.Polygon, patches.Rectangle

    if not isinstance(domain, Domain):
        raise ParameterTypeError(f"domain_patch expects a Box, Polytope or Ellipsoid; got {type(domain).__name__}.")
    if domain.dim != 2:
        raise ValidationError(f"domain_patch draws 2-D domains only; got a domain of dimension {domain.dim}.")
    if isinstance(domain, Box):
        lo, hi = domain.lo.copy(), domain.hi.copy()
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            if clip is None:
                raise ValidationError(f"The box {domain} is unbounded: pass clip=(lo, hi) to draw it.")
            clo, chi = (np.asarray(c, dtype=float) for c in clip)
            lo = np.where(np.isfinite(lo), lo, clo)
            hi = np.where(np.isfinite(hi), hi, chi)
        return Rectangle(tuple(lo), hi[0] - lo[0], hi[1] - lo[1], **kwargs)
    if isinstance(domain, Ellipsoid):
        vals, vecs = np.linalg.eigh(domain.shape)
        angle = float(np.degrees(np.arctan2(vecs[1, 1], vecs[0, 1])))
        return Ellipse(tuple(domain.center), 2 * np.sqrt(vals[1]), 2 * np.sqrt(vals[0]), angle=angle, **kwargs)
    if isinstance(domain, Polytope):
        return Polygon(polytope_vertices(domain.H, domain.h, clip=clip), closed=True, **kwargs)
    raise ParameterTypeError(f"domain_patch cannot draw a {type(domain).__name__}.")


def _label_anchor(model, clip):
    """Where to write a model's label: its fixed point if inside the domain, else the domain's centre."""
    I = np.eye(2)
    try:
        y = np.linalg.solve(I - model.A, model.b)
        if np.all(np.isfinite(y)) and model.contains(y):
            return y, True
    except np.linalg.LinAlgError:
        pass
    dm = model.domain
    if isinstance(dm, Ellipsoid):
        return dm.center.copy(), False
    lo, hi = _domain_extent(dm)
    lo = np.where(np.isnan(lo), clip[0], lo)
    hi = np.where(np.isnan(hi), clip[1], hi)
    return 0.5 * (lo + hi), False


# ----------------------------------------------------------------------------- phase portraits

def _select(trials, policy, max_trials=None):
    """The trials (original objects) to draw for ``policy``: Trials of that policy, and plain arrays.

    With ``max_trials``, trials are taken round-robin over their true modes
    (``annotations["model"]``, in order of first appearance) so that every mode shows.
    """
    mine = [tr for tr in trials if not (isinstance(tr, Trial) and tr.policy != policy)]
    if max_trials is None or len(mine) <= max_trials:
        return mine
    groups: dict = {}
    for tr in mine:
        key = tr.annotations.get("model") if isinstance(tr, Trial) else None
        groups.setdefault(key, []).append(tr)
    queues = list(groups.values())
    out, depth = [], 0
    while len(out) < max_trials:
        for q in queues:
            if depth < len(q) and len(out) < max_trials:
                out.append(q[depth])
        depth += 1
    return out


def _trial_arrays(trials):
    """``[(points (T, 2), true model or None)]`` for selected trials."""
    out = []
    for tr in trials:
        if isinstance(tr, Trial):
            P, k = np.asarray(tr.observations, dtype=float), tr.annotations.get("model")
        else:
            P, k = np.asarray(tr, dtype=float), None
        if P.ndim != 2 or P.shape[1] != 2:
            raise ValidationError(f"Trajectories for a phase portrait must be (T, 2) arrays; got shape {P.shape}.")
        out.append((P, k))
    return out


def plot_domains(bank: ModelBank, policy: int, ax: Any = None, *, clip: tuple[ArrayLike, ArrayLike] | None = None, alpha: float = 0.15,
                 labels: bool = True, legend: bool = True) -> Any:
    """Draw the domains of ``policy``'s models in the plane, semi-transparent; returns the axes.

    Overlapping domains show as darker areas (the paper's grey areas — where the
    observation alone cannot tell the models apart).  Each domain is outlined in its
    model's colour; with ``labels`` the model's label is written at its fixed point
    (``(I - A)⁻¹ b``, marked ×) when that lies in the domain, else at the domain's centre.

    Parameters
    ----------
    bank : ModelBank
        A continuous bank with ``d = 2``.
    policy : int
        The controller whose models are drawn.
    ax : matplotlib.axes.Axes, optional
        Where to draw; by default a new figure.
    clip : tuple of array_like, shape (2,), optional
        ``(lo, hi)``: the view box (default: one holding every bounded domain).
    alpha : float, default 0.15
        Fill opacity of each domain (overlaps add up).
    labels : bool, default True
        Write each model's label.
    legend : bool, default True
        Add a legend of the domains.

    Returns
    -------
    matplotlib.axes.Axes
        The axes drawn on.

    Raises
    ------
    ValidationError
        If the bank is not 2-D continuous or ``policy`` is unknown.
    """
    owner = "plot_domains"
    labels, legend = V.flag(labels, "labels", owner), V.flag(legend, "legend", owner)
    bank = _check_bank(bank, owner)
    policy = bank.check_policy(policy, owner)
    ax = new_axes(ax, (5.5, 4.5))
    idx = bank.indices(policy).tolist()
    if clip is None:
        clip = _view_box([bank.models[k].domain for k in idx], [])
    colors = model_colors(bank, policy)
    labels_ = bank.labels
    span = np.maximum(np.asarray(clip[1], dtype=float) - np.asarray(clip[0], dtype=float), 1e-300)
    placed: list = []     # label anchors so far, in view fractions, with their stack height
    for k in idx:
        mdl = bank.models[k]
        c = colors[k]
        ax.add_patch(domain_patch(mdl.domain, clip=clip, facecolor=c, edgecolor="none", alpha=alpha, zorder=1))
        ax.add_patch(domain_patch(mdl.domain, clip=clip, facecolor="none", edgecolor=c, lw=1.4, zorder=2,
                                  label=f"{labels_[k]}"))
        if labels:
            y, fixed = _label_anchor(mdl, clip)
            if fixed:
                ax.plot(*y, marker="x", ms=6, mew=1.8, color=c, zorder=5, ls="none")
            # labels whose anchors (nearly) coincide are stacked upwards instead of overprinted
            frac = (np.asarray(y, dtype=float) - np.asarray(clip[0], dtype=float)) / span
            level = sum(1 for q in placed if np.all(np.abs(q - frac) < (0.06, 0.04)))
            placed.append(frac)
            ax.annotate(labels_[k], y, xytext=(4, 4 + 13 * level), textcoords="offset points", fontsize=10,
                        fontweight="bold",
                        color=c, zorder=6,
                        bbox=dict(boxstyle="round,pad=0.15", fc="white", ec="none", alpha=0.75))
    lo, hi = np.asarray(clip[0], dtype=float), np.asarray(clip[1], dtype=float)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_xlabel(EPS_LABEL)
    ax.set_ylabel(EPS_DOT_LABEL)
    if legend:
        ax.legend(title="domain", fontsize=8, title_fontsize=8, loc="best", framealpha=0.85)
    return ax


def plot_trajectories(trials: Iterable[Trial | ArrayLike], bank: ModelBank, policy: int, ax: Any = None, *,
                      max_trials: int | None = None, lw: float = 0.9, alpha: float = 0.8) -> Any:
    """Draw trial trajectories in the plane, coloured by their true mode; returns the axes.

    ``trials``: :class:`~ctxfilter.Trial` s (those of other policies are skipped; the
    colour is that of ``trial.annotations["model"]``, grey when absent) or plain
    ``(T, 2)`` arrays (grey).  Each trajectory starts at a circle.

    Parameters
    ----------
    trials : sequence of Trial or of array_like, shape (T, 2)
        The trajectories.
    bank : ModelBank
        A continuous bank with ``d = 2`` (the colours).
    policy : int
        The controller whose trials are drawn.
    ax : matplotlib.axes.Axes, optional
        Where to draw; by default a new figure.
    max_trials : int, optional
        Draw at most this many (round-robin over the true modes); default all.
    lw : float, default 0.9
        Line width.
    alpha : float, default 0.8
        Line opacity.

    Returns
    -------
    matplotlib.axes.Axes
        The axes drawn on.
    """
    owner = "plot_trajectories"
    bank = _check_bank(bank, owner)
    policy = bank.check_policy(policy, owner)
    ax = new_axes(ax, (5.5, 4.5))
    colors = model_colors(bank, policy)
    for P, k in _trial_arrays(_select(trials, policy, max_trials)):
        c = colors.get(int(k), "0.35") if isinstance(k, (int, np.integer)) and not isinstance(k, bool) else "0.35"
        ax.plot(P[:, 0], P[:, 1], "-", color=c, lw=lw, alpha=alpha, zorder=3)
        ax.plot(P[:, 0], P[:, 1], ".", color=c, ms=3, alpha=alpha, zorder=3)
        ax.plot(P[0, 0], P[0, 1], "o", mfc="white", mec=c, ms=5, mew=1.2, zorder=4)
    return ax


def plot_phase_portrait(bank: ModelBank, policy: int, trials: Iterable[Trial | ArrayLike] | None = None, ax: Any = None, *,
                        max_trials: int | None = 12, alpha: float = 0.15, labels: bool = True, legend: bool = True,
                        title: str | None = None) -> Any:
    """Phase portrait of one controller: its models' domains and (optionally) trajectories.

    Parameters
    ----------
    bank : ModelBank
        A continuous bank with ``d = 2``.
    policy : int
        The controller.
    trials : sequence of Trial or of array_like, shape (T, 2), optional
        Drawn on top, coloured by true mode (``trial.annotations["model"]``); trials of
        other policies are skipped.
    ax : matplotlib.axes.Axes, optional
        Where to draw; by default a new figure.
    max_trials : int or None, default 12
        At most this many trials (``None``: all), taken round-robin over the true
        modes so that each mode shows.
    alpha : float, default 0.15
        Fill opacity of each domain (overlaps add up).
    labels, legend : bool, default True
        Model labels in the plot / a legend of the domains.
    title : str, optional
        Default: ``"policy p: domains of its n models"``.

    Returns
    -------
    matplotlib.axes.Axes
        The axes drawn on.

    Raises
    ------
    ValidationError
        If the bank is not 2-D continuous or ``policy`` is unknown.

    See Also
    --------
    plot_phase_portraits : one portrait per policy.
    """
    owner = "plot_phase_portrait"
    labels, legend = V.flag(labels, "labels", owner), V.flag(legend, "legend", owner)
    bank = _check_bank(bank, owner)
    policy = bank.check_policy(policy, owner)
    ax = new_axes(ax, (5.5, 4.5))
    idx = bank.indices(policy).tolist()
    chosen = _select(trials, policy, max_trials) if trials is not None else []
    items = _trial_arrays(chosen)
    clip = _view_box([bank.models[k].domain for k in idx], [P for P, _ in items])
    plot_domains(bank, policy, ax, clip=clip, alpha=alpha, labels=labels, legend=legend)
    if items:
        plot_trajectories(chosen, bank, policy, ax)
    ax.set_xlim(clip[0][0], clip[1][0])
    ax.set_ylim(clip[0][1], clip[1][1])
    ax.axhline(0.0, color="0.6", lw=0.6, zorder=0)
    if title is None:
        title = f"policy {policy}: domains of its {len(idx)} models"
        if items:
            title += f", {len(items)} trial{'s' if len(items) != 1 else ''}"
    ax.set_title(title, fontsize=10)
    return ax


def plot_phase_portraits(bank: ModelBank, trials: Iterable[Trial | ArrayLike] | None = None, policies: Iterable[int] | None = None, *,
                         axes: Any = None, figsize: tuple[float, float] | None = None, **kwargs: Any) -> list:
    """One :func:`plot_phase_portrait` per policy, side by side; returns the list of axes.

    Parameters
    ----------
    bank : ModelBank
        A continuous bank with ``d = 2``.
    trials : sequence of Trial or of array_like, shape (T, 2), optional
        Trajectories drawn on top (each on its policy's portrait).
    policies : sequence of int, optional
        The policies to draw (default: all of the bank's).
    axes : sequence of matplotlib.axes.Axes, optional
        One axes per policy to draw into (default: a new figure).
    figsize : tuple of float, optional
        Size of the new figure (default ``5.5`` inches wide per policy).
    **kwargs
        Passed to :func:`plot_phase_portrait`.

    Returns
    -------
    list of matplotlib.axes.Axes
        One axes per policy.

    Raises
    ------
    ValidationError
        If ``axes`` does not hold one axes per policy.
    """
    owner = "plot_phase_portraits"
    bank = _check_bank(bank, owner)
    pols = list(bank.policies) if policies is None else [bank.check_policy(p, owner) for p in policies]
    if axes is None:
        plt = pyplot()
        figsize = figsize or (5.5 * len(pols), 4.6)
        _, axes = plt.subplots(1, len(pols), figsize=figsize, squeeze=False, layout="constrained")
        axes = list(axes[0])
    else:
        axes = list(np.ravel(axes))
        if len(axes) != len(pols):
            raise ValidationError(f"The 'axes' parameter of {owner} must hold one axes per policy ({len(pols)}); "
                                  f"got {len(axes)}.")
    for a, p in zip(axes, pols):
        plot_phase_portrait(bank, p, trials, a, **kwargs)
    return axes


# ----------------------------------------------------------------------------- beliefs

def plot_beliefs(result: FilterResult, bank: ModelBank, ax: Any = None, *, kind: str = "stack",
                 show_changes: bool = True, title: str | None = None) -> Any:
    """Beliefs ``mu`` over time for one filtered run, with the context changes marked.

    Parameters
    ----------
    result : FilterResult
        From :meth:`ContextFilter.run` or :func:`filter_batch` with ``return_mu=True``.
    bank : ModelBank
        The bank that produced it (labels, colours).
    ax : matplotlib.axes.Axes, optional
        Where to draw; by default a new figure.
    kind : {"stack", "line"}
        Stacked areas (they sum to 1 while the context set is non-empty) or one line
        per model.
    show_changes : bool
        Dashed vertical lines at the change points, each labelled with the new context
        set; restarts (every model ruled out) in red.
    title : str, optional
        Default: the first and the final context set.

    Returns
    -------
    matplotlib.axes.Axes
        The axes drawn on.
    """
    owner = "plot_beliefs"
    show_changes = V.flag(show_changes, "show_changes", owner)
    if not isinstance(result, FilterResult):
        raise ParameterTypeError(f"The 'result' parameter of {owner} must be a FilterResult; got {type(result).__name__}.")
    bank = _check_bank(bank, owner, planar=False)
    if result.mu is None:
        raise ValidationError(f"{owner} needs the beliefs: filter with return_mu=True.")
    if result.mu.shape[1] != len(bank):
        raise ValidationError(f"The result holds beliefs over {result.mu.shape[1]} models but the bank has {len(bank)}.")
    if kind not in ("stack", "line"):
        raise ValidationError(f"The 'kind' parameter of {owner} must be 'stack' or 'line'; got {kind!r}.")
    ax = new_axes(ax, (7.0, 3.2))
    idx = bank.indices(result.policy).tolist()
    colors = model_colors(bank, result.policy)
    labels = bank.labels
    T = len(result)
    t = np.arange(T)
    mu = np.asarray(result.mu)[:, idx]
    if kind == "stack":
        ax.stackplot(t, mu.T, colors=[colors[k] for k in idx], labels=[labels[k] for k in idx], alpha=0.85,
                     step="mid", edgecolor="white", lw=0.3)
    else:
        for j, k in enumerate(idx):
            ax.plot(t, mu[:, j], "-o", ms=3, lw=1.4, color=colors[k], label=labels[k])
    if show_changes:
        restarts = set(result.restarts.tolist())
        ids = result.context_ids
        for cp in result.change_points.tolist():
            red = cp in restarts
            ax.axvline(cp - 0.5, color="tab:red" if red else "black", ls="--", lw=1.0, zorder=5)
            text = bank.format_set(result.context_sets[int(ids[cp])])
            ax.annotate(text + (" (restart)" if red else ""), (cp - 0.5, 0.98), xycoords=("data", "axes fraction"),
                        rotation=90, ha="right", va="top", fontsize=8, zorder=6,
                        bbox=dict(boxstyle="round,pad=0.15", fc="white", ec="none", alpha=0.8))
    ax.set_xlim(-0.5, max(T - 0.5, 0.5))
    ax.set_ylim(0.0, 1.02 if kind == "stack" else 1.05)
    ax.set_xlabel("step t")
    ax.set_ylabel(r"belief $\mu_t$")
    ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize=8, title="model", title_fontsize=8,
              frameon=False)
    if title is None:
        first = bank.format_set(result.context_sets[int(result.context_ids[0])])
        last = bank.format_set(result.context_sets[int(result.context_ids[-1])])
        nch = result.change_points.size
        title = (f"policy {result.policy}: K = {first} at reset → {last} at t = {T - 1} "
                 f"({nch} change{'s' if nch != 1 else ''})")
    ax.set_title(title, fontsize=10)
    return ax


def __getattr__(name):
    # deprecated location of plot_grasp (moved to ctxfilter.envs.grasp, beside what it draws)
    if name == "plot_grasp":
        warnings.warn("ctxfilter.plotting.plot_grasp is deprecated and will be removed after 0.2; "
                      "use ctxfilter.envs.grasp.plot_grasp.", DeprecationWarning, stacklevel=2)
        return importlib.import_module("ctxfilter.envs.grasp").plot_grasp
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
