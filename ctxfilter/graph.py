"""The context graph: the finite-state diagram that a bank and its controllers induce.

Nodes are the distinct ``(policy, context set)`` pairs seen in filter results, edges the
observed transitions between consecutive contexts of one run (with counts), and
attractors the nodes of terminal strongly connected components — the sets with no way
out (within one controller's run, sets only shrink, so these are usually single
models, as in the paper's Figure 1).
"""

from __future__ import annotations

import numbers
from collections import Counter, defaultdict
from collections.abc import Iterable
from typing import Any

from . import _validate as V
from ._mpl import pyplot
from .bank import ModelBank
from .errors import ParameterTypeError, ValidationError
from .filter import FilterResult

__all__ = ["ContextGraph"]

Node = tuple  # (policy, frozenset)


class ContextGraph:
    """Finite-state diagram of context sets, built from :class:`~ctxfilter.FilterResult` s.

    Parameters
    ----------
    results : FilterResult or iterable of FilterResult, optional
        The runs to add (more can be added with :meth:`add`).
    bank : ModelBank, optional
        The bank the results were filtered with: used for labels (``{A, B}``) and to
        refuse results of another bank; without it sets print as model indices.

    Attributes
    ----------
    visits : collections.Counter
        Node ``(policy, frozenset)`` -> number of steps spent in it.
    starts, ends : collections.Counter
        Node -> number of runs that started / ended in it.
    edges : collections.Counter
        ``(u, v)`` -> number of observed transitions from node ``u`` to node ``v``.
    restart_edges : collections.Counter
        The part of ``edges`` that were on-empty restarts (the filter started over).
    n_runs : int
        Number of results added.

    Raises
    ------
    ParameterTypeError
        If ``bank`` is not a ModelBank or a result is not a FilterResult.
    ValidationError
        If a result comes from another bank (more models or an unknown policy).

    See Also
    --------
    FilterResult.segments : the path of one run through the context sets.

    Notes
    -----
    Within one controller's run context sets only shrink (a model once ruled out stays
    out until a restart), so the graph of a policy is layered by set size and its
    attractors — the nodes of terminal strongly connected components, with no observed
    way out — are usually single models, as in the paper's Figure 1.

    Examples
    --------
    >>> import ctxfilter as cf
    >>> from ctxfilter.systems import figure1
    >>> system = figure1()
    >>> trials = system.sample_trials(policy=0, n_trials=20, rng=0)
    >>> results = cf.filter_batch(system.bank, [t.observations for t in trials], [t.policy for t in trials])
    >>> graph = cf.ContextGraph(results, system.bank)
    >>> [graph.label(node) for node in graph.attractors(policy=0)]
    ['{A}', '{B}', '{C}', '{D}', '{E}']
    >>> graph.label(graph.nodes(policy=0)[0])          # the largest set first
    '{A, B, C, D, E}'
    """

    def __init__(self, results: FilterResult | Iterable[FilterResult] = (), bank: ModelBank | None = None) -> None:
        if bank is not None and not isinstance(bank, ModelBank):
            raise ParameterTypeError(f"The 'bank' parameter of ContextGraph must be a ModelBank or None; got "
                                     f"{type(bank).__name__}.")
        if isinstance(results, FilterResult):
            results = [results]
        self.bank = bank
        self.visits: Counter = Counter()      # node -> number of steps spent in it
        self.starts: Counter = Counter()      # node -> runs that started in it
        self.ends: Counter = Counter()        # node -> runs that ended in it
        self.edges: Counter = Counter()       # (u, v) -> transitions observed
        self.restart_edges: Counter = Counter()
        self.n_runs = 0
        for r in results:
            self.add(r)

    @classmethod
    def from_results(cls, results: FilterResult | Iterable[FilterResult], bank: ModelBank | None = None) -> ContextGraph:
        """Build a graph from filter results (the same as the constructor).

        Parameters
        ----------
        results : FilterResult or iterable of FilterResult
            The runs.
        bank : ModelBank, optional
            The bank they were filtered with.

        Returns
        -------
        ContextGraph
            The graph.
        """
        return cls(results, bank)

    def add(self, result: FilterResult) -> None:
        """Add one filter result's path through the context sets.

        Parameters
        ----------
        result : FilterResult
            One run.

        Raises
        ------
        ParameterTypeError
            If ``result`` is not a FilterResult.
        ValidationError
            If it comes from another bank than the graph's.
        """
        if not isinstance(result, FilterResult):
            raise ParameterTypeError(f"The 'result' parameter of ContextGraph.add must be a FilterResult; got "
                                     f"{type(result).__name__}.")
        if self.bank is not None:
            self._check_bank(result)
        segs = result.segments()
        p = result.policy
        restarts = set(result.restarts.tolist())
        prev = None
        for a, b, ctx in segs:
            node = (p, ctx)
            self.visits[node] += b - a
            if prev is None:
                self.starts[node] += 1
            else:
                self.edges[(prev, node)] += 1
                if a in restarts:
                    self.restart_edges[(prev, node)] += 1
            prev = node
        if prev is not None:
            self.ends[prev] += 1
        self.n_runs += 1

    def _check_bank(self, result: FilterResult) -> None:
        """A result of another bank would index models the bank does not have."""
        bank = self.bank
        if bank is None:
            return
        n = len(bank)
        width = result.final_log_mu.shape[-1] if result.final_log_mu is not None else \
            (result.mu.shape[1] if result.mu is not None else None)
        top = max((max(c) for c in result.context_sets.values() if c), default=-1)
        if (width is not None and width != n) or top >= n or result.policy not in bank.policies:
            got = f"{width} models" if width is not None else f"model index {top}"
            raise ValidationError(f"The 'results' of ContextGraph must come from filtering with the graph's bank "
                                  f"({n} models, policies {list(bank.policies)}); got a result of policy "
                                  f"{result.policy} over {got}: a result of another bank?")

    # ------------------------------------------------------------------ queries
    def nodes(self, policy: int | None = None) -> list[Node]:
        """The nodes, sorted by policy, then by decreasing set size, then by members.

        Parameters
        ----------
        policy : int, optional
            Only the nodes of this policy (default: all).

        Returns
        -------
        list of tuple (int, frozenset of int)
            The nodes ``(policy, context set)``.
        """
        out = [nd for nd in self.visits if policy is None or nd[0] == policy]
        return sorted(out, key=lambda nd: (nd[0], -len(nd[1]), sorted(nd[1])))

    def n_contexts(self, policy: int | None = None) -> int:
        """Number of distinct context sets.

        Parameters
        ----------
        policy : int, optional
            Count those of this policy only (default: all).

        Returns
        -------
        int
            The number of nodes.
        """
        return len(self.nodes(policy))

    @property
    def policies(self) -> list[int]:
        """The policies seen, sorted."""
        return sorted({nd[0] for nd in self.visits})

    def successors(self, node: Node) -> dict:
        """The observed successors of a node.

        Parameters
        ----------
        node : tuple (int, frozenset of int)
            A node ``(policy, context set)``.

        Returns
        -------
        dict
            Successor node -> number of transitions observed.
        """
        return {v: c for (u, v), c in self.edges.items() if u == node}

    def attractors(self, policy: int | None = None) -> list[Node]:
        """Nodes in terminal strongly connected components (no observed way out).

        Edges seen only as on-empty restarts do not count as ways out.

        Parameters
        ----------
        policy : int, optional
            Only the attractors of this policy (default: all).

        Returns
        -------
        list of tuple (int, frozenset of int)
            The attractor nodes, in the order of :meth:`nodes`.
        """
        nodes = self.nodes(policy)
        adj = defaultdict(list)
        for (u, v), c in self.edges.items():
            # on-empty restarts are resets, not dynamics: they do not lead out of an attractor
            if u != v and c > self.restart_edges.get((u, v), 0):
                adj[u].append(v)
        comp = _tarjan(nodes, adj)
        terminal = []
        for members in comp:
            mset = set(members)
            if all(v in mset for u in members for v in adj[u]):
                terminal.extend(members)
        keep = set(terminal)
        return [nd for nd in nodes if nd in keep]

    def label(self, node: Node) -> str:
        """A node's context set as text.

        Parameters
        ----------
        node : tuple (int, frozenset of int)
            A node ``(policy, context set)``.

        Returns
        -------
        str
            ``{A, B}`` with the bank's labels, or ``{0, 1}`` without a bank.
        """
        ctx = node[1]
        if self.bank is not None:
            return self.bank.format_set(ctx)
        return "{" + ", ".join(str(k) for k in sorted(ctx)) + "}"

    def _edge_text(self, u, v, c) -> str:
        r = self.restart_edges.get((u, v), 0)
        if not r:
            return f"{self.label(v)} ×{c}"
        if r == c:
            return f"{self.label(v)} ×{c} (on-empty restart)"
        return f"{self.label(v)} ×{c} ({r} of them on-empty restarts)"

    def summary(self) -> str:
        """A text rendering: per policy, each context with its successors.

        Edges that were on-empty restarts (every model ruled out, the filter started over:
        drawn dashed by :meth:`plot`) are marked ``(on-empty restart)``; they are resets,
        not ways out of an attractor.

        Returns
        -------
        str
            One block per policy, one line per node.
        """
        lines = []
        for p in self.policies:
            att = set(self.attractors(p))
            lines.append(f"policy {p}: {self.n_contexts(p)} context sets, {len(att)} attractors")
            for nd in self.nodes(p):
                succ = self.successors(nd)
                arrow = ", ".join(self._edge_text(nd, v, c) for v, c in sorted(succ.items(), key=lambda x: -x[1]))
                mark = "  (attractor)" if nd in att else ""
                lines.append(f"  {self.label(nd):<22} -> {arrow or '—'}{mark}")
        return "\n".join(lines)

    # ------------------------------------------------------------------ export
    def to_dot(self) -> str:
        """The graph in Graphviz DOT form.

        Returns
        -------
        str
            DOT text: one cluster per policy, attractors as double circles, edges labelled
            with their counts (dashed: on-empty restarts).
        """
        ids = {nd: f"n{i}" for i, nd in enumerate(self.nodes())}
        out = ["digraph contexts {", "  rankdir=TB;", '  node [shape=ellipse, fontname="Helvetica"];']
        for p in self.policies:
            att = set(self.attractors(p))
            out.append(f"  subgraph cluster_{p} {{")
            out.append(f'    label="policy {p}";')
            for nd in self.nodes(p):
                shape = ", shape=doublecircle" if nd in att else ""
                text = self.label(nd).replace('"', r"\"")
                out.append(f'    {ids[nd]} [label="{text}"{shape}];')
            out.append("  }")
        for (u, v), c in sorted(self.edges.items(), key=lambda e: (ids[e[0][0]], ids[e[0][1]])):
            style = ", style=dashed" if self.restart_edges.get((u, v)) else ""
            out.append(f'  {ids[u]} -> {ids[v]} [label="{c}"{style}];')
        out.append("}")
        return "\n".join(out) + "\n"

    def layout(self, policy: int) -> dict:
        """Positions for plotting one policy's diagram.

        Layers by set size (largest on top); within a layer, nodes ordered by the mean
        position of their predecessors (fewer crossings).

        Parameters
        ----------
        policy : int
            The policy.

        Returns
        -------
        dict
            Node -> ``(x, y)`` with ``x`` in ``(0, 1)`` and ``y = -layer``.
        """
        nodes = self.nodes(policy)
        sizes = sorted({len(nd[1]) for nd in nodes}, reverse=True)
        layers = [[nd for nd in nodes if len(nd[1]) == s] for s in sizes]
        preds = defaultdict(list)
        for (u, v) in self.edges:
            if u != v and u[0] == policy:
                preds[v].append(u)
        pos: dict = {}
        for row, layer in enumerate(layers):
            if row > 0:
                def bary(nd):
                    xs = [pos[u][0] for u in preds[nd] if u in pos]
                    return (sum(xs) / len(xs) if xs else 0.5, sorted(nd[1]))
                layer = sorted(layer, key=bary)
            for i, nd in enumerate(layer):
                x = (i + 1) / (len(layer) + 1)
                if len(layer) == 1 and 0 < row < len(layers) - 1:
                    x += 0.12 if row % 2 else -0.12   # keep long straight edges off lone nodes
                pos[nd] = (x, -row)
        return pos

    def plot(self, policy: int | None = None, ax: Any = None, *, counts: bool = True) -> Any:
        """Draw the diagram of one policy (or all, side by side) with matplotlib.

        Attractors have a thick border and a tinted face; dashed edges are on-empty
        restarts; numbers are transition counts.  Needs the ``[plot]`` extra.

        Parameters
        ----------
        policy : int, optional
            The policy to draw (default: every policy, side by side).
        ax : matplotlib.axes.Axes or sequence of Axes, optional
            Where to draw (one axes per policy drawn); by default a new figure.
        counts : bool, default True
            Write the transition counts on the edges.

        Returns
        -------
        matplotlib.axes.Axes or list of Axes
            The axes drawn on (a list when several policies are drawn).

        Raises
        ------
        ValidationError
            If the graph is empty or ``policy`` is not one of its policies.
        MissingDependencyError
            If matplotlib is not installed.
        """
        counts = V.flag(counts, "counts", "ContextGraph.plot")
        if not self.policies:
            raise ValidationError("ContextGraph.plot: the graph is empty (no filter result added); build it from "
                                  "results, e.g. ContextGraph(filter_batch(bank, trajectories, policies), bank).")
        if policy is not None:
            if isinstance(policy, bool) or not isinstance(policy, numbers.Integral):
                raise ParameterTypeError(f"The 'policy' parameter of ContextGraph.plot must be an integer or None; "
                                         f"got {policy!r}.")
            if int(policy) not in self.policies:
                raise ValidationError(f"The 'policy' parameter of ContextGraph.plot must be one of the graph's "
                                      f"policies {self.policies} (or None for all); got {policy!r}.")
        pols = self.policies if policy is None else [int(policy)]
        if ax is None:
            fig, grid = pyplot("ContextGraph.plot").subplots(1, len(pols), figsize=(5.5 * len(pols), 4.8), squeeze=False,
                                           layout="constrained")
            axes = list(grid[0])
        else:
            axes = [ax] if len(pols) == 1 else list(ax)
        for a, p in zip(axes, pols):
            pos = self.layout(p)
            att = set(self.attractors(p))
            for (u, v), c in sorted(self.edges.items(), key=lambda e: -e[1]):
                if u[0] != p or u not in pos or v not in pos or u == v:
                    continue
                (x0, y0), (x1, y1) = pos[u], pos[v]
                dashed = bool(self.restart_edges.get((u, v)))
                a.annotate("", xy=(x1, y1), xytext=(x0, y0),
                           arrowprops=dict(arrowstyle="-|>", color="0.45", lw=0.6 + 0.35 * min(c, 25) ** 0.5,
                                           ls="--" if dashed else "-", shrinkA=11, shrinkB=11))
                if counts:
                    f = 0.62   # nearer the target: labels of one busy source spread out
                    a.text(x0 + f * (x1 - x0), y0 + f * (y1 - y0), str(c), fontsize=6.5, color="0.2",
                           ha="center", va="center", zorder=4,
                           bbox=dict(boxstyle="round,pad=0.12", fc="white", ec="none", alpha=0.9))
            for nd, (x, y) in pos.items():
                a.text(x, y, self.label(nd), ha="center", va="center", fontsize=8, zorder=5,
                       bbox=dict(boxstyle="round,pad=0.35", fc="#fff2c2" if nd in att else "white",
                                 ec="black", lw=2.0 if nd in att else 0.8))
            ys = [y for _, y in pos.values()] or [0]
            a.set_xlim(0, 1)
            a.set_ylim(min(ys) - 0.5, 0.5)
            a.set_axis_off()
            a.set_title(f"policy {p}: {self.n_contexts(p)} context sets, {len(att)} attractors")
        return axes[0] if len(axes) == 1 else axes

    def __repr__(self):
        per = ", ".join(f"policy {p}: {self.n_contexts(p)}" for p in self.policies)
        return f"ContextGraph({self.n_runs} runs; contexts {per or 'none'})"


def _tarjan(nodes, adj):
    """Strongly connected components (iterative Tarjan)."""
    index, low, on, stack, comps = {}, {}, set(), [], []
    counter = 0
    for root in nodes:
        if root in index:
            continue
        work = [(root, 0)]
        while work:
            v, i = work.pop()
            if i == 0:
                index[v] = low[v] = counter
                counter += 1
                stack.append(v)
                on.add(v)
            succ = adj.get(v, [])
            recurse = False
            for j in range(i, len(succ)):
                w = succ[j]
                if w not in index:
                    work.append((v, j + 1))
                    work.append((w, 0))
                    recurse = True
                    break
                if w in on:
                    low[v] = min(low[v], index[w])
            if recurse:
                continue
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop()
                    on.discard(w)
                    comp.append(w)
                    if w == v:
                        break
                comps.append(comp)
            if work:
                u = work[-1][0]
                low[u] = min(low[u], low[v])
    return comps
