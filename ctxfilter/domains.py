"""Domains: the regions of phase space where a model applies.

A domain is an immutable value with ``contains(y)``, a readable ``__str__`` and
``sample(size, rng)``.  Membership is *closed* (boundary points belong to the domain)
and evaluated by the same jitted kernel the filter uses, so a model's own
``contains`` and the filter never disagree, not even on the boundary.

Domains for symbol models are sets of allowed symbols and live inside
:class:`ctxfilter.MarkovModel`.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from . import _kernels as K
from . import _validate as V
from ._packing import pack_linear
from .errors import ValidationError
from .noise import UniformNoise

__all__ = ["Domain", "Box", "Polytope", "Ellipsoid"]


class Domain(V.ArrayValue):
    """Base class of continuous domains (``Box``, ``Polytope``, ``Ellipsoid``).

    Not instantiated directly.  Every domain is closed: boundary points belong to it.

    Attributes
    ----------
    dim : int
        Dimension ``d`` of the phase space.
    kind : str
        Tag of the domain in saved files (``"box"``, ``"polytope"``, ``"ellipsoid"``).

    See Also
    --------
    LinearPhaseModel : a model applies on its domain only.
    """

    kind: str = ""
    dim: int

    # packing (_pack): every domain describes itself as box ∩ polytope ∩ ellipsoid parts

    def _sample(self, count: int, rng: np.random.Generator) -> np.ndarray:
        """``count`` draws as a ``(count, d)`` array (each subclass has its own sampler)."""
        raise NotImplementedError

    def contains(self, y: ArrayLike) -> bool | np.ndarray:
        """Whether points lie in the (closed) domain.

        Evaluated by the kernel the filter uses, so the two agree even on the boundary.

        Parameters
        ----------
        y : array_like, shape (d,) or (N, d)
            One point or ``N`` points.

        Returns
        -------
        bool or numpy.ndarray of bool, shape (N,)
            Membership of each point.

        Raises
        ------
        ValidationError
            If ``y`` is not of shape ``(d,)`` or ``(N, d)`` or is not finite.
        """
        Y, single = V.points(y, self.dim, f"{type(self).__name__}.contains", "y")
        cache = getattr(self, "_packed_cache", None)
        if cache is None:
            d = self.dim
            cache = pack_linear([(np.zeros((d, d)), np.zeros(d), UniformNoise(np.ones(d)), self)], d)
            object.__setattr__(self, "_packed_cache", cache)
        out = np.empty((Y.shape[0], 1), dtype=np.bool_)
        K.domain_contains(cache.P, cache.d, cache.m, cache.flags, Y, out)
        return bool(out[0, 0]) if single else out[:, 0]

    def __contains__(self, y) -> bool:
        return bool(self.contains(y))

    def bounding_box(self) -> tuple[np.ndarray, np.ndarray]:
        """Smallest axis-aligned box holding the domain.

        Returns
        -------
        lo, hi : numpy.ndarray, shape (d,)
            Lower and upper corners (``±inf`` along unbounded directions).
        """
        raise NotImplementedError

    def sample(self, size: int | tuple[int, ...] | None = None, rng: np.random.Generator | int | None = None) -> np.ndarray:
        """Points drawn uniformly from the domain.

        Parameters
        ----------
        size : int or tuple of int, optional
            Number (or shape) of draws; ``None`` draws one point.
        rng : numpy.random.Generator or int, optional
            Source of randomness, or a seed for a new Generator.

        Returns
        -------
        numpy.ndarray, shape (d,) or size + (d,)
            The points.

        Raises
        ------
        ValidationError
            If the domain is unbounded (or has numerically zero volume).
        ParameterTypeError
            If ``rng`` or ``size`` is of the wrong type.
        """
        rng = V.rng_from(rng, owner=f"{type(self).__name__}.sample")
        shape = V.size_tuple(size, f"{type(self).__name__}.sample")
        count = int(np.prod(shape)) if shape else 1
        pts = self._sample(count, rng)
        return pts.reshape(shape + (self.dim,)) if shape else pts[0]

    def _rejection(self, count: int, rng: np.random.Generator) -> np.ndarray:
        lo, hi = self.bounding_box()
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise ValidationError(f"Cannot sample uniformly from the unbounded domain {self}.")
        out = np.empty((0, self.dim))
        drawn = 0
        while out.shape[0] < count:
            batch = max(64, 2 * (count - out.shape[0]))
            cand = rng.uniform(lo, hi, size=(batch, self.dim))
            out = np.vstack([out, cand[self.contains(cand)]])
            drawn += batch
            if drawn > 64_000 and out.shape[0] == 0:      # the box holds (almost) none of the domain
                thin = self._sample_thin(count, rng)
                if thin is not None:
                    return thin
                raise ValidationError(f"The domain {self} has (numerically) zero volume; cannot sample it.")
        return out[:count]

    def _sample_thin(self, count: int, rng: np.random.Generator) -> np.ndarray | None:
        """Uniform points where rejection from the bounding box accepts (almost) none; None if not possible."""
        return None



def _vec(v) -> str:
    return "(" + ", ".join(f"{x:.4g}" for x in np.asarray(v, dtype=float)) + ")"


class Box(Domain):
    r"""Axis-aligned box ``lo <= y <= hi`` (inclusive; ``±inf`` bounds allowed).

    Parameters
    ----------
    lo, hi : array_like, shape (d,)
        Lower and upper corners, ``lo <= hi`` element-wise.

    Raises
    ------
    ValidationError
        If ``lo`` and ``hi`` are empty, of different shapes, contain NaN, or
        ``lo > hi`` somewhere (or an infinite bound is on the wrong side).

    See Also
    --------
    Polytope, Ellipsoid

    Notes
    -----
    .. math:: D = \{y \in \mathbb R^d : lo_i \le y_i \le hi_i,\ i = 1..d\}

    Examples
    --------
    >>> from ctxfilter import Box
    >>> box = Box([0.0, 0.0], [1.0, 2.0])
    >>> box.contains([[1.0, 2.0], [1.5, 0.0]])     # the boundary belongs to the box
    array([ True, False])
    >>> print(box)
    [0, 1] × [0, 2]
    """

    kind = "box"

    def __init__(self, lo: ArrayLike, hi: ArrayLike) -> None:
        owner = "Box"
        lo_arr = V.float_array(lo, "lo", owner, ndim=1, finite=False)
        hi_arr = V.float_array(hi, "hi", owner, ndim=1, finite=False)
        for name, arr in (("lo", lo_arr), ("hi", hi_arr)):
            if np.isnan(arr).any():
                raise ValidationError(f"The {name!r} parameter of Box must not contain NaN; got {arr}.")
            if arr.size == 0:
                raise ValidationError(f"The {name!r} parameter of Box must have at least one coordinate.")
        if lo_arr.shape != hi_arr.shape:
            raise ValidationError(f"The 'lo' and 'hi' parameters of Box must have the same shape; "
                                  f"got {lo_arr.shape} and {hi_arr.shape}.")
        if np.any(lo_arr > hi_arr):
            raise ValidationError(f"The 'lo' parameter of Box must be <= 'hi' element-wise; got lo={lo_arr}, hi={hi_arr}.")
        if np.any(lo_arr == np.inf) or np.any(hi_arr == -np.inf):
            raise ValidationError("The bounds of Box must leave a non-empty set; got an infinite bound on the wrong side.")
        self.lo, self.hi, self.dim = lo_arr, hi_arr, lo_arr.size

    def _pack(self):
        return {"lo": self.lo, "hi": self.hi}

    def _state(self):
        return {"kind": self.kind}, {"lo": self.lo, "hi": self.hi}

    def bounding_box(self) -> tuple[np.ndarray, np.ndarray]:
        """Smallest axis-aligned box holding the domain.

        Returns
        -------
        lo, hi : numpy.ndarray, shape (d,)
            Lower and upper corners (``±inf`` along unbounded directions).
        """
        return self.lo.copy(), self.hi.copy()

    def _sample(self, count, rng):
        if not (np.all(np.isfinite(self.lo)) and np.all(np.isfinite(self.hi))):
            raise ValidationError(f"Cannot sample uniformly from the unbounded domain {self}.")
        return rng.uniform(self.lo, self.hi, size=(count, self.dim))

    def __str__(self):
        return " × ".join(f"[{a:.4g}, {b:.4g}]" for a, b in zip(self.lo, self.hi))

    def __repr__(self):
        return f"Box(lo={self.lo.tolist()}, hi={self.hi.tolist()})"


class Polytope(Domain):
    r"""Convex polytope ``{y : H y <= h}`` (closed).

    Use :meth:`from_points` for the convex hull of a trial's points.

    Parameters
    ----------
    H : array_like, shape (m, d)
        Facet normals (rows need not be unit length).
    h : array_like, shape (m,)
        Offsets.

    Raises
    ------
    ValidationError
        If ``H`` is empty or has an all-zero row, ``h`` has not one entry per row of
        ``H``, or the polytope is empty (checked with one linear program).

    See Also
    --------
    Box, Ellipsoid

    Notes
    -----
    .. math:: D = \{y \in \mathbb R^d : H y \le h\} = \bigcap_{k=1}^m \{y : H_k y \le h_k\}

    Examples
    --------
    >>> from ctxfilter import Polytope
    >>> tri = Polytope.from_points([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    >>> tri.n_facets
    3
    >>> tri.contains([[0.2, 0.2], [0.8, 0.8]])
    array([ True, False])
    """

    kind = "polytope"

    def __init__(self, H: ArrayLike, h: ArrayLike, *, _vertices: np.ndarray | None = None) -> None:
        owner = "Polytope"
        H_arr = V.float_array(H, "H", owner, ndim=2)
        h_arr = V.float_array(h, "h", owner, ndim=1)
        if H_arr.shape[0] == 0 or H_arr.shape[1] == 0:
            raise ValidationError(f"The 'H' parameter of Polytope must have at least one row and column; got shape {H_arr.shape}.")
        if h_arr.shape[0] != H_arr.shape[0]:
            raise ValidationError(f"The 'h' parameter of Polytope must have one entry per row of 'H' "
                                  f"({H_arr.shape[0]}); got {h_arr.shape[0]}.")
        if np.any(np.all(H_arr == 0, axis=1)):
            raise ValidationError("The 'H' parameter of Polytope must not have all-zero rows.")
        self.H, self.h, self.dim = H_arr, h_arr, H_arr.shape[1]
        self._bbox: tuple[np.ndarray, np.ndarray] | None = None
        self._vertices = _vertices
        if _vertices is None:
            # a polytope must be non-empty: one LP (Chebyshev centre) tells
            res = self._chebyshev()
            if res is None:
                raise ValidationError("The polytope H y <= h given to Polytope is empty.")

    @property
    def n_facets(self) -> int:
        """Number ``m`` of facets (rows of ``H``)."""
        return self.H.shape[0]

    @classmethod
    def from_points(cls, points: ArrayLike, inflate: float = 0.0) -> Polytope:
        """Convex hull of ``points``, each facet pushed out by ``inflate``.

        With ``inflate > 0`` every point within Euclidean distance ``inflate`` of the hull
        lies inside.  Points that span less than ``d`` dimensions (e.g. collinear points
        in the plane) need ``inflate > 0``: the hull is then taken of the points moved
        by ``±inflate`` along every axis, so that it has volume.

        Parameters
        ----------
        points : array_like, shape (N, d)
            The points to enclose.
        inflate : float, default 0.0
            Outward shift of every facet (``>= 0``), in the units of the points.

        Returns
        -------
        Polytope
            The hull; it contains every given point under the filter's own arithmetic.

        Raises
        ------
        ValidationError
            If ``points`` is empty, the points span fewer than ``d`` dimensions while
            ``inflate == 0``, or qhull fails.
        """
        from scipy.spatial import ConvexHull, QhullError

        owner = "Polytope.from_points"
        pts = V.float_array(points, "points", owner, ndim=2)
        inflate = V.positive_float(inflate, "inflate", owner, allow_zero=True)
        n, d = pts.shape
        if n == 0 or d == 0:
            raise ValidationError(f"The 'points' parameter of {owner} must be a non-empty (N, d) array; got shape {pts.shape}.")
        if d == 1:
            lo, hi = pts.min() - inflate, pts.max() + inflate
            if lo == hi:
                raise ValidationError(f"The points given to {owner} are all equal; use inflate > 0.")
            return cls([[1.0], [-1.0]], [hi, -lo])
        span = np.linalg.matrix_rank(pts - pts.mean(axis=0), tol=1e-12 * max(1.0, np.abs(pts).max())) if n > 1 else 0
        work = pts
        if span < d:
            if inflate == 0:
                raise ValidationError(
                    f"The points given to {owner} span only {span} of {d} dimensions, so their hull has no "
                    "volume; pass inflate > 0.")
            cross = np.vstack([np.eye(d), -np.eye(d)]) * inflate
            work = (pts[:, None, :] + cross[None, :, :]).reshape(-1, d)
        try:
            hull = ConvexHull(work)
        except QhullError as exc:
            raise ValidationError(f"The convex hull of the points given to {owner} failed: {exc}") from exc
        normals = hull.equations[:, :d]
        offsets = -hull.equations[:, d]
        norms = np.linalg.norm(normals, axis=1)
        H = normals / norms[:, None]
        h = offsets / norms
        # the hull must hold its own points under the filter's arithmetic (H y summed in
        # coordinate order, no fused multiply-add): lift each offset to the largest H·p
        acc = np.zeros((work.shape[0], H.shape[0]))
        for i in range(d):
            acc = acc + work[:, i:i + 1] * H[None, :, i]
        h = np.maximum(h, acc.max(axis=0)) + inflate
        # qhull may split a facet into coplanar pieces: keep one row per distinct facet
        key = np.round(np.hstack([H, h[:, None]]), 12)
        _, idx = np.unique(key, axis=0, return_index=True)
        idx = np.sort(idx)
        verts = work[hull.vertices]
        poly = cls(H[idx], h[idx], _vertices=verts)
        return poly

    def _chebyshev(self):
        from scipy.optimize import linprog

        norms = np.linalg.norm(self.H, axis=1)
        c = np.zeros(self.dim + 1)
        c[-1] = -1.0
        A = np.hstack([self.H, norms[:, None]])
        res = linprog(c, A_ub=A, b_ub=self.h, bounds=[(None, None)] * self.dim + [(0, None)], method="highs")
        if res.status == 3:   # unbounded radius: the polytope is unbounded but non-empty
            return np.zeros(self.dim)
        if not res.success:
            return None
        return res.x[:-1]

    def _pack(self):
        return {"H": self.H, "h": self.h}

    def _state(self):
        return {"kind": self.kind}, {"H": self.H, "h": self.h}

    def bounding_box(self) -> tuple[np.ndarray, np.ndarray]:
        """Smallest axis-aligned box holding the domain.

        Returns
        -------
        lo, hi : numpy.ndarray, shape (d,)
            Lower and upper corners (``±inf`` along unbounded directions).
        """
        if self._bbox is None:
            from scipy.optimize import linprog

            lo = np.empty(self.dim)
            hi = np.empty(self.dim)
            for i in range(self.dim):
                for sign, out in ((1.0, lo), (-1.0, hi)):
                    c = np.zeros(self.dim)
                    c[i] = sign
                    res = linprog(c, A_ub=self.H, b_ub=self.h, bounds=[(None, None)] * self.dim, method="highs")
                    out[i] = res.x[i] if res.status == 0 else sign * -np.inf
            self._bbox = (lo, hi)
        return self._bbox[0].copy(), self._bbox[1].copy()

    def _sample(self, count, rng):
        return self._rejection(count, rng)

    def _sample_thin(self, count, rng):
        """A polytope thin relative to its bounding box (review 12 #7): uniform points from its own
        triangulation — a simplex chosen by volume, then flat Dirichlet weights of its corners."""
        from scipy.spatial import Delaunay, HalfspaceIntersection, QhullError

        centre = self._chebyshev()
        if centre is None or not np.all(np.isfinite(centre)) or not self.contains(centre):
            return None
        try:
            verts = HalfspaceIntersection(np.hstack([self.H, -self.h[:, None]]), centre).intersections
            tri = Delaunay(verts)
        except (QhullError, ValueError):
            return None
        corners = verts[tri.simplices]                                  # (n_simplices, d + 1, d)
        vol = np.abs(np.linalg.det(corners[:, 1:, :] - corners[:, :1, :]))
        if not np.isfinite(vol).all() or vol.sum() <= 0:
            return None
        out = np.empty((0, self.dim))
        for _ in range(100):           # rounding can put a point on a facet's wrong side: draw again
            k = rng.choice(len(vol), size=2 * (count - out.shape[0]) + 8, p=vol / vol.sum())
            w = rng.dirichlet(np.ones(self.dim + 1), size=k.shape[0])
            cand = np.einsum("nj,njd->nd", w, corners[k])
            out = np.vstack([out, cand[self.contains(cand)]])
            if out.shape[0] >= count:
                return out[:count]
        return None

    def __str__(self):
        rows = []
        for a, b in zip(self.H[:4], self.h[:4]):
            terms = " ".join(f"{c:+.3g}·y{i}" for i, c in enumerate(a))
            rows.append(f"{terms} ≤ {b:.4g}")
        more = f" (+{self.n_facets - 4} more)" if self.n_facets > 4 else ""
        return f"polytope with {self.n_facets} facets: " + "; ".join(rows) + more

    def __repr__(self):
        return f"Polytope(H={self.H.tolist()}, h={self.h.tolist()})"


class Ellipsoid(Domain):
    r"""Closed ellipsoid ``{y : (y - center)ᵀ shape⁻¹ (y - center) <= 1}``.

    Parameters
    ----------
    center : array_like, shape (d,)
        The centre :math:`c`.
    shape : array_like, shape (d, d)
        Symmetric positive definite :math:`S`; the semi-axes are the square roots of
        its eigenvalues (``shape = r² I`` is a ball of radius ``r``).

    Raises
    ------
    ValidationError
        If ``center`` is empty or ``shape`` is not a ``(d, d)`` symmetric positive
        definite matrix.

    See Also
    --------
    Box, Polytope

    Notes
    -----
    .. math:: D = \{y : (y - c)ᵀ S^{-1} (y - c) \le 1\}

    Examples
    --------
    >>> from ctxfilter import Ellipsoid
    >>> disc = Ellipsoid.ball([0.0, 0.0], radius=2.0)
    >>> disc.contains([[2.0, 0.0], [1.5, 1.5]])
    array([ True, False])
    """

    kind = "ellipsoid"

    def __init__(self, center: ArrayLike, shape: ArrayLike) -> None:
        owner = "Ellipsoid"
        c = V.float_array(center, "center", owner, ndim=1)
        if c.size == 0:
            raise ValidationError("The 'center' parameter of Ellipsoid must have at least one coordinate.")
        S, L = V.spd_matrix(shape, "shape", owner, d=c.size)
        self.center, self.shape, self.dim = c, S, c.size
        Linv = np.linalg.inv(L)
        Linv = np.tril(Linv)
        Linv.setflags(write=False)
        self._chol = L
        self._Linv = Linv

    @classmethod
    def ball(cls, center: ArrayLike, radius: float) -> Ellipsoid:
        """The ball of the given radius.

        Parameters
        ----------
        center : array_like, shape (d,)
            Centre of the ball.
        radius : float
            Euclidean radius (``> 0``).

        Returns
        -------
        Ellipsoid
            ``Ellipsoid(center, radius² I)``.
        """
        c = V.float_array(center, "center", "Ellipsoid.ball", ndim=1)
        r = V.positive_float(radius, "radius", "Ellipsoid.ball")
        return cls(c, np.eye(c.size) * r * r)

    def _pack(self):
        return {"ec": self.center, "eL": self._Linv}

    def _state(self):
        return {"kind": self.kind}, {"center": self.center, "shape": self.shape}

    def bounding_box(self) -> tuple[np.ndarray, np.ndarray]:
        """Smallest axis-aligned box holding the domain.

        Returns
        -------
        lo, hi : numpy.ndarray, shape (d,)
            Lower and upper corners (``±inf`` along unbounded directions).
        """
        half = np.sqrt(np.diag(self.shape))
        return self.center - half, self.center + half

    def _sample(self, count, rng):
        d = self.dim
        g = rng.standard_normal((count, d))
        g /= np.linalg.norm(g, axis=1, keepdims=True)
        r = rng.uniform(size=(count, 1)) ** (1.0 / d)
        pts = self.center + (g * r) @ self._chol.T
        # keep exactly inside under the filter's own arithmetic (rounding at the rim)
        bad = ~self.contains(pts)
        if bad.any():
            pts[bad] = self.center
        return pts

    def __str__(self):
        axes = np.sqrt(np.linalg.eigvalsh(self.shape))
        return f"ellipsoid centred at {_vec(self.center)} with semi-axes {_vec(axes)}"

    def __repr__(self):
        return f"Ellipsoid(center={self.center.tolist()}, shape={self.shape.tolist()})"


def domain_from_state(meta: dict, arrays: dict) -> Domain:
    kind = meta.get("kind")
    if kind == "box":
        return Box(arrays["lo"], arrays["hi"])
    if kind == "polytope":
        return Polytope(arrays["H"], arrays["h"])
    if kind == "ellipsoid":
        return Ellipsoid(arrays["center"], arrays["shape"])
    raise ValidationError(f"Unknown domain kind {kind!r}.")
