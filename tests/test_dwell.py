"""The dwell-aware discrete phase: encoding, fitting and filtering against plain NumPy twins."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import ctxfilter as cf
from ctxfilter.dwell import DwellEncoder, dwell_counts, dwell_decode, dwell_encode
from ctxfilter.fitting import fit_bank, fit_model


# ----------------------------------------------------------------------------- plain twins
def twin_encode(symbols, B):
    """Written from the definition: c_t = s_t * B + min(d_t, B) - 1, d_t the run length so far (NaN skipped)."""
    out, last, d = [], None, 0
    for s in symbols:
        if s != s:            # NaN: missing, does not interrupt the run
            out.append(np.nan)
            continue
        s = int(s)
        d = d + 1 if s == last else 1
        last = s
        out.append(s * B + min(d, B) - 1)
    return out


def twin_chain(symbols, n_symbols, B):
    """The ML chain of the encoded trial by explicit counting (no shared code with ctxfilter.fitting)."""
    codes = [c for c in twin_encode(symbols, B) if c == c]
    S = n_symbols * B
    counts = np.zeros((S, S))
    for a, b in zip(codes[:-1], codes[1:]):
        counts[int(a), int(b)] += 1
    P = np.zeros((S, S))
    for i in range(S):
        if counts[i].sum():
            P[i] = counts[i] / counts[i].sum()
    visited = np.zeros(S, bool)
    visited[[int(c) for c in codes]] = True
    return P, visited


symbol_lists = st.lists(st.integers(0, 3), min_size=2, max_size=40)


@given(symbol_lists, st.integers(1, 5))
def test_encode_matches_the_twin(symbols, B):
    got = dwell_encode(np.array(symbols), B)
    assert got.dtype == np.int64
    assert got.tolist() == twin_encode(symbols, B)
    s, b = dwell_decode(got, B)
    assert s.tolist() == symbols
    assert np.all((b >= 0) & (b < B))
    assert np.array_equal(np.minimum(dwell_counts(symbols), B) - 1, b)


@given(st.lists(st.one_of(st.integers(0, 3), st.just(None)), min_size=1, max_size=30), st.integers(1, 4))
def test_encode_with_missing_observations(items, B):
    x = np.array([np.nan if v is None else float(v) for v in items])
    got = dwell_encode(x, B)
    want = twin_encode(x.tolist(), B)
    np.testing.assert_array_equal(got, np.array(want, dtype=float))


@given(symbol_lists, st.integers(1, 5))
def test_online_encoder_matches_the_sequence(symbols, B):
    enc = DwellEncoder(B)
    codes = [enc.start(symbols[0])] + [enc.step(s) for s in symbols[1:]]
    assert codes == dwell_encode(np.array(symbols), B).tolist()
    assert enc.code == codes[-1]


@given(symbol_lists, st.integers(1, 4))
def test_fit_model_with_dwell_matches_the_twin(symbols, B):
    trial = cf.Trial(np.array(symbols), policy=0)
    P, visited = twin_chain(symbols, 4, B)
    m = fit_model(trial, n_symbols=4, dwell=B)
    assert m.n_symbols == 4 * B
    np.testing.assert_allclose(m.P, P, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(m.domain_mask, visited)


@given(st.lists(symbol_lists, min_size=1, max_size=4), st.integers(2, 4))
def test_fit_bank_with_dwell_is_one_twin_chain_per_trial(trials, B):
    ts = [cf.Trial(np.array(x), policy=i % 2) for i, x in enumerate(trials)]
    bank = fit_bank(ts, merge=False, n_symbols=4, dwell=B)
    assert bank.n_symbols == 4 * B and len(bank) == len(ts)
    for k, src in enumerate(bank.sources):
        (i,) = src
        P, visited = twin_chain(trials[i], 4, B)
        np.testing.assert_allclose(bank.models[k].P, P, rtol=0, atol=1e-15)
        np.testing.assert_array_equal(bank.models[k].domain_mask, visited)


def twin_alive(trial_symbols, test_symbols, B):
    """Is the test sequence possible under the chain of the trial (every transition seen, start in the domain)?"""
    P, visited = twin_chain(trial_symbols, 4, B)
    z = [int(c) for c in twin_encode(test_symbols, B)]
    return bool(visited[z[0]]) and all(P[a, b] > 0 and visited[b] for a, b in zip(z[:-1], z[1:]))


@given(symbol_lists, symbol_lists, st.integers(1, 4))
def test_filter_rules_out_exactly_what_the_twin_rules_out(train, test, B):
    """Exact semantics: the model survives a test sequence iff the twin chain gives it probability > 0."""
    bank = fit_bank([cf.Trial(np.array(train), policy=0)], merge=False, n_symbols=4, dwell=B)
    res = cf.ContextFilter(bank, on_empty="reset").run(dwell_encode(np.array(test), B), 0)
    survived = res.restarts.size == 0 and 0 in res.context_sets[int(res.context_ids[-1])]
    assert survived == twin_alive(train, test, B)


def test_dwell_sees_how_long_a_symbol_repeats():
    """Two trials that a first-order chain cannot tell apart (same transitions) differ in dwell."""
    short = [0, 0, 1, 1, 0, 0, 1]          # symbol runs of 2
    long_ = [0, 0, 0, 0, 1, 1, 1, 1, 0]    # runs of 4
    first = fit_bank([cf.Trial(np.array(short), policy=0)], merge=False, n_symbols=2)
    r = cf.filter_batch(first, [np.array(long_)], [0])[0]
    assert r.restarts.size == 0                      # first order: the long runs are possible
    dwell = fit_bank([cf.Trial(np.array(short), policy=0)], merge=False, n_symbols=2, dwell=4)
    r = cf.filter_batch(dwell, [dwell_encode(np.array(long_), 4)], [0], on_empty="reset")[0]
    assert r.restarts.size > 0                          # dwell: a run of 3 was never seen -> exact 0


def test_bad_arguments():
    with pytest.raises(cf.ValidationError, match="n_buckets"):
        dwell_encode([0, 1], 0)
    with pytest.raises(cf.ParameterTypeError, match="dwell"):
        fit_bank([cf.Trial(np.array([0, 1, 0]), policy=0)], dwell=2.5)
    with pytest.raises(cf.ValidationError, match="symbol trials"):
        fit_bank([cf.Trial(np.random.default_rng(0).normal(size=(10, 2)), policy=0)], dwell=2)
    with pytest.raises(cf.ValidationError, match="integer symbols"):
        dwell_encode(np.array([0.5, 1.0]), 2)
    with pytest.raises(cf.ValidationError, match="non-negative"):
        DwellEncoder(2).start(-1)
