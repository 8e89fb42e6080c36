"""Packing of continuous models into the kernels' parameter matrix (private)."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from . import _kernels as K


class PackedLinear(NamedTuple):
    P: np.ndarray        # (R, n) float64: one row per parameter, one column per model
    d: int
    m: int               # max facets over the polytope domains
    flags: np.ndarray    # (N_FLAGS,) int64


def pack_linear(entries, d: int) -> PackedLinear:
    """Pack ``(A, b, noise, domain)`` entries; ``domain=None`` means all of R^d."""
    n = len(entries)
    m = 0
    for _, _, _, dom in entries:
        if dom is not None and dom.kind == "polytope":
            m = max(m, dom.n_facets)
    lay = K.layout(d, m)
    P = np.zeros((lay["_rows"], n))
    flags = np.zeros(K.N_FLAGS, dtype=np.int64)

    def put(name, k, values):
        start, size = lay[name]
        P[start:start + size, k] = np.ravel(values)

    for k, (A, b, noise, dom) in enumerate(entries):
        put("A", k, A)
        put("b", k, b)
        nz = noise._pack()
        put("Linv", k, nz["Linv"])
        put("r2", k, nz["r2"])
        put("nh", k, nz["nh"])
        put("logc", k, nz["logc"])
        flags[K.F_NOISE_ELL] |= int(np.isfinite(nz["r2"]))
        flags[K.F_NOISE_BOX] |= int(np.all(np.isfinite(nz["nh"])))
        put("lo", k, np.full(d, -np.inf))
        put("hi", k, np.full(d, np.inf))
        put("ec", k, np.zeros(d))
        put("eL", k, np.zeros((d, d)))
        Hk = np.zeros((m, d))
        hk = np.full(m, np.inf)
        if dom is not None:
            dp = dom._pack()
            if dom.kind == "box":
                put("lo", k, dp["lo"])
                put("hi", k, dp["hi"])
                flags[K.F_DOM_BOX] = 1
            elif dom.kind == "polytope":
                f = dom.n_facets
                Hk[:f] = dp["H"]
                hk[:f] = dp["h"]
            elif dom.kind == "ellipsoid":
                put("ec", k, dp["ec"])
                put("eL", k, dp["eL"])
                flags[K.F_DOM_ELL] = 1
        put("H", k, Hk)
        put("h", k, hk)
    P.setflags(write=False)
    flags.setflags(write=False)
    return PackedLinear(P, d, m, flags)
