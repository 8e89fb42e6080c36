"""Results whose fields are made on first access, and filter_batch's cheaper checks (issue 11/12 per-call costs).

``filter_batch`` results slice their fields from one shared batch when first read, and
``run()``'s few-argument path makes ``context_ids`` from the kernel's rows when first
read: the values must be what the eager code gave (``run()`` one trajectory at a time is
the reference), in any order of access, after pickling, and after the filter moves on.
The set keys, the one-policy path and the stacked-observation checks have fast paths;
each is tested against its general path and every bad input still gets its message.
"""

import copy
import dataclasses
import pickle

import numpy as np
import pytest

import ctxfilter as cf
from ctxfilter import filter as F
from ctxfilter._validate import stacked_observations
from ctxfilter.systems import figure1

LAZY = ("context_ids", "context_sets", "mu", "change_points", "restarts", "log_likelihoods", "skipped",
        "final_log_mu")


@pytest.fixture(scope="module")
def system():
    return figure1()


def _noisy(system, policy, count, seed):
    rng = np.random.default_rng(seed)
    trials = system.sample_trials(policy, count, rng)
    return [t.observations + rng.normal(0.0, 0.02, t.observations.shape) for t in trials]


def _fields(res):
    return tuple(_canon(getattr(res, f)) for f in ("policy",) + LAZY + ("log_likelihood",))


def _canon(v):
    if isinstance(v, np.ndarray):
        return (v.dtype.str, v.shape, v.tobytes())
    if isinstance(v, dict):
        return tuple((k, tuple(sorted(s))) for k, s in v.items())      # key order is part of the value
    return v


@pytest.mark.parametrize("kw", [dict(), dict(return_mu=False), dict(on_empty="skip"), dict(on_empty="keep"),
                                dict(window=3)])
def test_batch_fields_on_first_access_are_the_per_trajectory_runs(system, kw):
    zs = _noisy(system, 0, 30, 1) + _noisy(system, 1, 30, 2)
    zs[3] = zs[3].copy()
    zs[3][4] = np.nan                                        # a missing observation: the checked path
    policies = [0] * 30 + [1] * 30
    reg = cf.ContextRegistry()
    mu = kw.get("return_mu", True)
    f = cf.ContextFilter(system.bank, registry=reg, **{k: v for k, v in kw.items() if k != "return_mu"})
    want = [f.run(z, p, return_mu=mu) for z, p in zip(zs, policies)]
    got = cf.filter_batch(system.bank, zs, policies, registry=cf.ContextRegistry(), **kw)
    for i, r in enumerate(got):
        if "window" not in kw:
            assert not set(LAZY) & set(r.__dict__), "nothing is sliced before it is read"
        order = LAZY if i % 2 else LAZY[::-1]                # either order of first access
        for name in order:
            getattr(r, name)
        assert _fields(r) == _fields(want[i]), i
        assert r == want[i]
        assert not r.context_ids.flags.writeable
    # a second registry gives the same ids, in order of first appearance, as the one the filter used
    assert list(reg) == list(got[0].registry)


def test_pickled_copied_and_replaced_batch_results(system):
    zs = _noisy(system, 0, 40, 3)
    res = cf.filter_batch(system.bank, zs, 0)
    one = pickle.dumps(res[5])
    assert len(one) < len(pickle.dumps(res)) / 10           # its own fields, not the whole batch
    back = pickle.loads(one)
    assert "_batch" not in back.__dict__ and back == res[5] and _fields(back) == _fields(res[5])
    fresh = cf.filter_batch(system.bank, zs, 0)[7]
    assert _fields(copy.copy(fresh)) == _fields(res[7]) == _fields(copy.deepcopy(fresh))
    other = dataclasses.replace(res[2], policy=1)
    assert other.policy == 1 and np.array_equal(other.context_ids, res[2].context_ids)
    assert repr(res[9]) == repr(pickle.loads(pickle.dumps(res[9])))
    assert not hasattr(cf.FilterResult, "context_ids")   # no class-level value, as for the plain dataclass


def test_run_context_ids_on_first_access_survive_the_filter_moving_on(system):
    bank = system.bank
    zs = _noisy(system, 0, 6, 4)
    f = cf.ContextFilter(bank)
    results = [f.run(z, 0) for z in zs]
    assert all("context_ids" not in r.__dict__ for r in results)
    for z in zs[0][:8]:
        f.update(z)                                          # the filter continues from the last run's buffers
    f.run(zs[1], 0)
    for z, r in zip(zs, results):
        g = cf.ContextFilter(bank, registry=f.registry)
        ref = g.reset(0, z[0]) or [g.context_id] + [(g.update(x), g.context_id)[1] for x in z[1:]]
        assert r.context_ids.tolist() == ref
        assert not r.context_ids.flags.writeable
        assert pickle.loads(pickle.dumps(r)) == r


def test_set_keys_fast_path_partitions_as_the_void_rows():
    rng = np.random.default_rng(7)
    for n, P in ((5, 3), (40, 2), (62, 4), (63, 2), (63, 3)):
        S = 400
        words = rng.integers(0, 4, size=(S, 1), dtype=np.uint64) << np.uint64(max(n - 2, 0))
        words |= rng.integers(0, 2, size=(S, 1), dtype=np.uint64)
        words &= np.uint64((1 << n) - 1)
        pol = rng.integers(0, P, size=S // 4).astype(np.int64) * 7          # policy values need not be indices
        traj = np.sort(rng.integers(0, S // 4, size=S))
        fast = F._set_keys(pol, traj, words, n)
        keys = np.column_stack([pol[traj].astype(np.uint64), words])
        void = np.ascontiguousarray(keys).view(np.dtype((np.void, 16))).ravel()
        _, fi, fv = np.unique(fast, return_index=True, return_inverse=True)
        _, vi, vv = np.unique(void, return_index=True, return_inverse=True)
        assert np.array_equal(np.sort(fi), np.sort(vi))                    # the same first appearances
        assert np.array_equal(fi[fv.ravel()], vi[vv.ravel()])              # the same classes
        assert fast.dtype == np.uint64 if n < 64 and P <= 1 << (64 - n) else fast.dtype.kind == "V"
    # 64 models, or mask bits beyond n: the void rows
    assert F._set_keys(np.zeros(1, dtype=np.int64), np.zeros(3, dtype=np.int64),
                       np.ones((3, 1), dtype=np.uint64), 64).dtype.kind == "V"
    assert F._set_keys(np.zeros(1, dtype=np.int64), np.zeros(1, dtype=np.int64),
                       np.array([[1 << 9]], dtype=np.uint64), 5).dtype.kind == "V"


def test_unpack_mask_one_word_is_the_unpackbits_set():
    rng = np.random.default_rng(8)
    for n in (1, 7, 63, 64):
        for w in rng.integers(0, 2 ** 63, size=200, dtype=np.uint64).tolist() + [0, 2 ** 64 - 1]:
            word = np.array([w], dtype=np.uint64)
            bits = np.unpackbits(word.astype("<u8").view(np.uint8), bitorder="little")[:n]
            assert F._unpack_mask(word, n) == frozenset(np.flatnonzero(bits).tolist())


def test_stacked_observations_takes_only_the_common_case():
    z = np.zeros((4, 2))
    Z, lengths = stacked_observations([z, np.ones((2, 2))], 2)
    assert Z.shape == (6, 2) and lengths.tolist() == [4, 2] and lengths.dtype == np.int64
    one, _ = stacked_observations([z], 2)
    assert one is not z and np.array_equal(one, z)                        # a copy: the kernel's own
    for bad in ([z, np.zeros((3, 3))], [z, np.zeros(2)], [z, np.zeros((1, 2, 2))], [np.zeros((1, 2, 2))],
                [z, np.float64(1.0)], [np.array(1.0)], [np.array(1.0), np.array(2.0)], [z, np.zeros((0, 2))],
                [np.zeros((0, 2))], [z, z.astype(np.float32)], [z, z.astype(">f8")], [z, z.tolist()],
                [z, np.ma.masked_array(z)], [z, np.full((2, 2), np.nan)], [z, np.full((2, 2), np.inf)],
                [np.zeros((3, 1))]):
        assert stacked_observations(bad, 2) is None


def test_filter_batch_bad_inputs_keep_their_messages(system):
    bank = system.bank
    z = np.asarray(system.sample_trial(policy=0, rng=1).observations)
    with pytest.raises(cf.ValidationError, match=r"trajectories\[1\]"):
        cf.filter_batch(bank, [z, np.zeros((3, 3))], 0)
    with pytest.raises(cf.ValidationError, match=r"trajectories\[1\]"):
        cf.filter_batch(bank, [z, np.zeros((0, 2))], 0)
    with pytest.raises(cf.ValidationError, match="polic"):
        cf.filter_batch(bank, [z, z], 7)
    with pytest.raises(cf.ParameterTypeError, match="'policies'"):
        cf.filter_batch(bank, [z, z], True)
    with pytest.raises(cf.ValidationError, match="'policies'"):
        cf.filter_batch(bank, [z, z])
    with pytest.raises(cf.ValidationError, match="one per trajectory"):
        cf.filter_batch(bank, [z, z], [0])
    # a float32 and a list trajectory are converted as run() converts them
    got = cf.filter_batch(bank, [z, z.astype(np.float32), z.tolist()], np.int64(0))
    f = cf.ContextFilter(bank, registry=got[0].registry)
    for r, zz in zip(got, (z, z.astype(np.float32), z.tolist())):
        assert r == f.run(zz, 0)
    trials = system.sample_trials(1, 3, np.random.default_rng(2))
    mixed = cf.filter_batch(bank, [trials[0], trials[1].observations, trials[2]], 1)
    assert [r.policy for r in mixed] == [1, 1, 1]
    assert [r.policy for r in cf.filter_batch(bank, list(trials))] == [1, 1, 1]


def test_update_fast_path_with_a_missing_observation_after_binding(system):
    zs = np.asarray(system.sample_trial(policy=0, rng=6).observations)
    f, g = cf.ContextFilter(system.bank), cf.ContextFilter(system.bank)
    with pytest.raises(cf.ValidationError, match="reset"):
        f.update(zs[0])
    for h in (f, g):
        h.reset(0, zs[0])
        h.update(zs[1])                                      # step's arguments now bound
    f.update(np.full(2, np.nan))
    g.update(None)
    assert f.log_likelihood == g.log_likelihood == 0.0 and not f.changed
    for z in zs[2:]:
        f.update(z)
        g.update(z)
        assert f.log_mu.tobytes() == g.log_mu.tobytes() and f.context == g.context
    with pytest.raises(cf.ValidationError):
        f.update(np.zeros(3))


def test_normalised_row_is_the_batch_normalisation_bit_for_bit():
    rng = np.random.default_rng(9)
    # (log beliefs: finite or -inf; the kernels give no +inf or NaN)
    rows = [np.full(5, -np.inf), np.array([0.0, -np.inf, 3.0]), np.array([-745.0, -1e5, 0.5]),
            np.array([-np.inf, 7.0]), np.array([2.0])]
    for _ in range(300):
        row = rng.normal(0.0, 30.0, size=int(rng.integers(1, 12)))
        row[rng.random(row.size) < 0.3] = -np.inf
        rows.append(row)
    for row in rows:
        got, want = F._normalised_row(row), F._normalised_log(row)[0]
        assert got.tobytes() == want.tobytes() and got.shape == want.shape and not got.flags.writeable


def test_batch_fields_are_made_per_block_and_equal_across_block_edges(system, monkeypatch):
    """Review 14 #4: the first read of one field of one result made every result's fields (0.76 s and
    150 MiB for one field of one result of 200,000); now only its block's (``BATCH_BLOCK`` results)."""
    monkeypatch.setattr(F, "_BLOCK_BITS", 3)           # blocks of 8 (the descriptor and columns() agree)
    monkeypatch.setattr(F, "BATCH_BLOCK", 8)
    zs = _noisy(system, 0, 13, 3) + _noisy(system, 1, 12, 4)
    policies = [0] * 13 + [1] * 12
    reg = cf.ContextRegistry()
    f = cf.ContextFilter(system.bank, registry=reg, on_empty="skip")
    want = [f.run(z, p) for z, p in zip(zs, policies)]
    got = cf.filter_batch(system.bank, zs, policies, registry=cf.ContextRegistry(), on_empty="skip")
    batch = got[0]._batch
    assert got[17].mu is not None                               # block 2 only
    assert set(batch._rows) == {2}
    assert not set(LAZY) & set(got[16].__dict__)             # made for its block, set on its own first read
    for i in (24, 0, 7, 8, 15, 16, 23, *range(25)):
        for name in LAZY:
            getattr(got[i], name)
        assert _fields(got[i]) == _fields(want[i]), i
    assert set(batch._rows) == {0, 1, 2, 3}


def test_review13_10_policy_and_registry_messages(system):
    """Review 13 #10: filter_batch's one-policy-for-all named 'policy' (its parameter is 'policies');
    ContextRegistry.id accepted a plain negative int and registered a string's characters as a set."""
    zs = _noisy(system, 0, 2, 5)
    with pytest.raises(cf.ValidationError, match="The 'policies' parameter of filter_batch must be one of"):
        cf.filter_batch(system.bank, zs, 7)
    reg = cf.ContextRegistry()
    with pytest.raises(cf.ValidationError, match="'policy' parameter of ContextRegistry.id"):
        reg.id(-1, [1])
    with pytest.raises(cf.ParameterTypeError, match="'ctx' parameter of ContextRegistry.id"):
        reg.id(0, "ab")
    assert reg.id(0, [1]) == 0 and len(reg) == 1


@pytest.mark.parametrize("return_mu", [True, False])
def test_run_fields_on_first_access_in_any_order_are_the_general_paths(system, return_mu):
    """run()'s few-argument path leaves context ids and sets, change points, restarts and per-step
    log-likelihoods to the first access (session 13): in any order of access, pickled before any access, and
    after the result's context_sets was changed by its user, every field is the general path's (a
    list of the same trajectory), bit for bit."""
    zs = _noisy(system, 0, 25, 11) + _noisy(system, 1, 25, 12)
    policies = [0] * 25 + [1] * 25
    reg = cf.ContextRegistry()
    f = cf.ContextFilter(system.bank, registry=reg)
    g = cf.ContextFilter(system.bank, registry=reg)
    want = [g.run(z.tolist(), p, return_mu=return_mu) for z, p in zip(zs, policies)]
    assert all("_batch" not in w.__dict__ for w in want)         # the general path: every field eager
    got = [f.run(z, p, return_mu=return_mu) for z, p in zip(zs, policies)]
    assert all("_batch" in r.__dict__ and "change_points" not in r.__dict__ for r in got)
    rng = np.random.default_rng(5)
    order = list(LAZY)
    for i, (r, w) in enumerate(zip(got, want)):
        if i % 5 == 0:
            r = pickle.loads(pickle.dumps(r))                    # before any access
        rng.shuffle(order)
        for name in order:
            assert _canon(getattr(r, name)) == _canon(getattr(w, name)), name
        assert r == w and r.log_likelihood == w.log_likelihood
        r.context_sets.clear()                                   # the user's own dict, not the filter's cache
    again = [f.run(z, p, return_mu=return_mu) for z, p in zip(zs, policies)]
    assert [_fields(r) for r in again] == [_fields(w) for w in want]


def test_review15_1_read_only_fortran_and_unaligned_trajectories_take_the_few_argument_path(system):
    """Review 15 #1: run() took its few-argument path only for writable C-contiguous arrays, so every
    ``Trial.observations`` (read-only) went the general way, 2.8-3.1x slower per call.  Such arrays are
    copied into one; the results are the general path's, and the caller's array is not touched."""
    trials = system.sample_trials(0, 8, np.random.default_rng(21))
    assert not trials[0].observations.flags.writeable
    f = cf.ContextFilter(system.bank)
    g = cf.ContextFilter(system.bank, registry=f.registry)
    for t in trials:
        z = t.observations
        raw = np.zeros(z.size * 8 + 1, dtype=np.uint8)
        unaligned = raw[1:].view(np.float64).reshape(z.shape)
        unaligned[:] = z
        want = g.run(z.tolist(), 0)
        for variant in (z, np.asfortranarray(z), unaligned):
            before = np.array(variant)
            res = f.run(variant, 0)
            assert "_batch" in res.__dict__                      # the few-argument path
            assert _fields(res) == _fields(want)
            np.testing.assert_array_equal(variant, before)
    bad = trials[1].observations.copy()
    bad[3] = np.nan                                              # a missing row: still the general path's answer
    bad.setflags(write=False)
    assert _fields(f.run(bad, 0)) == _fields(g.run(bad.tolist(), 0))


def test_review15_4_new_ids_go_to_the_registry_the_cache_belongs_to(system, monkeypatch):
    """Review 15 #4: _run_dense keyed its id cache and the result on the registry it read once, but
    registered new sets through ``self.registry`` read again; both are now the one it read."""
    f = cf.ContextFilter(system.bank)
    first = f.registry
    other = cf.ContextRegistry()
    real = F.ContextFilter._new_id

    def swapping(self, registry, *args):
        self.registry = other                                    # another thread reassigns it mid-run
        return real(self, registry, *args)

    monkeypatch.setattr(F.ContextFilter, "_new_id", swapping)
    z = np.array(system.sample_trials(0, 1, np.random.default_rng(3))[0].observations)
    res = f.run(z, 0)
    assert res.registry is first and len(other) == 0
    assert all(first[i] == (0, s) for i, s in res.context_sets.items())
