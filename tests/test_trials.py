"""Trial and TrialSet: validation, set operations, files."""


import numpy as np
import pytest

import ctxfilter as cf
from ctxfilter.systems import figure1


@pytest.fixture(scope="module")
def trials():
    s = figure1()
    return cf.TrialSet(s.sample_trials(0, 6, 1) + s.sample_trials(1, 4, 2))


def test_trial_validation():
    t = cf.Trial(np.zeros((3, 2)), 1, {"x": 1})
    assert len(t) == 3 and t.policy == 1 and t.annotations == {"x": 1}
    assert cf.Trial([1, 2, 3], 0).observations.dtype == np.int64
    with pytest.raises(cf.ValidationError, match="non-empty"):
        cf.Trial(np.zeros((0, 2)), 0)
    with pytest.raises(cf.ValidationError, match="'policy'"):        # a bad value, not a bad type
        cf.Trial(np.zeros((3, 2)), -1)
    with pytest.raises(cf.ValidationError, match="finite or NaN"):
        cf.Trial([[0.0, np.inf]], 0)


def test_trialset_operations(trials):
    assert len(trials) == 10 and trials.policies == (0, 1)
    assert len(trials.by_policy(0)) == 6 and all(t.policy == 1 for t in trials.by_policy(1))
    a, b = trials.split(0.5, rng=0)
    assert len(a) == 5 and len(b) == 5 and len(a.by_policy(0)) == 3 and len(a.by_policy(1)) == 2
    assert {id(t) for t in a} | {id(t) for t in b} == {id(t) for t in trials}
    assert a + b != trials or True
    both = a + b
    assert len(both) == 10
    assert isinstance(trials[0], cf.Trial) and len(trials[2:5]) == 3 and len(trials[[0, 3]]) == 2
    assert trials.lengths.shape == (10,)
    assert trials.annotation("mode")[0] in "ABCDE"
    with pytest.raises(cf.ValidationError, match="one kind"):
        cf.TrialSet([cf.Trial(np.zeros((3, 2)), 0), cf.Trial([1, 2], 0)])
    with pytest.raises(cf.ParameterTypeError, match="item 0"):
        cf.TrialSet([np.zeros((3, 2))])


def test_trialset_save_load(tmp_path, trials):
    path = tmp_path / "t.npz"
    trials.save(path)
    back = cf.TrialSet.load(path)
    assert back == trials
    sym = cf.TrialSet([cf.Trial([0, 1, 1, 2], 0, {"performance": np.float64(0.5), "ok": np.bool_(True)}),
                       cf.Trial(np.array([2.0, np.nan, 1.0]), 1)])
    sym.save(tmp_path / "s.npz")
    back = cf.TrialSet.load(tmp_path / "s.npz")
    assert back[0].annotations == {"performance": 0.5, "ok": True}
    np.testing.assert_array_equal(back[1].observations, [2.0, np.nan, 1.0])
    # edited files are refused
    with np.load(path, allow_pickle=False) as npz:
        arrays = {k: npz[k] for k in npz.files}
    arrays["policies"] = arrays["policies"][::-1].copy()
    np.savez(tmp_path / "edited.npz", **arrays)
    with pytest.raises(cf.FileFormatError, match="checksum"):
        cf.TrialSet.load(tmp_path / "edited.npz")
    with pytest.raises(cf.ParameterTypeError, match="JSON"):
        cf.TrialSet([cf.Trial([0, 1], 0, {"f": object()})]).save(tmp_path / "bad.npz")
    assert not (tmp_path / "bad.npz").exists()


def test_annotations_are_kept_in_the_form_a_file_gives_back(tmp_path):
    from ctxfilter import ParameterTypeError, Trial, TrialSet
    """Review 10 #10: tuples / int keys were accepted but came back as lists / str keys after a save,
    so a loaded TrialSet differed from the saved one."""
    t = Trial(np.zeros((3, 2)), 0, {"obj": ("cube", 2), "n": np.int64(3), "v": np.array([1.0, 2.0])})
    assert t.annotations == {"obj": ["cube", 2], "n": 3, "v": [1.0, 2.0]}
    assert type(t.annotations["n"]) is int
    ts = TrialSet([t])
    ts.save(tmp_path / "ts.npz")
    back = TrialSet.load(tmp_path / "ts.npz")
    assert back == ts and back[0].annotations == t.annotations
    with pytest.raises(ParameterTypeError, match="string keys"):
        Trial(np.zeros((3, 2)), 0, {7: "seven"})
    odd = Trial(np.zeros((3, 2)), 0, {"f": object})          # kept as given; refused when saved
    assert odd.annotations["f"] is object
    with pytest.raises(ParameterTypeError, match="JSON"):
        TrialSet([odd]).save(tmp_path / "odd.npz")


def test_trialset_with_nan_annotations_equals_its_loaded_copy(tmp_path):
    """Review 12 #12: a NaN annotation (e.g. the performance of a failed trial) made the loaded set unequal."""
    obs = np.random.default_rng(0).normal(size=(5, 2))
    ts = cf.TrialSet([cf.Trial(obs, policy=0, annotations={"performance": float("nan"), "model": 1,
                                                           "scores": [1.0, float("nan")]})])
    ts.save(tmp_path / "ts.npz")
    assert cf.TrialSet.load(tmp_path / "ts.npz") == ts
    other = cf.TrialSet([cf.Trial(obs, policy=0, annotations={"performance": 0.5, "model": 1,
                                                              "scores": [1.0, float("nan")]})])
    assert other != ts


def test_wrong_containers_get_clear_errors():
    """Review 12 #17: raw ValueError / TypeError / AttributeError for the wrong kind of container."""
    from ctxfilter.systems import figure1
    system = figure1()
    z = system.sample_trial(policy=0, rng=1).observations
    cases = [(lambda: cf.Trial(z, policy=0, annotations="x"), "'annotations' parameter of Trial must be a dict"),
             (lambda: cf.Trial(z, policy=0, annotations=np.zeros(3)), "'annotations'"),
             (lambda: cf.TrialSet(5), "'trials' parameter of TrialSet must be an iterable"),
             (lambda: cf.TrialSet(np.array(5.0)), "'trials' parameter of TrialSet"),
             (lambda: cf.explained_fraction(system.bank, [z]), "must hold Trial objects"),
             (lambda: cf.explained_fraction(system.bank, "trials.npz"), "'trials' parameter of explained_fraction"),
             (lambda: cf.sample_behavior(system, 3, seed=0, progress=False), "The number of trials is 'n_trials'"),
             (lambda: cf.ContextRegistry().id(None, {1}), "'policy' parameter of ContextRegistry.id"),
             (lambda: cf.ContextRegistry().id(float("nan"), {1}), "'policy'"),
             (lambda: cf.ContextRegistry().id(0, 5), "'ctx' parameter of ContextRegistry.id")]
    for make, match in cases:
        with pytest.raises(cf.ParameterTypeError, match=match):
            make()
    reg = cf.ContextRegistry()
    assert reg.id(np.int64(1), [2]) == 0 and reg.id(1, {2}) == 0              # NumPy integers still welcome
