"""run()'s phase-plane kernel (``run_plane``, issue 12's cold compile) gives the general path's results, bit for bit.

A first ``run()`` of a d = 2 bank without step-scaled noise compiles only ``run_plane`` and a
few leaves; every result field and the final state must be those of the general path
(``run_one`` through a list trajectory), on random phase-plane banks of every kind of
domain and noise, every ``on_empty``, with restarts, emptied sets and long lazily
normalised blocks.  The general path itself is checked against the NumPy reference twin in
``test_filter_reference.py``.
"""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import ctxfilter as cf
from ctxfilter import _kernels as K
from strategies import banks, trajectory


def _fields(res):
    return (res.policy, res.context_ids.tolist(), res.context_sets, None if res.mu is None else res.mu.tobytes(),
            res.change_points.tolist(), res.restarts.tolist(),
            None if res.log_likelihoods is None else res.log_likelihoods.tobytes(), res.log_likelihood,
            res.final_log_mu.tobytes(), res.skipped.tolist())


def _state(f):
    if f.policy is None:                       # never reset (a first run() that raised): nothing to read
        return None
    return (f.log_mu.tobytes(), f.context, f.policy, f.changed, f.restarted, f.skipped, f.log_likelihood)


def _same_as_general(bank, zs, policy, on_empty):
    plane = cf.ContextFilter(bank, on_empty=on_empty)
    general = cf.ContextFilter(bank, on_empty=on_empty, registry=plane.registry)
    assert plane._plane_head is not None
    seen = []
    for mu in (True, False):
        try:
            want = general.run(zs.tolist(), policy, return_mu=mu)        # a list: the general path (run_one)
        except cf.EmptyContextError as exc:
            with pytest.raises(cf.EmptyContextError) as got:
                plane.run(zs, policy, return_mu=mu)
            assert got.value.step == exc.step and str(got.value) == str(exc)
            assert _state(plane) == _state(general)
            continue
        got = plane.run(zs, policy, return_mu=mu)
        assert _fields(got) == _fields(want)
        seen.append(got)
        assert _state(plane) == _state(general)
        z = zs[-1] + 0.01                                                # update() continues from the same state
        outcome = []
        for f in (plane, general):
            try:
                f.update(z)
                outcome.append(None)
            except cf.EmptyContextError as exc:
                outcome.append(str(exc))
        assert outcome[0] == outcome[1] and _state(plane) == _state(general)
    return seen


@given(bank=banks(kind="linear", dim=2, max_models=12), seed=st.integers(0, 2 ** 32 - 1), T=st.integers(1, 300),
       p_jump=st.sampled_from([0.0, 0.02, 0.2]), on_empty=st.sampled_from(["reset", "keep", "raise"]))
def test_run_plane_is_the_general_path_bit_for_bit(bank, seed, T, p_jump, on_empty):
    rng = np.random.default_rng(seed)
    policy = int(rng.choice(bank.policies))
    zs = np.ascontiguousarray(trajectory(bank, rng, T, p_missing=0.0, p_jump=p_jump, policy=policy))
    _same_as_general(bank, zs, policy, on_empty)


def _wide_bank(n, domain):
    A = np.array([[0.9, 0.1], [-0.1, 0.9]])
    return cf.ModelBank([cf.LinearPhaseModel(A, [0.02 * k, 0.0], cf.TruncatedGaussian(0.01 * np.eye(2), 3.0 + k % 5),
                                             domain) for k in range(n)])


@pytest.mark.parametrize("on_empty", ["reset", "keep", "raise"])
def test_run_plane_wide_banks_and_long_trajectories(on_empty):
    """Context sets of two mask words, polytope and ellipse domains, and trajectories longer than
    128 steps (the pairwise total's stack) and than run_dense's 32,768 model-steps."""
    rng = np.random.default_rng(5)
    seen = []
    tri = cf.Polytope.from_points([[-6.0, -6.0], [6.0, -6.0], [0.0, 8.0]])
    for bank in (_wide_bank(70, cf.Box([-5, -5], [5, 5])), _wide_bank(9, tri), _wide_bank(5, cf.Ellipsoid.ball([0, 0], 4))):
        for T in (1, 2, 129, 130, 700, 4000):
            zs = np.cumsum(0.05 * rng.standard_normal((T, 2)), axis=0)
            if T > 200:
                zs[T // 2:] += 0.5                                     # a jump: sets change, maybe empty
            seen += _same_as_general(bank, zs, 0, on_empty)
    assert any(len(r.change_points) for r in seen)                     # sets changed on the way
    if on_empty == "reset":
        assert any(len(r.restarts) for r in seen)                      # and emptied


def test_run_plane_serves_the_plane_only():
    """The kernel is taken for d = 2 banks without step-scaled noise; the rest keep run_dense / run_one."""
    A2 = 0.9 * np.eye(2)
    plain = cf.ModelBank([cf.LinearPhaseModel(A2, [0.0, 0.0], cf.TruncatedGaussian(0.01 * np.eye(2), 3.0),
                                              cf.Box([-1, -1], [1, 1]))])
    scaled = cf.ModelBank([cf.LinearPhaseModel(A2, [0.0, 0.0], cf.TruncatedGaussian(0.01 * np.eye(2), 3.0),
                                               cf.Box([-1, -1], [1, 1]), step_scale=0.5)])
    cube = cf.ModelBank([cf.LinearPhaseModel(0.9 * np.eye(3), [0.0] * 3, cf.TruncatedGaussian(0.01 * np.eye(3), 3.0),
                                             cf.Box([-1] * 3, [1] * 3))])
    assert cf.ContextFilter(plain)._plane_head is not None
    assert cf.ContextFilter(scaled)._plane_head is None
    assert cf.ContextFilter(cube)._plane_head is None
    assert cf.ContextFilter(plain, on_empty="skip")._skipping        # (run() takes the skip kernels, not run_plane)


@pytest.mark.parametrize("m", [0, 1, 3])
def test_plane_rows_are_the_layout(m):
    """run_plane's constant parameter rows are layout(2, m)'s."""
    lay = K.layout(2, m)
    got = {"A": K._P2_A, "b": K._P2_B, "Linv": K._P2_LINV, "r2": K._P2_R2, "nh": K._P2_NH, "logc": K._P2_LOGC,
           "lo": K._P2_LO, "hi": K._P2_HI, "ec": K._P2_EC, "eL": K._P2_EL, "H": K._P2_H}
    for key, row in got.items():
        assert lay[key][0] == row, key
    assert lay["h"][0] == K._P2_H + 2 * m


def test_run_plane_subnormal_beliefs():
    """Beliefs that pass through the subnormal range (log beliefs in [-746, -708), where libm's exp
    replaces the fast one) and on below it to 0, while every model stays alive: run_plane's
    normalisation with beliefs on (its own two passes and its skipped fixup) is the general path's."""
    A = np.array([[0.9, 0.1], [-0.1, 0.9]])
    dom = cf.Box([-50, -50], [50, 50])
    for n in (2, 5, 9):                                 # n % 4 = 2, 1, 1: the remainder lanes too
        bank = cf.ModelBank([cf.LinearPhaseModel(A, [0.0, 0.0], cf.TruncatedGaussian(0.01 * (1.0 + 3.0 * k) * np.eye(2),
                                                                                     50.0), dom) for k in range(n)])
        zs = np.empty((900, 2))
        zs[0] = [1.0, 0.5]
        for t in range(1, len(zs)):
            zs[t] = A @ zs[t - 1]                       # model 0's noise-free path: model k loses log(1 + 3k) a step
        got = _same_as_general(bank, zs, 0, "reset")[0]
        assert got.mu is not None and len(got.context_sets) == 1          # every model alive throughout
        tiny = np.finfo(float).tiny
        assert np.any((got.mu > 0.0) & (got.mu < tiny))                    # subnormal beliefs were met
        assert np.any(got.mu == 0.0)                                      # and beliefs below them
