"""ModelBank: grouping, packing, validation, save/load (no pickle, atomic, checked)."""

import json
import os
import zipfile

import numpy as np
import pytest

import ctxfilter as cf
from ctxfilter.systems import figure1


def _linear(policy=0, d=2, label=None):
    return cf.LinearPhaseModel(np.eye(d) * 0.5, np.zeros(d), cf.UniformNoise(np.ones(d)),
                               cf.Box(-np.ones(d), np.ones(d)), policy=policy, label=label)


def test_bank_grouping():
    bank = cf.ModelBank([_linear(0), _linear(3), _linear(0)], priors=[1, 2, 3])
    assert bank.policies == (0, 3)
    np.testing.assert_array_equal(bank.indices(0), [0, 2])
    assert len(bank) == 3 and bank[1].policy == 3
    assert "3 linear models" in repr(bank)
    assert bank.labels == ("M0", "M1", "M2")


def test_bank_validation():
    with pytest.raises(cf.ValidationError, match="at least one model"):
        cf.ModelBank([])
    with pytest.raises(cf.ValidationError, match="one dimension; model 0 has d=2 but model 1 has d=3"):
        cf.ModelBank([_linear(d=2), _linear(d=3)])
    with pytest.raises(cf.ValidationError, match="one kind"):
        cf.ModelBank([_linear(), cf.MarkovModel(np.eye(2), [0, 1])])
    with pytest.raises(cf.ValidationError, match="one alphabet"):
        cf.ModelBank([cf.MarkovModel(np.eye(2), [0, 1]), cf.MarkovModel(np.eye(3), [0, 1])])
    with pytest.raises(cf.ParameterTypeError, match="item 1 is str"):
        cf.ModelBank([_linear(), "model"])
    with pytest.raises(cf.ParameterTypeError, match="single model"):
        cf.ModelBank(_linear())
    with pytest.raises(cf.ValidationError, match=r"'priors' parameter of ModelBank must have shape \(2,\)"):
        cf.ModelBank([_linear(), _linear()], priors=[1.0])
    with pytest.raises(cf.ValidationError, match="non-negative"):
        cf.ModelBank([_linear(), _linear()], priors=[1.0, -1.0])
    with pytest.raises(cf.ValidationError, match="policy 1 a total prior of 0"):
        cf.ModelBank([_linear(0), _linear(1)], priors=[1.0, 0.0])
    bank = cf.ModelBank([_linear(0)])
    with pytest.raises(cf.ValidationError, match=r"one of the bank's policies \[0\]; got 5"):
        bank.indices(5)


def test_save_load_round_trip_exact(tmp_path):
    bank = figure1().bank
    poly = cf.LinearPhaseModel(np.eye(2), np.zeros(2), cf.BoxTruncatedGaussian([0.1, 0.2], [0.3, 0.3]),
                               cf.Polytope.from_points(np.random.default_rng(0).normal(size=(20, 2)), 0.1),
                               policy=2, label="poly")
    bank = cf.ModelBank(list(bank.models) + [poly], list(bank.priors) + [0.5])
    path = tmp_path / "bank.npz"
    bank.save(path)
    back = cf.ModelBank.load(path)
    assert back.models == bank.models
    np.testing.assert_array_equal(back.priors, bank.priors)
    for a, b in zip(back.packed, bank.packed):
        if isinstance(a, np.ndarray):
            np.testing.assert_array_equal(a, b)
    # loads without pickle
    with np.load(path, allow_pickle=False) as npz:
        assert "__meta__" in npz.files
    assert [p.name for p in tmp_path.iterdir()] == ["bank.npz"]   # no temp file left
    umask = os.umask(0)
    os.umask(umask)
    assert path.stat().st_mode & 0o777 == 0o666 & ~umask        # the usual mode, not mkstemp's 0600


def test_save_load_markov(tmp_path):
    bank = cf.ModelBank([cf.MarkovModel([[0.2, 0.8], [1.0, 0.0]], [0, 1], label="x"),
                         cf.MarkovModel([[1.0, 0.0], [0.0, 0.0]], [0], policy=1)], priors=[3, 1])
    bank.save(tmp_path / "m.npz")
    back = cf.ModelBank.load(tmp_path / "m.npz")
    assert back.models == bank.models


def test_truncated_file_refused(tmp_path):
    path = tmp_path / "bank.npz"
    figure1().bank.save(path)
    data = path.read_bytes()
    (tmp_path / "cut.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(cf.FileFormatError, match="damaged or truncated"):
        cf.ModelBank.load(tmp_path / "cut.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip at all")
    with pytest.raises(cf.FileFormatError, match="not a zip archive") as err:
        cf.ModelBank.load(tmp_path / "junk.npz")
    assert "pickle" not in str(err.value)       # review 11 #7a: numpy's advice to unpickle was passed on
    np.save(tmp_path / "arr.npy", np.zeros(3))
    (tmp_path / "arr.npz").write_bytes((tmp_path / "arr.npy").read_bytes())
    with pytest.raises(cf.FileFormatError, match="not a ctxfilter file"):
        cf.ModelBank.load(tmp_path / "arr.npz")


def _rewrite(path, out, edit):
    with np.load(path, allow_pickle=False) as npz:
        arrays = {k: npz[k] for k in npz.files}
    meta = json.loads(arrays["__meta__"].tobytes())
    edit(arrays, meta)
    arrays["__meta__"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    np.savez(out, **arrays)


def test_edited_file_refused(tmp_path):
    path = tmp_path / "bank.npz"
    figure1().bank.save(path)

    def change_value(arrays, meta):
        arrays["m0.A"] = arrays["m0.A"] + 1e-9
    _rewrite(path, tmp_path / "edited.npz", change_value)
    with pytest.raises(cf.FileFormatError, match="checksum mismatch"):
        cf.ModelBank.load(tmp_path / "edited.npz")

    def relabel(arrays, meta):
        meta["models"][0]["label"] = "EDITED"
    _rewrite(path, tmp_path / "relabel.npz", relabel)
    with pytest.raises(cf.FileFormatError, match="checksum mismatch"):
        cf.ModelBank.load(tmp_path / "relabel.npz")

    def newer(arrays, meta):
        meta["version"] = 99
    _rewrite(path, tmp_path / "newer.npz", newer)
    with pytest.raises(cf.FileFormatError, match="newer than this ctxfilter reads"):
        cf.ModelBank.load(tmp_path / "newer.npz")

    def other(arrays, meta):
        meta["format"] = "something.else"
    _rewrite(path, tmp_path / "other.npz", other)
    with pytest.raises(cf.FileFormatError, match="expected a 'ctxfilter.ModelBank' file"):
        cf.ModelBank.load(tmp_path / "other.npz")

    def drop(arrays, meta):
        del arrays["m1.b"]
    _rewrite(path, tmp_path / "drop.npz", drop)
    with pytest.raises(cf.FileFormatError, match="do not match its metadata"):
        cf.ModelBank.load(tmp_path / "drop.npz")


def test_failed_save_leaves_previous_file(tmp_path, monkeypatch):
    path = tmp_path / "bank.npz"
    bank = figure1().bank
    bank.save(path)
    before = path.read_bytes()

    def boom(*a, **k):
        raise OSError("disk full")
    monkeypatch.setattr(np, "savez_compressed", boom)
    with pytest.raises(OSError, match="disk full"):
        bank.save(path)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bank.npz"]


def test_no_pickle_in_archive(tmp_path):
    path = tmp_path / "bank.npz"
    figure1().bank.save(path)
    with zipfile.ZipFile(path) as zf:
        for name in zf.namelist():
            header = zf.read(name)[:128]
            assert b"'descr': '|O'" not in header and b"'descr': 'O'" not in header


def test_transition_loglik_and_domain_membership():
    bank = figure1().bank
    tr = figure1().sample_trial(0, 3)
    ll = bank.transition_loglik(tr.observations)
    assert ll.shape == (len(tr) - 1, len(bank))
    assert np.all(np.isfinite(ll[:, tr.annotations["model"]]))
    dm = bank.domain_membership(tr.observations)
    assert dm.shape == (len(tr), len(bank)) and dm[:, tr.annotations["model"]].all()
    with pytest.raises(cf.ValidationError, match="no missing"):
        bank.transition_loglik(np.vstack([tr.observations, [np.nan, np.nan]]))
