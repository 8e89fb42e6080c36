"""Packing of models into the kernels' arrays (private): continuous models into one
parameter matrix, symbol models into log transition tables over a compact alphabet."""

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
    """Pack ``(A, b, noise, domain)`` or ``(A, b, noise, domain, step_scale)`` entries.

    ``domain=None`` means all of R^d; ``step_scale`` (default 0) is the slope ``κ`` of
    step-scaled noise (row ``"kap"``; ``flags[F_NOISE_SCALE]`` is set when some model has
    ``κ > 0``, so banks without such models run the kernels' unscaled arithmetic).
    """
    entries = [tuple(e) if len(e) == 5 else (*e, 0.0) for e in entries]
    n = len(entries)
    m = 0
    for _, _, _, dom, _ in entries:
        if dom is not None and dom.kind == "polytope":
            m = max(m, dom.n_facets)
    lay = K.layout(d, m)
    P = np.zeros((lay["_rows"], n))
    flags = np.zeros(K.N_FLAGS, dtype=np.int64)

    def put(name, k, values):
        start, size = lay[name]
        P[start:start + size, k] = np.ravel(values)

    for k, (A, b, noise, dom, kap) in enumerate(entries):
        put("A", k, A)
        put("b", k, b)
        put("kap", k, kap)
        flags[K.F_NOISE_SCALE] |= int(kap > 0.0)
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
    return PackedLinear(frozen(P), d, m, frozen(flags))


def frozen(a: np.ndarray) -> np.ndarray:
    """A read-only view of the writable array ``a`` (its ``base``, which :func:`kernel_arrays` hands the kernels).

    The packed arrays are read-only to their users; the kernels get the writable array
    behind each view, because numba's dispatcher types a writable C-contiguous array from
    a cache and a read-only one through a slower fingerprint (≈ 0.14 µs more per argument,
    measured: a sixth of ``update()``'s dispatch).  The kernels never write them.
    """
    v = a.view()
    v.setflags(write=False)
    return v


_KERNEL_FIELDS = ("P", "flags", "logT", "dom", "log_prior", "pmasks")


def writable(a: np.ndarray) -> np.ndarray:
    """The writable array behind the read-only view ``a`` (:func:`frozen`), or a writable copy."""
    if a.flags.writeable:
        return a
    b = a.base
    if type(b) is np.ndarray and b.flags.writeable and b.shape == a.shape and b.dtype == a.dtype \
            and b.strides == a.strides and b.ctypes.data == a.ctypes.data:
        return b
    return np.array(a)        # no writable array behind it (e.g. unpickled read-only on a worker): a copy


def kernel_arrays(pk):
    """``pk`` (a bank's packed arrays) with the writable array behind each read-only view (see :func:`frozen`).

    Every kernel call of the filter goes through here, so the kernels see one type per
    array whatever the bank kind (one compiled specialisation).
    """
    return pk._replace(**{f: writable(getattr(pk, f)) for f in _KERNEL_FIELDS})


def bank_bytes(P: np.ndarray, logT: np.ndarray, dom: np.ndarray) -> np.ndarray:
    """A bank's ``P``, ``logT`` and ``dom`` in one ``uint8`` buffer: :func:`~ctxfilter._kernels.step_dense`'s bank.

    An int64 header of the three shapes (``K.B_*``), then ``P`` and ``logT`` (float64) and
    ``dom`` (bool), each row-major and starting on 8 bytes (numba's dispatcher unboxes
    every array argument, ≈ 0.06 µs apiece: one buffer instead of three).
    """
    sizes = (8 * K.N_BHEAD, 8 * P.size, 8 * logT.size, (dom.size + 7) // 8 * 8)
    buf = np.zeros(sum(sizes), dtype=np.uint8)
    head = buf[:sizes[0]].view(np.int64)
    head[K.B_P0:K.B_P1 + 1] = P.shape
    head[K.B_T0:K.B_T2 + 1] = logT.shape
    head[K.B_D0:K.B_D1 + 1] = dom.shape
    o = sizes[0]
    buf[o:o + sizes[1]].view(np.float64)[:] = P.ravel()
    o += sizes[1]
    buf[o:o + sizes[2]].view(np.float64)[:] = logT.ravel()
    o += sizes[2]
    buf[o:o + dom.size].view(np.bool_)[:] = dom.ravel()
    return buf


def pack_markov(models, n_symbols: int):
    """``(logT (U', U', n), dom (U', n), symbols)`` for Markov models over ``n_symbols`` symbols.

    The kernels index dense tables, so the tables cover only the symbols some model's
    domain holds (``symbols``, sorted), plus — when that is not the whole alphabet — one
    shared code ``U = len(symbols)`` for every other symbol (in no domain: row, column
    and domain all impossible, exactly as such a symbol is in the full table).  When the
    domains cover the alphabet, ``symbols`` is None and the tables are the full ``(S, S,
    n)`` ones, bit for bit.  Memory: ``8 U'² n`` bytes.
    """
    n = len(models)
    used = np.unique(np.concatenate([m.domain_symbols for m in models]))
    full = used.size == n_symbols
    size = n_symbols if full else used.size + 1
    logT = np.full((size, size, n), -np.inf)
    dom = np.zeros((size, n), dtype=np.bool_)
    table = None if full else used
    for k, m in enumerate(models):
        rows, cols, logp = m.log_transitions()      # domain rows only; their columns are in the domain
        dom[encode_symbols(table, m.domain_symbols), k] = True
        logT[encode_symbols(table, rows), encode_symbols(table, cols), k] = logp
    return logT, dom, (None if full else used)


def encode_symbols(symbols, S: np.ndarray) -> np.ndarray:
    """Kernel codes of validated symbols ``S``: their index in ``symbols``, ``len(symbols)`` if absent."""
    if symbols is None:
        return S
    S = np.asarray(S, dtype=np.int64)
    pos = np.minimum(np.searchsorted(symbols, S), symbols.size - 1)
    return np.where(symbols[pos] == S, pos, symbols.size).astype(np.int64)


def decode_symbol(symbols, code: int) -> int:
    """The symbol of a kernel code (the inverse of :func:`encode_symbols` on the symbols of some domain)."""
    return int(code) if symbols is None else int(symbols[int(code)])
