"""Edge inputs of issue 13: each ends in a CtxfilterError naming the parameter, what was
expected and what was given (files, flags, symbol alphabets, unclear errors)."""

import os
import stat

import numpy as np
import pytest

import ctxfilter as cf


def _markov_bank():
    m0 = cf.MarkovModel([[0.5, 0.5, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]], [0, 1], policy=0, label="a")
    m1 = cf.MarkovModel([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]], [0, 1, 2], policy=0, label="b")
    return cf.ModelBank([m0, m1])


# ----------------------------------------------------------------------------- files
def test_load_bit_flips_are_file_format_errors(tmp_path):
    """Deterministic fuzz: flip single bits of a small saved bank (every 11th bit of the
    file): each damaged copy either loads to the very same bank (a flip in a zip field
    nobody reads, e.g. a timestamp) or raises FileFormatError — never RuntimeError
    ("encrypted"), NotImplementedError ("compression method") or anything else."""
    bank = _markov_bank()
    src = tmp_path / "bank.npz"
    bank.save(src)
    raw = src.read_bytes()
    bad = tmp_path / "flipped.npz"
    refused = loaded = 0
    for bit in range(0, 8 * len(raw), 11):
        b = bytearray(raw)
        b[bit // 8] ^= 1 << (bit % 8)
        bad.write_bytes(bytes(b))
        try:
            back = cf.ModelBank.load(bad)
        except cf.FileFormatError:
            refused += 1
            continue
        assert list(back.models) == list(bank.models) and np.array_equal(back.priors, bank.priors)
        loaded += 1
    assert refused > 100 and loaded > 0


@pytest.mark.parametrize("field, bit", [(8, 0x1), (8, 0x40), (10, 0x1), (10, 0x40)])
def test_load_zip_flag_bits(tmp_path, field, bit):
    """The flips the issue found: the zip 'encrypted' / 'compressed patched data' / 'strong
    encryption' flags and the compression method of the first central-directory entry."""
    src = tmp_path / "bank.npz"
    _markov_bank().save(src)
    raw = bytearray(src.read_bytes())
    cd = raw.find(b"PK\x01\x02")
    raw[cd + field] ^= bit           # +8: general-purpose flags, +10: compression method
    (tmp_path / "x.npz").write_bytes(bytes(raw))
    with pytest.raises(cf.FileFormatError, match="not a readable ctxfilter file"):
        cf.ModelBank.load(tmp_path / "x.npz")


@pytest.mark.parametrize("path", [None, 3, b"", ""])
def test_load_and_save_need_a_path(path):
    with pytest.raises(cf.ParameterTypeError, match="'path' parameter of ModelBank.load must be a file path"):
        cf.ModelBank.load(path)
    with pytest.raises(cf.ParameterTypeError, match="'path' parameter of ModelBank.save must be a file path"):
        _markov_bank().save(path)


def test_save_into_missing_folder_names_the_target(tmp_path):
    target = tmp_path / "no" / "such" / "bank.npz"
    with pytest.raises(cf.ValidationError) as exc:
        _markov_bank().save(target)
    msg = str(exc.value)
    assert str(target) in msg and "does not exist" in msg and ".tmp-" not in msg
    with pytest.raises(cf.ValidationError, match="must name a file"):
        _markov_bank().save(tmp_path)
    assert os.listdir(tmp_path) == []


def test_save_through_symlink_keeps_the_link(tmp_path):
    real = tmp_path / "real.npz"
    link = tmp_path / "link.npz"
    bank = _markov_bank()
    bank.save(real)
    os.symlink(real, link)
    one = cf.ModelBank([bank[1]])
    one.save(link)
    assert link.is_symlink() and os.readlink(link) == str(real)
    assert len(cf.ModelBank.load(real)) == 1
    assert sorted(os.listdir(tmp_path)) == ["link.npz", "real.npz"]     # no temporary file left


def test_save_over_read_only_file_is_refused_and_mode_kept(tmp_path):
    target = tmp_path / "bank.npz"
    bank = _markov_bank()
    bank.save(target)
    os.chmod(target, 0o640)
    bank.save(target)                                      # a writable file keeps its mode
    assert stat.S_IMODE(os.stat(target).st_mode) == 0o640
    os.chmod(target, 0o444)
    before = target.read_bytes()
    with pytest.raises(cf.ValidationError, match=r"read-only file .*mode 444.*refusing"):
        cf.ModelBank([bank[0]]).save(target)
    assert target.read_bytes() == before and stat.S_IMODE(os.stat(target).st_mode) == 0o444
    with pytest.raises(cf.ValidationError, match="read-only"):
        cf.TrialSet([cf.Trial([0, 1], 0)]).save(target)


# ----------------------------------------------------------------------------- flags
def _linear_bank():
    m = cf.LinearPhaseModel(np.eye(2) * 0.5, np.zeros(2), cf.UniformNoise(np.ones(2)),
                            cf.Box(-np.ones(2), np.ones(2)), policy=0)
    return cf.ModelBank([m])


@pytest.mark.parametrize("bad", ["no", "", 0, 1, 1.0, None, [True], np.array([True])])
def test_flags_take_real_booleans_only(bad):
    mb = _markov_bank()
    f = cf.ContextFilter(mb)
    match = "must be a boolean"
    with pytest.raises(cf.ParameterTypeError, match=f"'return_mu' parameter of ContextFilter.run {match}"):
        f.run([0, 1, 0], 0, return_mu=bad)
    with pytest.raises(cf.ParameterTypeError, match=f"'return_mu' parameter of filter_batch {match}"):
        cf.filter_batch(mb, [[0, 1, 0]], 0, return_mu=bad)
    trials = [cf.Trial([0, 1, 0, 1, 0], 0), cf.Trial([0, 1, 0, 1, 1, 0], 0)]
    with pytest.raises(cf.ParameterTypeError, match=f"'merge' parameter of fit_bank {match}"):
        cf.fit_bank(trials, merge=bad)
    with pytest.raises(cf.ParameterTypeError, match=f"'stratify' parameter of TrialSet.split {match}"):
        cf.TrialSet(trials).split(stratify=bad)
    with pytest.raises(cf.ParameterTypeError, match=f"'stop_outside' parameter of LinearPhaseModel.sample {match}"):
        _linear_bank()[0].sample([0.0, 0.0], 3, 0, stop_outside=bad)


def test_numpy_bools_are_flags():
    mb = _markov_bank()
    r = cf.ContextFilter(mb).run([0, 1, 0], 0, return_mu=np.bool_(False))
    assert r.mu is None
    assert len(cf.fit_bank([cf.Trial([0, 1, 0, 1, 0], 0), cf.Trial([0, 1, 0, 1, 0], 0)], merge=np.False_)) == 2


def test_markov_update_true_is_not_symbol_one():
    f = cf.ContextFilter(_markov_bank())
    f.reset(0, 0)
    with pytest.raises(cf.ParameterTypeError, match="'z' parameter of ContextFilter.update must be an integer symbol"):
        f.update(True)
    with pytest.raises(cf.ParameterTypeError):
        f.reset(0, np.True_)


# ----------------------------------------------------------------------------- unclear errors
@pytest.mark.parametrize("bad", [["reset"], {"reset": 1}, 3, None])
def test_on_empty_unhashable_or_odd(bad):
    with pytest.raises(cf.ValidationError,
                       match=r"'on_empty' parameter of ContextFilter must be one of \['keep', 'raise', 'reset', 'skip'\]"):
        cf.ContextFilter(_markov_bank(), on_empty=bad)
    with pytest.raises(cf.ValidationError, match="'on_empty' parameter of filter_batch"):
        cf.filter_batch(_markov_bank(), [[0, 1]], 0, on_empty=bad)


def test_filter_batch_one_trajectory_hint():
    with pytest.raises(cf.ValidationError, match=r"one \(T,\) sequence of symbols.*Wrap one trajectory in a list"):
        cf.filter_batch(_markov_bank(), [0, 1, 0], 0)
    with pytest.raises(cf.ValidationError, match=r"one \(T, 2\) array of points.*Wrap one trajectory"):
        cf.filter_batch(_linear_bank(), np.zeros((5, 2)), 0)
    with pytest.raises(cf.ParameterTypeError, match="'trajectories' parameter of filter_batch must be a sequence"):
        cf.filter_batch(_markov_bank(), 5, 0)
    # lists of trajectories still work, for d = 1 too
    one_d = cf.ModelBank([cf.LinearPhaseModel([[0.5]], [0.0], cf.UniformNoise([1.0]), cf.Box([-1.0], [1.0]))])
    res = cf.filter_batch(one_d, [[0.1, 0.2, 0.0], [0.3]], 0)
    assert [len(r) for r in res] == [3, 1]


def test_final_log_mu_survives_underflow():
    """Two models with close log-likelihoods: mu of the weaker underflows to 0.0 after a
    long run while it stays in the context set; final_log_mu keeps it finite."""
    m0 = cf.MarkovModel([[0.5, 0.5], [0.5, 0.5]], [0, 1], policy=0)
    m1 = cf.MarkovModel([[0.4, 0.6], [0.6, 0.4]], [0, 1], policy=0)
    bank = cf.ModelBank([m0, m1])
    z = np.zeros(20000, dtype=np.int64)           # 0 -> 0 forever: log 0.5 vs log 0.4 per step
    for res in (cf.ContextFilter(bank).run(z, 0), cf.ContextFilter(bank).run(z, 0, return_mu=False),
                cf.filter_batch(bank, [z], 0)[0]):
        assert res.contexts()[-1] == frozenset({0, 1})
        assert np.all(np.isfinite(res.final_log_mu))
        np.testing.assert_allclose(res.final_log_mu[1] - res.final_log_mu[0], 19999 * np.log(0.4 / 0.5), rtol=1e-9)
        if res.mu is not None:
            assert res.mu[-1, 1] == 0.0


# ----------------------------------------------------------------------------- symbol alphabets
@pytest.mark.parametrize("bad", [[0, 1, -1], np.array([0, -3]), [0.0, -1.0, np.nan], [0, 2 ** 31], [0, 2 ** 40]])
def test_trial_symbols_bounded(bad):
    with pytest.raises(cf.ValidationError, match=r"'observations' parameter of Trial: .*\[0, 2\*\*31\)"):
        cf.Trial(bad, 0)


def test_trial_ragged_and_bool():
    with pytest.raises(cf.ValidationError, match=r"ragged sequence \(rows of lengths \[1, 2\]\)"):
        cf.Trial([[1.0, 2.0], [3.0]], 0)
    with pytest.raises(cf.ValidationError, match="mixed or ragged"):
        cf.Trial(np.array([np.zeros(2), np.zeros(3)], dtype=object), 0)
    with pytest.raises(cf.ParameterTypeError, match="got booleans"):
        cf.Trial([True, False], 0)


@pytest.mark.parametrize("stray", [3000, 2 ** 20, 2 ** 31 - 1, 2 ** 40 - 1])
def test_stray_symbol_stays_sparse(stray, tmp_path):
    """One stray large symbol: the fit, the bank, the filter and a save/load cost about the
    symbols seen, not S × S, and not S either (2**31 - 1: row pointers over the whole
    alphabet alone would be 16 GiB)."""
    import tracemalloc
    if stray >= 2 ** 31:
        with pytest.raises(cf.ValidationError, match=r"2\*\*31"):
            cf.Trial([0, 1, stray], 0)
        return
    tracemalloc.start()
    trials = [cf.Trial([0, 1, 0, 1, 2, 0], 0), cf.Trial([1, 0, 1, stray, 0, 1], 0)]
    bank = cf.fit_bank(trials, merge=False)
    assert bank.n_symbols == stray + 1
    assert bank.packed.logT.shape == (5, 5, 2)          # symbols {0, 1, 2, stray} + one code for the rest
    m = bank[1] if stray in bank[1].domain else bank[0]
    assert m.logpdf(1, stray) == np.log(0.5) and m.logpdf(stray, 0) == 0.0
    assert m.logpdf(stray, 1) == -np.inf and m.logpdf(5, 5) == -np.inf
    nxt, p = m.row(1)
    assert list(nxt) == [0, stray] and np.allclose(p, [0.5, 0.5])
    f = cf.ContextFilter(bank)
    res = f.run([1, stray, 0], 0)
    assert res.contexts()[-1] == {bank.models.index(m)}
    bank.save(tmp_path / "b.npz")
    assert list(cf.ModelBank.load(tmp_path / "b.npz").models) == list(bank.models)
    assert (tmp_path / "b.npz").stat().st_size < 20_000
    assert m.row(7)[0].size == 0                         # outside the domain: no stored row
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 64 * 2 ** 20, f"{peak / 2 ** 20:.0f} MiB for one stray symbol {stray}"
    pred = cf.ContextFilter(bank)
    pred.reset(0, 1)
    if stray > 2 ** 24:                                  # a dense (S,) prediction is refused, clearly
        with pytest.raises(cf.ValidationError, match="too many"):
            pred.predict()
    else:
        assert pred.predict().mean[stray] > 0
    if stray < 2 ** 16:                                  # the plain reference reads the dense views
        from reference import ReferenceFilter
        rng = np.random.default_rng(0)
        zs = rng.choice([0, 1, 2, 7, stray], size=40).tolist()      # 7: in no domain (the shared code)
        res = f.run(zs, 0)
        sets, mus, lls, rs = ReferenceFilter(bank, "reset").run(zs, 0)
        assert res.contexts() == sets
        np.testing.assert_array_equal(np.flatnonzero(rs), res.restarts)
        np.testing.assert_allclose(res.mu, mus, rtol=1e-12, atol=0)
        step = cf.ContextFilter(bank)
        step.reset(0, zs[0])
        for t in range(1, len(zs)):
            step.update(zs[t])
            assert step.context == sets[t]
    np.testing.assert_array_equal(bank.transition_loglik([1, stray, 0])[:, bank.models.index(m)],
                                  [np.log(0.5), 0.0])
    assert bank.domain_membership([stray, 7]).tolist() == [[mm is m for mm in bank.models], [False, False]]


def test_sparse_bank_round_trip_and_dense_views(tmp_path):
    trials = [cf.Trial([0, 1, 0, 1, 2, 0], 0), cf.Trial([1, 0, 1, 3000, 0, 1], 0)]
    bank = cf.fit_bank(trials, merge=False)
    bank.save(tmp_path / "b.npz")
    back = cf.ModelBank.load(tmp_path / "b.npz")
    assert list(back.models) == list(bank.models)
    assert back[0].P.shape == (3001, 3001)               # a dense view is still there when asked for
    big = cf.fit_bank([cf.Trial([0, 1, 0, 2 ** 20], 0)])
    with pytest.raises(cf.ValidationError, match="too large.*transitions"):
        _ = big[0].P
    assert big[0].domain_mask.sum() == 3
    f = cf.ContextFilter(big)
    f.reset(0, 0)
    f.update(1)
    pred = f.predict().mean                                # (S,) probabilities, from sparse rows
    assert pred.shape == (2 ** 20 + 1,) and pred[0] == 1.0 and pred.sum() == 1.0


def test_version2_sparse_file_still_loads(tmp_path):
    """Files of format version 2 (CSR rows over the whole alphabet) load into the same models."""
    from scipy import sparse
    from ctxfilter import _files
    m = cf.fit_bank([cf.Trial([1, 0, 1, 3000, 0, 1], 0)], merge=False)[0]
    c = m.transitions
    meta = {"kind": "markov", "policy": 0, "label": m.label, "storage": "sparse", "n_symbols": m.n_symbols}
    arrays = {"priors": np.ones(1), "m0.P.indptr": c.indptr.astype(np.int64), "m0.P.indices": c.indices.astype(np.int64),
              "m0.P.data": c.data, "m0.domain.symbols": m.domain_symbols}
    _files.save_archive(tmp_path / "v2.npz", "ctxfilter.ModelBank", 2, arrays, n_models=1, models=[meta], sources=None)
    back = cf.ModelBank.load(tmp_path / "v2.npz")
    assert back[0] == m and isinstance(sparse.csr_array(back[0].transitions), sparse.csr_array)


def test_sparse_and_dense_models_agree():
    """A model built from a dense P and from the same P as a scipy.sparse matrix: equal
    values, equal samples (the sparse sampler walks the dense CDF's non-zeros)."""
    from scipy import sparse
    rng = np.random.default_rng(3)
    P = rng.random((6, 6)) * (rng.random((6, 6)) < 0.5)
    P[:, 5] = 0.0
    P[5] = 0.0                                             # 5 outside the domain
    P[2] = 0.0                                             # terminal
    P[0, 0] = 1.0
    P = P / np.maximum(P.sum(axis=1, keepdims=True), 1e-300)
    dom = [0, 1, 2, 3, 4]
    a = cf.MarkovModel(P, dom)
    b = cf.MarkovModel(sparse.csr_array(P), dom)
    assert a == b and hash(a) == hash(b)
    np.testing.assert_array_equal(a.logP, b.logP)
    for s0 in range(5):
        np.testing.assert_array_equal(a.sample(s0, 50, 7), b.sample(s0, 50, 7))
    with pytest.raises(cf.ValidationError, match="into a symbol outside the domain"):
        cf.MarkovModel(sparse.csr_array(([1.0], ([0], [3])), shape=(4, 4)), [0, 1])


def test_declared_alphabet_bound():
    with pytest.raises(cf.ValidationError, match=r"'n_symbols' parameter .* 4: every symbol must be in \[0, 4\)"):
        cf.fit_bank([cf.Trial([0, 1, 5], 0)], n_symbols=4)
    with pytest.raises(cf.ValidationError, match=r"'n_symbols' parameter of fit_bank must be <= 2147483648"):
        cf.fit_bank([cf.Trial([0, 1, 0], 0)], n_symbols=2 ** 40)


def test_policy_too_large():
    with pytest.raises(cf.ValidationError, match=r"'policy' parameter of MarkovModel must be a non-negative "
                                                 r"integer below 2\*\*63; got 1180591620717411303424"):
        cf.MarkovModel([[1.0]], [0], policy=2 ** 70)
    with pytest.raises(cf.ValidationError, match=r"'policy' parameter of Trial .* below 2\*\*63"):
        cf.Trial([0, 1], 2 ** 70)
    with pytest.raises(cf.ValidationError, match="must be one of the bank's policies"):
        cf.ContextFilter(_markov_bank()).reset(2 ** 70, 0)


def test_sample_behavior_bad_seed_value_is_a_value_error():
    from ctxfilter.systems import figure1
    with pytest.raises(cf.ValidationError, match="'seed' parameter of sample_behavior must be >= 0; got -1"):
        cf.sample_behavior(figure1(), n_trials=1, seed=-1)
    with pytest.raises(cf.ParameterTypeError, match="'seed' parameter of sample_behavior must be an integer"):
        cf.sample_behavior(figure1(), n_trials=1, seed="1")


# ----------------------------------------------------------------------------- context graph
def _graph_results():
    bank = _markov_bank()
    return bank, cf.filter_batch(bank, [[0, 1, 0, 1], [0, 1, 2, 0, 0, 0, 1]], 0)


def test_graph_of_another_bank():
    bank, res = _graph_results()
    other = cf.ModelBank([bank[0]])
    with pytest.raises(cf.ValidationError,
                       match=r"must come from filtering with the graph's bank \(1 models.*another bank"):
        cf.ContextGraph(res, other)
    with pytest.raises(cf.ParameterTypeError, match="'bank' parameter of ContextGraph must be a ModelBank"):
        cf.ContextGraph(res, "bank")


def test_graph_plot_empty_or_unknown_policy():
    bank, res = _graph_results()
    with pytest.raises(cf.ValidationError, match="graph is empty"):
        cf.ContextGraph([], bank).plot()
    g = cf.ContextGraph(res, bank)
    with pytest.raises(cf.ValidationError, match=r"'policy' parameter of ContextGraph.plot must be one of the "
                                                 r"graph's policies \[0\].*got 9"):
        g.plot(policy=9)
    with pytest.raises(cf.ParameterTypeError, match="'counts' parameter of ContextGraph.plot must be a boolean"):
        g.plot(counts="yes")


def test_graph_summary_marks_restarts():
    bank, res = _graph_results()
    g = cf.ContextGraph(res, bank)
    assert any(r.restarts.size for r in res)
    text = g.summary()
    restart_edges = [(u, v) for (u, v), c in g.edges.items() if g.restart_edges.get((u, v)) == c]
    assert restart_edges
    for u, v in restart_edges:
        assert f"{g.label(v)} ×{g.edges[(u, v)]} (on-empty restart)" in text
    assert text.count("on-empty restart") == len([e for e in g.edges if g.restart_edges.get(e)])


# ----------------------------------------------------------------------------- fitting
def _trial_2d(seed=0, T=60):
    rng = np.random.default_rng(seed)
    y = np.zeros((T, 2))
    y[0] = [1.0, 0.5]
    A = np.array([[0.9, 0.1], [-0.1, 0.9]])
    for t in range(1, T):
        y[t] = A @ y[t - 1] + 0.01 * rng.standard_normal(2)
    return y


@pytest.mark.parametrize("key, value, want", [("inflate", -1, "non-negative"), ("min_std", -0.5, "non-negative"),
                                              ("smoothing", float("nan"), "non-negative"),
                                              ("radius_margin", 0.5, ">= 1"), ("inflate", "big", "real number")])
def test_fit_bank_options_named(key, value, want):
    trials = [cf.Trial(_trial_2d(), 0)]
    err = cf.ParameterTypeError if isinstance(value, str) else cf.ValidationError
    with pytest.raises(err, match=rf"The '{key}' parameter of fit_bank must be .*{want}.*; got {value!r}"):
        cf.fit_bank(trials, **{key: value})


def test_outlier_warns():
    from ctxfilter.errors import CtxfilterWarning, OutlierWarning
    y = _trial_2d()
    y[30] = [1e12, 0.0]
    # (this one also leaves a degenerate noise covariance: the warning says why, before the error)
    with pytest.warns(OutlierWarning, match=r"trial 0: observation 30 has coordinate 0 = 1e\+12"), \
            pytest.raises(cf.DegenerateTrialError):
        cf.fit_bank([cf.Trial(y, 0)])
    with pytest.warns(CtxfilterWarning, match="fit_model: observation 30"):
        m = cf.fit_model(cf.Trial(y, 0), min_std=1e5)      # a noise floor lets it fit: A is the glitch's
    assert np.abs(m.A).max() > 1e3
    cf.fit_bank([cf.Trial(_trial_2d(1), 0)])          # an ordinary trial: no warning (filterwarnings=error)
    growth = np.column_stack([2.0 ** np.arange(40), 3.0 ** np.arange(40) / 1e9])
    cf.fit_model(cf.Trial(growth + 1e-3 * np.random.default_rng(0).standard_normal((40, 2)), 0), inflate=0.0)
    # a coordinate that is mostly exactly 0 (zero MAD), as a grasp's rate in contact: no warning
    rng = np.random.default_rng(1)
    flat = np.column_stack([np.linspace(1.0, 0.0, 50) + 0.01 * rng.standard_normal(50), np.zeros(50)])
    flat[[6, 20, 33], 1] = [-0.64, 0.3, 0.1]
    from ctxfilter.fitting import _warn_outliers
    _warn_outliers(cf.Trial(flat, 0), "test")


# ----------------------------------------------------------------------------- command line
def _cli(argv, capsys):
    import time

    from ctxfilter.__main__ import main
    t0 = time.perf_counter()
    code = main([str(a) for a in argv])
    cap = capsys.readouterr()
    return code, cap.out, cap.err, time.perf_counter() - t0


@pytest.mark.parametrize("argv", [
    ["demo", "--out", "{file}/sub"],
    ["reproduce", "foraging", "--out", "{file}/sub"],
    ["reproduce", "foraging", "--out", "{tmp}/ok", "--json", "{file}/sub/r.json"],
    ["reproduce", "grasp", "--out", "{tmp}/ok", "--json", "{tmp}"],
    ["reproduce", "grasp", "--out", "{file}"],
    ["reproduce", "foraging", "--out", "{tmp}/ok", "--json", "{ro}"],
])
def test_cli_checks_outputs_before_any_work(argv, tmp_path, capsys):
    plain = tmp_path / "plain.txt"
    plain.write_text("x")
    ro = tmp_path / "ro.json"
    ro.write_text("{}")
    os.chmod(ro, 0o444)
    argv = [a.format(file=plain, tmp=tmp_path, ro=ro) for a in argv]
    code, out, err, took = _cli(argv + ["--no-progress"] if argv[0] == "reproduce" else argv, capsys)
    assert code == 2 and took < 5.0, (code, took)
    assert "error: --" in err and "Traceback" not in err and out == ""
    assert plain.read_text() == "x" and ro.read_text() == "{}"


def test_cli_integer_rules_one_wording(capsys):
    for argv, want in ((["demo", "--seed", "-3"], "--seed: must be a non-negative integer (an integer >= 0); got '-3'"),
                       (["demo", "--trials", "-5"], "--trials: must be a positive integer (an integer >= 1); got '-5'"),
                       (["demo", "--trials", "0"], "--trials: must be a positive integer (an integer >= 1); got '0'"),
                       (["reproduce", "grasp", "--n-test", "1"],
                        "--n-test: must be at least 2 (an integer >= 2); got '1'")):
        code, out, err, _ = _cli(argv, capsys)
        assert code == 2 and want in err and "Traceback" not in err, err


@pytest.mark.parametrize("argv, flag", [(["reproduce", "grasp", "--world", "dynamic"], "--world"),
                                        (["reproduce", "grasp", "--world", "static"], "--world"),
                                        (["reproduce", "grasp", "--diagnose"], "--diagnose"),
                                        (["reproduce", "foraging", "--composite"], "--composite"),
                                        (["reproduce", "grasp", "--preset", "v1"], "--preset"),
                                        (["reproduce", "grasp", "--component-runs", "3"], "--component-runs")])
def test_cli_options_of_the_other_experiment_are_usage_errors(argv, flag, tmp_path, capsys):
    code, out, err, took = _cli(argv + ["--out", tmp_path / "o"], capsys)
    other = "foraging" if argv[1] == "grasp" else "grasp"
    assert code == 2 and took < 5.0
    assert f"error: {flag} applies to the {other} experiment only" in err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("argv, flag, need", [(["reproduce", "grasp", "--seeds", "3"], "--seeds", "--full"),
                                              (["reproduce", "foraging", "--seeds", "2"], "--seeds", "--full"),
                                              (["reproduce", "grasp", "--composite-bank", "baseline"],
                                               "--composite-bank", "--composite"),
                                              (["reproduce", "grasp", "--n-learning", "10"], "--n-learning",
                                               "--composite")])
def test_cli_options_that_need_another_are_usage_errors(argv, flag, need, tmp_path, capsys):
    """Review 11: --seeds without --full (and grasp's composite options without --composite) were ignored."""
    code, out, err, took = _cli(argv + ["--out", tmp_path / "o"], capsys)
    assert code == 2 and f"error: {flag} applies with {need} only" in err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("edit", ["n_symbols_huge", "n_symbols_float", "rows_float"])
def test_crafted_domain_rows_file_is_a_format_error(tmp_path, edit):
    """Files with a valid digest but impossible contents are refused as FileFormatError (not a raw
    OverflowError, and float indices are not silently truncated)."""
    from ctxfilter import _files
    m = cf.fit_bank([cf.Trial([1, 0, 1, 3000, 0, 1], 0)], merge=False)[0]
    meta, arrs = m._state()
    assert meta["storage"] == "domain-rows"
    if edit == "n_symbols_huge":
        meta["n_symbols"] = 10 ** 30
    elif edit == "n_symbols_float":
        meta["n_symbols"] = 3001.7
    else:
        arrs["P.rows"] = arrs["P.rows"].astype(np.float64) + 0.5
    arrays = {"priors": np.ones(1), **{f"m0.{k}": np.asarray(v) for k, v in arrs.items()}}
    _files.save_archive(tmp_path / "x.npz", "ctxfilter.ModelBank", 3, arrays, n_models=1, models=[meta], sources=None)
    with pytest.raises(cf.FileFormatError, match="do not describe a valid model bank"):
        cf.ModelBank.load(tmp_path / "x.npz")


def test_dense_rows_outside_the_domain_are_not_kept():
    """A dense P's rows outside the domain are never used: they are not kept either, so P, row,
    equality and a save/load round trip agree (review finding: P kept them, == ignored them)."""
    Pj = np.array([[.5, .5, 0], [.5, .5, 0], [.2, .2, .6]])
    a = cf.MarkovModel(Pj, [0, 1])
    c = cf.MarkovModel(np.where([[0], [0], [1]], 0, Pj), [0, 1])
    assert a == c and hash(a) == hash(c)
    np.testing.assert_array_equal(a.P, c.P)
    assert a.P[2].tolist() == [0, 0, 0] and a.row(2)[0].size == 0


def test_bank_permuted_and_sources_checked():
    m = cf.MarkovModel(np.array([[0.5, 0.5], [0.5, 0.5]]), [0, 1])
    b = cf.ModelBank([m, m.with_policy(0, "b")], sources=[[0], [1]])
    assert b.permuted([1, 0]).labels[0] == "b"
    for bad, err in (([0.7, 1.2], cf.ParameterTypeError), (["a", "b"], cf.ParameterTypeError),
                     (None, cf.ParameterTypeError), ([1, 1], cf.ValidationError)):
        with pytest.raises(err, match="'order' parameter of ModelBank.permuted"):
            b.permuted(bad)
    with pytest.raises(cf.ParameterTypeError, match="'sources' parameter of ModelBank"):
        cf.ModelBank([m, m], sources=[[0], ["x"]])


def test_huge_finite_observations_and_boolean_symbols():
    """A trajectory of 1e308s is finite (its plain sum overflowed: a RuntimeWarning, an error under
    pytest); a boolean among symbols is refused, not read as 1."""
    b = cf.ModelBank([cf.LinearPhaseModel([[.5]], [0.], cf.UniformNoise([1.]), cf.Box([-1e308], [1e308]))])
    res = cf.ContextFilter(b).run(np.array([[1e308], [1e308]]), 0)
    assert len(res.contexts()) == 2
    assert len(cf.filter_batch(b, [np.array([[1e308], [1e308]])] * 2, 0)) == 2
    with pytest.raises(cf.ParameterTypeError, match="observation 1 is True, a boolean"):
        cf.ContextFilter(_markov_bank()).run([0, True], 0)


def test_inf_and_minus_inf_in_one_trajectory_is_a_clear_error():
    b = cf.ModelBank([cf.LinearPhaseModel([[.5]], [0.], cf.UniformNoise([1.]), cf.Box([-10.], [10.]))])
    with pytest.raises(cf.ValidationError, match="finite or NaN"):
        cf.ContextFilter(b).run(np.array([[np.inf], [-np.inf]]), 0)
    with pytest.raises(cf.ValidationError, match="finite or NaN"):
        cf.filter_batch(b, [np.array([[0.0], [0.0]]), np.array([[np.inf], [-np.inf]])], 0)


def test_filter_batch_missing_only_trajectories_and_pickled_bank_caches():
    """Review: a 2-D bank's trajectories of missing points only were taken for one trajectory; a
    pickled bank's packed arrays came back writable (the cache is now rebuilt after unpickling)."""
    import pickle
    b = cf.ModelBank([cf.LinearPhaseModel(np.eye(2) * 0.5, [0, 0], cf.UniformNoise([1., 1.]), cf.Box([-5, -5], [5, 5]))])
    assert [r.contexts() for r in cf.filter_batch(b, [[None], [None, None]], 0)] == \
        [[frozenset({0})], [frozenset({0})] * 2] == \
        [cf.ContextFilter(b).run(z, 0).contexts() for z in ([None], [None, None])]
    with pytest.raises(cf.ValidationError, match="looks like one"):
        cf.filter_batch(b, [[0.0, 1.0], [0.5, 0.5]], 0)
    _ = b.packed
    back = pickle.loads(pickle.dumps(b))
    assert not back.packed.log_prior.flags.writeable and not back.packed.P.flags.writeable


def test_results_compare_by_value_and_print_briefly():
    """Review 10 #12: FilterResult / Prediction / Coverage == raised 'truth value of an array is ambiguous';
    review 11: a result printed its whole mu array."""
    import copy

    from ctxfilter.systems import figure1
    system = figure1()
    trials = system.sample_trials(0, 3, rng=1)
    runs = [cf.ContextFilter(system.bank).run(t.observations, 0) for t in trials]
    again = cf.ContextFilter(system.bank).run(trials[0].observations, 0)
    assert runs[0] == again and not (runs[0] != again) and runs[0] != runs[1]
    assert runs[0] == copy.deepcopy(runs[0])
    assert cf.filter_batch(system.bank, [trials[0].observations], 0)[0] == runs[0]
    text = repr(runs[0])
    assert text.startswith("FilterResult(policy=0, T=") and "log_likelihood=" in text and len(text) < 200
    f = cf.ContextFilter(system.bank)
    f.reset(0, trials[0].observations[0])
    assert f.predict() == f.predict()
    assert cf.explained_fraction(system.bank, trials) == cf.explained_fraction(system.bank, trials)
    with pytest.raises(TypeError):
        hash(runs[0])
