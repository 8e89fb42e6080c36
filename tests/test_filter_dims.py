"""run()'s hot loop for every dimension (d != 2 got it in issue 12) against the reference twin and update()."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import ctxfilter as cf
from reference import ReferenceFilter
from strategies import banks, trajectory


def _check(bank, zs, policy, on_empty):
    ref = ReferenceFilter(bank, on_empty)
    try:
        sets, mus, lls, rs = ref.run(list(zs), policy)
    except cf.EmptyContextError:
        with pytest.raises(cf.EmptyContextError):
            cf.ContextFilter(bank, on_empty=on_empty).run(zs, policy)
        return
    flt = cf.ContextFilter(bank, on_empty=on_empty)
    res = flt.run(zs, policy)
    assert res.contexts() == sets
    assert np.array_equal(res.mu == 0, mus == 0)
    np.testing.assert_allclose(res.mu, mus, rtol=1e-9, atol=1e-300)
    np.testing.assert_array_equal(np.flatnonzero(rs), res.restarts)
    # the hot loop does step()'s arithmetic: update() one observation at a time gives the same bits
    one = cf.ContextFilter(bank, on_empty=on_empty)
    one.reset(policy, zs[0])
    rows = [one.mu]
    for z in zs[1:]:
        one.update(z)
        rows.append(one.mu)
    assert np.array_equal(np.array(rows), res.mu)
    assert np.array_equal(one.log_mu, flt.log_mu)
    # the lazy path: same sets and total, final beliefs to rounding
    fast_flt = cf.ContextFilter(bank, on_empty=on_empty)
    fast = fast_flt.run(zs, policy, return_mu=False)
    assert fast.contexts() == sets
    np.testing.assert_array_equal(fast.restarts, res.restarts)
    total = float(np.sum(lls))
    if np.isfinite(total):
        assert fast.log_likelihood == pytest.approx(total, rel=1e-9, abs=1e-9)
    else:
        assert fast.log_likelihood == total
    np.testing.assert_allclose(fast_flt.mu, mus[-1], rtol=1e-9, atol=1e-300)


@settings(max_examples=40, deadline=None)
@given(data=st.data(), d=st.sampled_from([1, 3, 4, 5, 6]), seed=st.integers(0, 2 ** 32 - 1), T=st.integers(1, 30),
       on_empty=st.sampled_from(["reset", "keep", "raise"]))
def test_every_dimension_matches_reference(data, d, seed, T, on_empty):
    bank = data.draw(banks(kind="linear", dim=d))
    rng = np.random.default_rng(seed)
    zs = trajectory(bank, rng, T)
    _check(bank, zs, bank.policies[0], on_empty)


@pytest.mark.parametrize("d", [3, 4, 6])
def test_worst_case_long_run_every_dimension(d):
    # every model alive for 400 steps: the hot loop never leaves; beliefs and total as the reference
    rng = np.random.default_rng(d)
    A = 0.8 * np.eye(d)
    box = cf.Box(np.full(d, -50.0), np.full(d, 50.0))
    bank = cf.ModelBank([cf.LinearPhaseModel(A + 0.002 * k * np.eye(d), 0.01 * k * np.ones(d),
                                             cf.TruncatedGaussian(0.04 * np.eye(d), 8.0), box) for k in range(5)])
    zs = np.zeros((400, d))
    for t in range(1, 400):
        zs[t] = A @ zs[t - 1] + 0.2 * rng.standard_normal(d)
    _check(bank, zs, 0, "reset")
    res = cf.ContextFilter(bank).run(zs, 0, return_mu=False)
    assert len(res.context_sets) == 1 and len(next(iter(res.context_sets.values()))) == 5
