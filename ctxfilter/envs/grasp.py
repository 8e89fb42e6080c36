r"""The tactile grasp world of Coelho & Grupen (1998, §4.3), in the plane, on pymunk.

Three fingers touch a planar object — a **square**, a **disc** or an equilateral
**triangle** (the 2-D cube, cylinder and prism) — and a *grasp controller* moves a subset
of them over the surface, one **probe** per step, down the gradient of the grasp error:

* finger ``i`` touches the surface at ``p_i`` with outward unit normal ``n_i`` and pushes
  with a unit normal force ``u_i = -n_i``;
* the **grasp error** of a set ``S`` of fingers is the squared norm of the residual
  wrench, force and moment (about the object's centroid ``c``, in units of the object's
  size ``L``), per finger::

      eps_S = ( |sum_i u_i|^2 + (sum_i (p_i - c) x u_i / L)^2 ) / |S|^2

  0 exactly when unit normal forces at the contacts are in equilibrium;
* controller 0 moves fingers {0, 1} (the **2-contact** controller), controller 1 all
  three (the **3-contact** controller); each probe estimates ``d eps / d s_i`` for every
  finger it moves by central differences along the surface (arc length ``s``) and
  slides the finger by ``-eta L^2 grad`` (at most ``max_step L``), times a random factor
  ``1 + probe_noise * xi`` (``xi`` standard normal): probes are imprecise.  A probe that
  made the error of its own finger set larger is retracted (the fingers go back) and the
  controller probes half as far next time; a successful probe doubles the reach again,
  up to 1 — without it, descent oscillates round the sharp corners of the polygons.

The surface geometry is pymunk's: fingers live at a small stand-off outside the object
and every contact point and normal is a ``point_query`` of the object's pymunk shape.
At a vertex of a polygon the normal therefore turns continuously through the vertex's
normal fan (a finger slides round a corner instead of jumping), as it would for a
slightly rounded object.

The **observation** is what the hand feels, ``(eps_2, d eps_2, eps_3, d eps_3)``: the
errors of both finger sets and their change over the last probe (0 at reset) —
the phase space ``(eps, d eps)`` of each controller (``phase_of(k)`` picks controller
``k``'s).  The **action** ``Discrete(2)`` says which controller makes the next probe.

A trial ends (``terminated``) when the probing controller has converged — every finger
it moves moved less than ``step_tol`` — and is truncated after ``max_probes`` probes.
Its **performance** in [0, 1] rewards few probes and a good final grasp::

    performance = 0.5 * (1 - probes / max_probes) + 0.5 * quality,
    quality     = max(0, 1 - mu_min / mu_max),

where ``mu_min`` is the smallest friction coefficient with which the final contacts of
the last controller can hold the object in equilibrium (a linear feasibility problem,
bisected; ``inf`` when no friction suffices).  Rewards add up to the performance:
``-0.5 / max_probes`` per probe, ``0.5 + 0.5 * quality`` on the last one.
Every choice and its reason is in ``docs/grasp.md``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import ArrayLike

from .. import _validate as V
from .._mpl import new_axes
from .._optional import require
from ..errors import ParameterTypeError, ValidationError
from .errors import ResetNeededError

__all__ = ["OBJECTS", "CONTROLLERS", "GraspParams", "GraspEnv", "grasp_error", "min_friction",
           "grasp_controllers", "phase_of", "plot_grasp"]

OBJECTS = ("square", "disc", "triangle")
CONTROLLERS = ((0, 1), (0, 1, 2))        # finger sets of controller 0 (2 contacts) and 1 (3 contacts)
N_FINGERS = 3
EPS_MAX = 4.0          # bound of the grasp error (see GraspEnv.__init__)


@dataclass(frozen=True)
class GraspParams:
    """Parameters of the grasp world (immutable, validated; ``replace(**changes)`` for variants).

    Parameters
    ----------
    objects : tuple of str
        Names from :data:`OBJECTS` a trial draws from (uniformly).
    size : float
        Object size ``L`` (square half-side; disc radius and triangle circumradius are
        scaled to about the same perimeter, see ``docs/grasp.md``).
    standoff : float
        Finger stand-off outside the surface, in units of ``size``.
    eta : float
        Gradient step: a probe slides ``-eta * size**2 * d eps / ds`` (dimensionless).
    max_step : float
        Largest slide per probe, in units of ``size``.
    fd_step : float
        Central-difference step of the gradient estimate, in units of ``size``.
    probe_noise : float
        Standard deviation of the multiplicative probe noise.
    step_tol : float
        A finger that moved less than this (units of ``size``) has converged.
    max_probes : int
        Probes per trial before truncation.
    mu_max : float
        Friction coefficient counted as quality 0 (and above as unstable).

    Raises
    ------
    ValidationError
        If an object name is unknown or a number is out of range.

    Examples
    --------
    >>> from ctxfilter.envs import GraspParams
    >>> GraspParams(objects=("disc",), max_probes=40).replace(size=2.0).size
    2.0
    """

    objects: tuple = OBJECTS
    size: float = 1.0
    standoff: float = 0.02
    eta: float = 0.3
    max_step: float = 0.1
    fd_step: float = 1e-3
    probe_noise: float = 0.2
    step_tol: float = 2e-3
    max_probes: int = 100
    mu_max: float = 1.0

    def __post_init__(self):
        owner = "GraspParams"
        objs = self.objects
        if isinstance(objs, str):
            objs = (objs,)
        try:
            objs = tuple(objs)
        except TypeError:
            raise ParameterTypeError(f"The 'objects' parameter of {owner} must be a sequence of names from "
                                     f"{OBJECTS}; got {self.objects!r}.") from None
        if not objs or any(o not in OBJECTS for o in objs) or len(set(objs)) != len(objs):
            raise ValidationError(f"The 'objects' parameter of {owner} must be distinct names from {OBJECTS}; "
                                  f"got {self.objects!r}.")
        object.__setattr__(self, "objects", objs)
        for name in ("size", "eta", "max_step", "fd_step", "step_tol", "mu_max"):
            object.__setattr__(self, name, V.positive_float(getattr(self, name), name, owner))
        for name in ("standoff", "probe_noise"):
            object.__setattr__(self, name, V.positive_float(getattr(self, name), name, owner, allow_zero=True))
        if self.standoff == 0.0:
            raise ValidationError(f"The 'standoff' parameter of {owner} must be > 0 (normals at vertices need it); "
                                  f"got 0.")
        if self.fd_step >= self.max_step:
            raise ValidationError(f"The 'fd_step' parameter of {owner} must be smaller than max_step "
                                  f"({self.max_step}); got {self.fd_step}.")
        if self.step_tol >= self.max_step:
            raise ValidationError(f"The 'step_tol' parameter of {owner} must be smaller than max_step "
                                  f"({self.max_step}): otherwise every trial ends after one probe; got {self.step_tol}.")
        object.__setattr__(self, "max_probes", V.integer(self.max_probes, "max_probes", owner, minimum=1))

    def replace(self, **changes) -> GraspParams:
        """A copy with some parameters changed (validated like the constructor).

        Parameters
        ----------
        **changes
            Fields and their new values.

        Returns
        -------
        GraspParams
            The copy.
        """
        return dataclasses.replace(self, **changes)


# ----------------------------------------------------------------------------- geometry

def _vertices(name: str, size: float, angle: float):
    """Polygon vertices (counter-clockwise) of ``name`` rotated by ``angle``; None for the disc."""
    if name == "square":
        base = [(1, 1), (-1, 1), (-1, -1), (1, -1)]
        pts = np.array(base, dtype=float) * size
    elif name == "triangle":
        r = size * 8.0 / (3.0 * math.sqrt(3.0))          # perimeter 8 L, like the square
        a = np.pi / 2 + 2 * np.pi * np.arange(3) / 3
        pts = r * np.column_stack([np.cos(a), np.sin(a)])
    else:
        return None
    c, s = math.cos(angle), math.sin(angle)
    rot = np.array([[c, -s], [s, c]])
    return pts @ rot.T


def _disc_radius(size: float) -> float:
    return size * 4.0 / math.pi                         # perimeter 8 L, like the square


def make_shape(name: str, size: float = 1.0, angle: float = 0.0):
    """The pymunk shape of object ``name`` (on a static body of its own space), centroid at the origin."""
    pymunk = require("pymunk", "GraspEnv")
    if name not in OBJECTS:
        raise ValidationError(f"The 'name' parameter of make_shape must be one of {OBJECTS}; got {name!r}.")
    space = pymunk.Space()
    body = space.static_body
    verts = _vertices(name, size, angle)
    if verts is None:
        shape = pymunk.Circle(body, _disc_radius(size))
    else:
        shape = pymunk.Poly(body, [tuple(v) for v in verts], radius=0.0)
    space.add(shape)
    return shape


class _Surface:
    """Contact geometry on one pymunk shape: projection of fingers, contact points, normals."""

    def __init__(self, shape, standoff: float):
        self.shape = shape
        self.standoff = float(standoff)

    def contact(self, f):
        """(contact point, outward unit normal) of a finger at ``f``.

        pymunk's gradient points out of the object also for a point inside it (a starting
        point given in ``reset`` options); after placement fingers stay outside: the
        object is convex, and a finger at the stand-off sliding along its tangent stays
        beyond the supporting line.
        """
        q = self.shape.point_query((float(f[0]), float(f[1])))
        p = np.array([q.point.x, q.point.y])
        n = np.array([q.gradient.x, q.gradient.y])
        return p, n / math.hypot(n[0], n[1])

    def place(self, f):
        """Put a finger near ``f`` at the stand-off from the surface; returns (finger, point, normal)."""
        p, n = self.contact(f)
        return p + self.standoff * n, p, n

    def slide(self, f, n, ds):
        """The finger at ``f`` (normal ``n``) slid by arc length ``ds`` (counter-clockwise positive)."""
        t = np.array([-n[1], n[0]])
        return self.place(f + ds * t)


def _contacts(points, normals, owner):
    P = V.float_array(points, "points", owner, ndim=2)
    N = V.float_array(normals, "normals", owner, ndim=2)
    if P.shape[1] != 2 or P.shape[0] < 1:
        raise ValidationError(f"The 'points' parameter of {owner} must have shape (k, 2) with k >= 1; got {P.shape}.")
    if N.shape != P.shape:
        raise ValidationError(f"The 'normals' parameter of {owner} must have the shape of 'points' {P.shape}; "
                              f"got {N.shape}.")
    if not (np.all(np.isfinite(P)) and np.all(np.isfinite(N))):
        raise ValidationError(f"The 'points' and 'normals' parameters of {owner} must be finite.")
    if np.any(np.abs(np.hypot(N[:, 0], N[:, 1]) - 1.0) > 1e-6):
        raise ValidationError(f"The 'normals' parameter of {owner} must hold unit vectors; got norms "
                              f"{np.round(np.hypot(N[:, 0], N[:, 1]), 6).tolist()}.")
    return P, N


def grasp_error(points: ArrayLike, normals: ArrayLike, size: float = 1.0) -> float:
    r"""``eps`` of contacts at ``points`` (k, 2) with outward unit ``normals`` (k, 2), centroid at the origin.

    Parameters
    ----------
    points : array_like, shape (k, 2)
        Contact points.
    normals : array_like, shape (k, 2)
        Outward unit normals at the contacts.
    size : float, default 1.0
        The object size ``L`` (the moment is in units of ``L``).

    Returns
    -------
    float
        The grasp error ``eps`` (0 exactly at equilibrium of unit normal forces).

    Notes
    -----
    .. math:: ε = \frac{\bigl|\sum_i u_i\bigr|^2 + \bigl(\sum_i p_i \times u_i / L\bigr)^2}{k^2},
              \qquad u_i = -n_i .

    Examples
    --------
    >>> from ctxfilter.envs.grasp import grasp_error
    >>> grasp_error([[1, 0], [-1, 0]], [[1, 0], [-1, 0]])      # two opposite pushes: equilibrium
    0.0
    """
    P, N = _contacts(points, normals, "grasp_error")
    return _grasp_error(P.tolist(), N.tolist(), V.positive_float(size, "size", "grasp_error"))


def _grasp_error(points, normals, size):
    fx = fy = m = 0.0
    k = 0
    for (px, py), (nx, ny) in zip(points, normals):      # plain floats: k <= 3, numpy would cost more
        fx -= nx
        fy -= ny
        m -= px * ny - py * nx
        k += 1
    m /= size
    return (fx * fx + fy * fy + m * m) / (k * k)


def _equilibrium_system(points, normals, size):
    """``A x = b`` for ``x = (c_1..c_k, a_1..a_k)``: zero net force and moment, ``sum c = 1``."""
    P = np.asarray(points, dtype=float)
    N = np.asarray(normals, dtype=float)
    k = P.shape[0]
    u = -N
    t = np.column_stack([-N[:, 1], N[:, 0]])
    A = np.zeros((4, 2 * k))
    A[0, :k], A[0, k:] = u[:, 0], t[:, 0]
    A[1, :k], A[1, k:] = u[:, 1], t[:, 1]
    A[2, :k] = (P[:, 0] * u[:, 1] - P[:, 1] * u[:, 0]) / size
    A[2, k:] = (P[:, 0] * t[:, 1] - P[:, 1] * t[:, 0]) / size
    A[3, :k] = 1.0
    return A, np.array([0.0, 0.0, 0.0, 1.0]), k


def _friction_rows(x0, Nul, k, mu):
    """``G y <= h`` on the null-space coordinates ``y``: ``c_i >= 0`` and ``|a_i| <= mu c_i``."""
    c0, a0 = x0[:k], x0[k:]
    Cn, An = Nul[:k], Nul[k:]
    G = np.vstack([-Cn, An - mu * Cn, -An - mu * Cn])
    h = np.concatenate([c0, mu * c0 - a0, mu * c0 + a0])
    return G, h


def _feasible_low_dim(x0, Nul, k, mu, slack):
    """Is ``{y : G y <= h}`` non-empty?  Exact for null spaces of dimension 0, 1 and 2."""
    m = Nul.shape[1]
    G, h = _friction_rows(x0, Nul, k, mu)
    if m == 0:
        return bool(np.all(h >= -slack))
    if m == 1:
        g = G[:, 0]
        pos, neg, zero = g > 1e-12, g < -1e-12, np.abs(g) <= 1e-12
        if np.any(h[zero] < -slack):
            return False
        hi = np.min(h[pos] / g[pos]) if pos.any() else np.inf
        lo = np.max(h[neg] / g[neg]) if neg.any() else -np.inf
        return bool(lo <= hi + slack)
    # m == 2: the region is bounded (sum c = 1, |a_i| <= mu c_i), so if it is not empty one of
    # the intersections of two constraint lines lies in it
    i, j = np.triu_indices(G.shape[0], 1)
    det = G[i, 0] * G[j, 1] - G[i, 1] * G[j, 0]
    ok = np.abs(det) > 1e-12
    i, j, det = i[ok], j[ok], det[ok]
    y0 = (h[i] * G[j, 1] - G[i, 1] * h[j]) / det
    y1 = (G[i, 0] * h[j] - h[i] * G[j, 0]) / det
    viol = G @ np.vstack([y0, y1]) - h[:, None]
    return bool(np.any(np.all(viol <= slack, axis=0)))


def min_friction(points: ArrayLike, normals: ArrayLike, size: float = 1.0, *, mu_max: float = 1.0, tol: float = 1e-4) -> float:
    """Smallest Coulomb friction coefficient with which the contacts can hold the object.

    The least ``mu`` (to ``tol``) for which contact forces ``f_i = c_i u_i + a_i t_i``
    (``u_i = -n_i`` inward, ``t_i`` the tangent) exist with ``c_i >= 0``, ``sum c_i = 1``,
    ``|a_i| <= mu c_i`` and zero net force and moment; ``inf`` when even ``mu_max`` does
    not suffice.  For each ``mu`` this is a linear feasibility problem on the solutions of
    the four equilibrium equations; on their null space (dimension ``2k - 4`` for ``k``
    contacts in general position) it is solved exactly for dimensions up to 2 (vertex
    enumeration), by linear programming (HiGHS) above; ``mu`` is bisected.

    Parameters
    ----------
    points : array_like, shape (k, 2)
        Contact points (centroid at the origin).
    normals : array_like, shape (k, 2)
        Outward unit normals.
    size : float, default 1.0
        The object size ``L``.
    mu_max : float, default 1.0
        The largest coefficient tried.
    tol : float, default 1e-4
        Bisection tolerance.

    Returns
    -------
    float
        The least ``mu``, or ``inf``.
    """
    owner = "min_friction"
    points, normals = _contacts(points, normals, owner)
    size = V.positive_float(size, "size", owner)
    mu_max = V.positive_float(mu_max, "mu_max", owner)
    tol = V.positive_float(tol, "tol", owner)
    A, b, k = _equilibrium_system(points, normals, size)
    slack = 1e-10
    x0, *_ = np.linalg.lstsq(A, b, rcond=None)
    if np.max(np.abs(A @ x0 - b)) > 1e-9:
        return math.inf                       # no equilibrium of any contact forces
    U, sv, Vt = np.linalg.svd(A)
    rank = int(np.sum(sv > 1e-10 * max(sv[0], 1.0)))
    Nul = Vt[rank:].T
    if Nul.shape[1] <= 2:
        def feasible(mu):
            return _feasible_low_dim(x0, Nul, k, mu, slack)
    else:
        feasible = _lp_feasibility(A, b, k)
    return _least_mu(feasible, mu_max, tol)


def _lp_feasibility(A, b, k):
    """``feasible(mu)`` answered by HiGHS: do contact forces within friction ``mu`` solve ``A x = b``?"""
    from scipy.optimize import linprog

    bounds = [(0.0, None)] * k + [(None, None)] * k
    eye = np.eye(k)

    def feasible(mu):
        A_ub = np.block([[-mu * eye, eye], [-mu * eye, -eye]])       # a_i - mu c_i <= 0, -a_i - mu c_i <= 0
        res = linprog(np.zeros(2 * k), A_ub=A_ub, b_ub=np.zeros(2 * k), A_eq=A, b_eq=b, bounds=bounds,
                      method="highs")
        return res.status == 0

    return feasible


def _least_mu(feasible, mu_max, tol):
    """The least ``mu`` in ``[0, mu_max]`` (to ``tol``) with ``feasible(mu)``, bisected; ``inf`` if none."""
    if not feasible(mu_max):
        return math.inf
    if feasible(0.0):
        return 0.0
    lo, hi = 0.0, mu_max
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        if not lo < mid < hi:            # adjacent doubles: nothing left to bisect
            break
        if feasible(mid):
            hi = mid
        else:
            lo = mid
    return hi


# ----------------------------------------------------------------------------- the env

class GraspEnv(gym.Env):
    r"""The grasp world as a ``gymnasium.Env`` (see the module notes).

    ``reset(seed=..., options={"object": name, "angle": a, "fingers": (3, 2) array})``
    draws the object (uniformly from ``params.objects``), its orientation and the three
    fingers' positions (each the surface point nearest a random far point) unless the
    options fix them.  ``info`` holds ``object``, ``probes``, ``epsilon`` (both finger
    sets), and at the end of a trial ``mu_min``, ``quality``, ``performance`` and
    ``controller`` (the one whose final grasp was scored).

    Parameters
    ----------
    params : GraspParams, optional
        The world's parameters (default ``GraspParams()``).
    **changes
        Shortcuts for ``params.replace(...)`` (e.g. ``GraspEnv(objects=("disc",))``).

    Raises
    ------
    ParameterTypeError
        If ``params`` is not a GraspParams.

    See Also
    --------
    grasp_composite : learns when to switch between the two controllers.

    Notes
    -----
    The grasp error of finger set :math:`S` (unit normal forces :math:`u_i = -n_i` at
    contacts :math:`p_i`, object centroid :math:`c`, size :math:`L`) is

    .. math:: ε_S = \frac{\bigl|\sum_{i \in S} u_i\bigr|^2
              + \bigl(\sum_{i \in S} (p_i - c) \times u_i / L\bigr)^2}{|S|^2},

    and a trial's performance is
    :math:`0.5\,(1 - \text{probes}/\text{max\_probes}) + 0.5\,\text{quality}`.

    Examples
    --------
    >>> from ctxfilter.envs import GraspEnv
    >>> env = GraspEnv(objects=("square",))
    >>> obs, info = env.reset(seed=0)
    >>> obs.shape, info["object"]
    ((4,), 'square')
    >>> obs, reward, terminated, truncated, info = env.step(1)      # one probe of the 3-contact controller
    >>> info["probes"]
    1
    """

    metadata = {"render_modes": []}

    def __init__(self, params: GraspParams | None = None, **changes):
        if params is None:
            params = GraspParams(**changes)
        elif not isinstance(params, GraspParams):
            raise ParameterTypeError(f"The 'params' parameter of GraspEnv must be a GraspParams; got "
                                     f"{type(params).__name__}.")
        elif changes:
            params = params.replace(**changes)
        self.params = params
        # eps <= 1 + (largest |p| / L)^2 < 4 (the triangle's circumradius is 1.54 L)
        self.observation_space = spaces.Box(low=np.array([0.0, -EPS_MAX, 0.0, -EPS_MAX]),
                                            high=np.full(4, EPS_MAX), dtype=np.float64)
        self.action_space = spaces.Discrete(len(CONTROLLERS))
        self._surface: _Surface | None = None
        self.object = None
        self.angle = 0.0
        self.fingers = np.zeros((N_FINGERS, 2))
        self.points = np.zeros((N_FINGERS, 2))
        self.normals = np.zeros((N_FINGERS, 2))
        self.probes = 0
        self._scale = [1.0] * len(CONTROLLERS)
        self._eps = np.zeros(2)
        self._done = True

    # --- state
    def errors(self) -> np.ndarray:
        """The grasp errors of both finger sets at the current contacts.

        Returns
        -------
        numpy.ndarray, shape (2,)
            ``(eps_2, eps_3)``.
        """
        L = self.params.size
        P, N = self.points.tolist(), self.normals.tolist()
        return np.array([_grasp_error([P[i] for i in S], [N[i] for i in S], L) for S in CONTROLLERS])

    def _obs(self, prev):
        e = self._eps
        return np.array([e[0], e[0] - prev[0], e[1], e[1] - prev[1]], dtype=np.float64)

    def _info(self):
        return {"object": self.object, "probes": self.probes, "epsilon": self._eps.copy()}

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        """Place an object and the fingers at random (unless ``options`` fix them).

        Parameters
        ----------
        seed : int, optional
            Seeds the env's ``np_random``.
        options : dict, optional
            ``"object"`` (a name of :data:`OBJECTS`), ``"angle"`` (radians) and
            ``"fingers"`` (a ``(3, 2)`` array of far points).

        Returns
        -------
        observation : numpy.ndarray, shape (4,)
            ``(eps_2, 0, eps_3, 0)``.
        info : dict
            ``object``, ``probes``, ``epsilon``.

        Raises
        ------
        ValidationError
            If an option is unknown or invalid.
        """
        if seed is not None:      # gymnasium's own error is less clear (and it refuses NumPy integers)
            seed = V.integer(seed, "seed", "GraspEnv.reset", minimum=0)
        super().reset(seed=seed)
        p = self.params
        options = dict(options or {})
        unknown = set(options) - {"object", "angle", "fingers"}
        if unknown:
            raise ValidationError(f"The 'options' parameter of GraspEnv.reset takes 'object', 'angle' and 'fingers'; "
                                  f"got {sorted(unknown)}.")
        rng = self.np_random
        obj = options.get("object")
        if obj is None:
            obj = p.objects[int(rng.integers(len(p.objects)))]
        elif obj not in OBJECTS:
            raise ValidationError(f"options['object'] of GraspEnv.reset must be one of {OBJECTS}; got {obj!r}.")
        angle = options.get("angle")
        if angle is None:
            angle = float(rng.uniform(0.0, 2 * np.pi))
        else:
            if isinstance(angle, (bool, np.bool_)) or not isinstance(angle, (int, float, np.integer, np.floating)) \
                    or not math.isfinite(float(angle)):
                raise ValidationError(f"options['angle'] of GraspEnv.reset must be a finite number (radians); "
                                      f"got {angle!r}.")
            angle = float(angle)
        self.object, self.angle = obj, angle
        self._surface = _Surface(make_shape(obj, p.size, angle), p.standoff * p.size)
        fingers = options.get("fingers")
        if fingers is None:
            phi = rng.uniform(0.0, 2 * np.pi, size=N_FINGERS)
            far = 4.0 * p.size * np.column_stack([np.cos(phi), np.sin(phi)])
        else:
            far = V.float_array(fingers, "options['fingers']", "GraspEnv.reset", ndim=2)
            if far.shape != (N_FINGERS, 2):
                raise ValidationError(f"options['fingers'] of GraspEnv.reset must have shape ({N_FINGERS}, 2); "
                                      f"got {far.shape}.")
        for i in range(N_FINGERS):
            self.fingers[i], self.points[i], self.normals[i] = self._surface.place(far[i])
        self.probes = 0
        self._scale = [1.0] * len(CONTROLLERS)
        self._eps = self.errors()
        self._done = False
        return self._obs(self._eps), self._info()

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict]:
        """One probe of a controller.

        Parameters
        ----------
        action : int
            The controller: 0 (2-contact) or 1 (3-contact).

        Returns
        -------
        observation : numpy.ndarray, shape (4,)
            ``(eps_2, d eps_2, eps_3, d eps_3)``.
        reward : float
            ``-0.5 / max_probes`` per probe, plus ``0.5 + 0.5 quality`` at the end.
        terminated : bool
            The probing controller converged.
        truncated : bool
            ``max_probes`` reached.
        info : dict
            See the class docstring.

        Raises
        ------
        ValidationError
            If ``action`` is not a controller index.
        ResetNeededError
            Before :meth:`reset` or after the trial ended (a :class:`~ctxfilter.ValidationError`
            and a ``gymnasium.error.ResetNeeded``).
        """
        if self._done:
            raise ResetNeededError("GraspEnv.step was called before reset() or after the trial ended; "
                                   "call reset() first.")
        if isinstance(action, (bool, np.bool_)) or not self.action_space.contains(action):
            a = np.asarray(action)
            if isinstance(action, (bool, np.bool_)) or not (
                    a.shape == () and np.issubdtype(a.dtype, np.integer) and 0 <= int(a) < len(CONTROLLERS)):
                raise ValidationError(f"The 'action' parameter of GraspEnv.step must be a controller index in "
                                      f"[0, {len(CONTROLLERS)}); got {action!r}.")
        ctrl = int(action)
        p = self.params
        L = p.size
        S = CONTROLLERS[ctrl]
        surf = self._surface
        assert surf is not None     # set by reset(); _done guards the unset state
        h = p.fd_step * L
        moves = np.zeros(len(S))
        base_P = self.points[list(S)].tolist()           # Python floats: the same IEEE arithmetic, faster
        base_N = self.normals[list(S)].tolist()
        for j, i in enumerate(S):
            grads = []
            for sign in (1.0, -1.0):
                _, pi, ni = surf.slide(self.fingers[i], self.normals[i], sign * h)
                P = list(base_P)
                Nn = list(base_N)
                P[j], Nn[j] = pi.tolist(), ni.tolist()
                grads.append(_grasp_error(P, Nn, L))
            g = (grads[0] - grads[1]) / (2 * h)
            # eta is dimensionless: g = d eps / ds scales as 1/L, so the step is eta L^2 g
            ds = min(max(-p.eta * L * L * g, -p.max_step * L), p.max_step * L)
            moves[j] = self._scale[ctrl] * ds * (1.0 + p.probe_noise * float(self.np_random.standard_normal()))
        # all fingers of the set move at once, each along its own gradient estimate
        idx = list(S)
        saved = (self.fingers[idx].copy(), self.points[idx].copy(), self.normals[idx].copy())
        for j, i in enumerate(S):
            self.fingers[i], self.points[i], self.normals[i] = surf.slide(self.fingers[i], self.normals[i], moves[j])
        prev = self._eps
        new = self.errors()
        if new[ctrl] > prev[ctrl]:
            # the probe made this set's grasp worse: retract, and probe half as far next time
            self.fingers[idx], self.points[idx], self.normals[idx] = saved
            self._scale[ctrl] *= 0.5
            new = prev.copy()
        else:
            self._scale[ctrl] = min(1.0, 2.0 * self._scale[ctrl])
        self._eps = new
        self.probes += 1
        terminated = bool(np.max(np.abs(moves)) < p.step_tol * L)
        truncated = (not terminated) and self.probes >= p.max_probes
        info = self._info()
        reward = -0.5 / p.max_probes
        if terminated or truncated:
            mu = min_friction(self.points[list(S)], self.normals[list(S)], L, mu_max=p.mu_max)
            quality = max(0.0, 1.0 - mu / p.mu_max) if math.isfinite(mu) else 0.0
            perf = 0.5 * (1.0 - self.probes / p.max_probes) + 0.5 * quality
            reward += 0.5 + 0.5 * quality
            info.update(mu_min=mu, quality=quality, performance=perf, controller=ctrl)
            self._done = True
        return self._obs(prev), float(reward), terminated, truncated, info


class _Phase:
    """Observation -> ``(eps, d eps)`` of one controller (a picklable callable, for process executors)."""

    def __init__(self, k: int):
        self.k = k

    def __call__(self, obs):
        o = np.asarray(obs, dtype=float)
        if o.shape != (4,):
            raise ValidationError(f"phase_of({self.k}) expects a GraspEnv observation of shape (4,); got shape "
                                  f"{o.shape}.")
        return o[2 * self.k:2 * self.k + 2]

    def __repr__(self):
        return f"phase_of({self.k})"


def phase_of(controller: int) -> Callable[[np.ndarray], np.ndarray]:
    """The observation -> phase point ``(eps, d eps)`` map of ``controller`` (0: 2 contacts, 1: 3).

    Parameters
    ----------
    controller : int
        0 (2-contact) or 1 (3-contact).

    Returns
    -------
    callable
        ``obs (4,) -> (eps, d eps)`` of that controller's finger set.

    Raises
    ------
    ValidationError
        If ``controller`` is not 0 or 1.
    """
    if isinstance(controller, (bool, np.bool_)) or not isinstance(controller, (int, np.integer)) \
            or controller not in (0, 1):
        raise ValidationError(f"The 'controller' parameter of phase_of must be 0 or 1; got {controller!r}.")
    return _Phase(int(controller))


class _Fixed:
    """A controller that always makes its probes itself (a picklable callable)."""

    def __init__(self, k: int):
        self.k = int(k)

    def __call__(self, obs):
        return self.k

    def __repr__(self):
        return f"grasp controller {self.k} ({len(CONTROLLERS[self.k])} contacts)"


def grasp_controllers() -> dict:
    """``{0: 2-contact controller, 1: 3-contact controller}`` as callables ``obs -> action`` for sampling.

    Returns
    -------
    dict
        Policy -> controller callable.
    """
    return {k: _Fixed(k) for k in range(len(CONTROLLERS))}


# ----------------------------------------------------------------------------- picture
def plot_grasp(env: GraspEnv, ax: Any = None, *, fingers: Sequence[int] | None = None, title: bool = True,
               figsize: tuple[float, float] = (3.6, 3.6)) -> Any:
    """Draw a :class:`~ctxfilter.envs.GraspEnv`'s object and fingers (after ``reset``).

    Each finger of ``fingers`` (default: all three) is a dot at its contact point with an
    arrow for its unit inward push ``u_i = -n_i``; the title gives both finger sets'
    errors.  Returns the axes.

    Parameters
    ----------
    env : GraspEnv
        A reset environment.
    ax : matplotlib.axes.Axes, optional
        Where to draw (default: a new figure).
    fingers : sequence of int, optional
        The fingers to draw (default: all three).
    title : bool, default True
        Write both finger sets' errors as the title.
    figsize : tuple of float, default (3.6, 3.6)
        Size of a new figure.

    Returns
    -------
    matplotlib.axes.Axes
        The axes drawn on.
    """
    title = V.flag(title, "title", "plot_grasp")
    patches = require("matplotlib.patches", "plot_grasp")
    Circle, Polygon = patches.Circle, patches.Polygon
    base = getattr(env, "unwrapped", env)         # gymnasium.make(...) wraps the env
    if not isinstance(base, GraspEnv):
        raise ParameterTypeError(f"The 'env' parameter of plot_grasp must be a GraspEnv (or a wrapper of one); got "
                                 f"{type(env).__name__}.")
    env = base
    if env.object is None:
        raise ValidationError("plot_grasp needs a GraspEnv that has been reset.")
    idx = [0, 1, 2] if fingers is None else list(fingers)
    if not idx or any(isinstance(i, (bool, np.bool_)) or not isinstance(i, (int, np.integer)) or i not in (0, 1, 2)
                      for i in idx):
        raise ValidationError(f"The 'fingers' parameter of plot_grasp must hold finger indices 0-2; got {fingers!r}.")
    idx = [int(i) for i in idx]
    ax = new_axes(ax, figsize, "plot_grasp")
    L = env.params.size
    verts = _vertices(env.object, L, env.angle)
    if verts is None:
        ax.add_patch(Circle((0, 0), _disc_radius(L), fc="#dde6f0", ec="#4c72b0", lw=1.5))
    else:
        ax.add_patch(Polygon(verts, closed=True, fc="#dde6f0", ec="#4c72b0", lw=1.5))
    colors = ("#c44e52", "#55a868", "#8172b2")
    for i in idx:
        p, n = env.points[i], env.normals[i]
        ax.plot(*p, "o", color=colors[i], ms=6, zorder=3)
        ax.annotate("", xy=p, xytext=p + 0.45 * L * n, arrowprops={"arrowstyle": "->", "color": colors[i], "lw": 1.5})
        ax.text(*(p + 0.62 * L * n), str(i), color=colors[i], ha="center", va="center", fontsize=9)
    r = 2.3 * L            # room for the labels beyond the triangle's vertices (1.54 L from the centre)
    ax.set_xlim(-r, r)
    ax.set_ylim(-r, r)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    if title:
        e = env.errors()
        ax.set_title(f"{env.object}: " + ", ".join(f"eps{len(S)} {v:.3f}" for S, v in zip(CONTROLLERS, e)),
                     fontsize=9)
    return ax
