"""Bad input to the filter: clear exceptions naming the parameter, never a numba typing error."""

import numpy as np
import pytest

import ctxfilter as cf
from ctxfilter.systems import figure1


@pytest.fixture(scope="module")
def bank():
    return figure1().bank


@pytest.fixture(scope="module")
def mbank():
    return cf.ModelBank([cf.MarkovModel([[0.5, 0.5], [1.0, 0.0]], [0, 1])])


def test_run_bad_trajectories(bank):
    f = cf.ContextFilter(bank)
    with pytest.raises(cf.ValidationError, match=r"'zs' parameter of ContextFilter.run must have shape \(T, 2\)"):
        f.run(np.zeros((5, 3)), 0)
    with pytest.raises(cf.ValidationError, match="at least one observation"):
        f.run(np.zeros((0, 2)), 0)
    with pytest.raises(cf.ValidationError, match="finite or NaN.*observation 1"):
        f.run([[0.5, 0.0], [np.inf, 0.0]], 0)
    with pytest.raises(cf.ParameterTypeError, match="'zs'"):
        f.run([["a", "b"]], 0)
    with pytest.raises(cf.ParameterTypeError, match="'zs'"):
        f.run("zs", 0)
    with pytest.raises(cf.ValidationError, match=r"policies \[0, 1\]; got 7"):
        f.run(np.zeros((3, 2)), 7)
    with pytest.raises(cf.ParameterTypeError, match="'policy'"):
        f.run(np.zeros((3, 2)), "left")


def test_update_bad_observations(bank):
    f = cf.ContextFilter(bank)
    with pytest.raises(cf.ValidationError, match="call reset"):
        f.update([0.5, 0.0])
    f.reset(0, [0.8, 0.0])
    with pytest.raises(cf.ValidationError, match=r"'z' parameter of ContextFilter.update must have shape \(2,\)"):
        f.update([0.5])
    with pytest.raises(cf.ValidationError, match="must be finite"):
        f.update([np.inf, 0.0])
    with pytest.raises(cf.ParameterTypeError, match="'z'"):
        f.update("0.5")
    with pytest.raises(cf.ParameterTypeError, match="'z'"):
        f.update({"a": 1})


def test_symbol_inputs(mbank):
    f = cf.ContextFilter(mbank)
    with pytest.raises(cf.ValidationError, match=r"symbol in \[0, 2\); got 2"):
        f.reset(0, 2)
    f.reset(0, 0)
    with pytest.raises(cf.ParameterTypeError, match="integer symbol"):
        f.update(0.5)
    with pytest.raises(cf.ParameterTypeError, match="integer symbol"):
        f.update("1")
    with pytest.raises(cf.ValidationError, match=r"symbols in \[0, 2\); observation 1 is 5"):
        f.run([0, 5], 0)
    with pytest.raises(cf.ValidationError, match="1-D sequence"):
        f.run([[0, 1]], 0)
    with pytest.raises(cf.ValidationError, match="integer symbols"):
        f.run([0.0, 0.5], 0)
    r = f.run([0, None, 1.0, np.nan], 0)        # None / NaN are missing
    assert r.log_likelihoods[1] == 0.0 and r.log_likelihoods[3] == 0.0


def test_filter_batch_bad_input(bank):
    with pytest.raises(cf.ValidationError, match="one per trajectory"):
        cf.filter_batch(bank, [np.zeros((2, 2))] * 3, [0, 1])
    with pytest.raises(cf.ValidationError, match=r"'trajectories\[1\]' parameter of filter_batch"):
        cf.filter_batch(bank, [np.zeros((2, 2)), np.zeros((2, 5))], 0)
    with pytest.raises(cf.ParameterTypeError, match="'bank'"):
        cf.filter_batch([1, 2], [np.zeros((2, 2))], 0)
    with pytest.raises(cf.ValidationError, match="'n_threads'"):
        cf.filter_batch(bank, [np.zeros((2, 2))], 0, n_threads=0)
    assert cf.filter_batch(bank, [], 0) == []


def test_constructor_bad_input(bank):
    with pytest.raises(cf.ParameterTypeError, match="'bank' parameter of ContextFilter must be a ModelBank"):
        cf.ContextFilter([1, 2, 3])
    with pytest.raises(cf.ParameterTypeError, match="'registry'"):
        cf.ContextFilter(bank, registry={})


def test_errors_are_builtin_subclasses():
    assert issubclass(cf.ValidationError, ValueError)
    assert issubclass(cf.ParameterTypeError, TypeError)
    assert issubclass(cf.FileFormatError, ValueError)
    assert issubclass(cf.EmptyContextError, RuntimeError)
    for e in (cf.ValidationError, cf.ParameterTypeError, cf.FileFormatError, cf.EmptyContextError):
        assert issubclass(e, cf.CtxfilterError)


def test_flat_one_dimensional_trajectory_with_none():
    """Review 10 #6: for a 1-D bank [0.5, None, 0.7] was refused as 'ragged' (None became a NaN row
    among scalars); it is the flat trajectory [0.5, nan, 0.7]."""
    bank = cf.ModelBank([cf.LinearPhaseModel([[0.9]], [0.0], cf.UniformNoise([0.2]), cf.Box([-2.0], [2.0]))])
    want = cf.ContextFilter(bank).run(np.array([0.5, np.nan, 0.4]), 0)
    for kw in ({}, dict(window=2), dict(on_empty="skip")):
        got = cf.ContextFilter(bank, **kw).run([0.5, None, 0.4], 0)
        assert got.contexts() == want.contexts()
        assert cf.filter_batch(bank, [[0.5, None, 0.4]], 0, **kw)[0].contexts() == want.contexts()


def test_booleans_as_coordinates_are_refused_in_any_container():
    """Review 10 #15: a bool array was refused but a bool inside a list was read as 1.0."""
    bank = figure1().bank
    one = cf.ModelBank([cf.LinearPhaseModel([[0.9]], [0.0], cf.UniformNoise([0.2]), cf.Box([-2.0], [2.0]))])
    for call in (lambda: cf.ContextFilter(one).run([True, 0.5], 0),
                 lambda: cf.ContextFilter(bank).run([[True, 0.5], [0.1, 0.2]], 0),
                 lambda: cf.ContextFilter(bank).reset(0, [True, 0.5]),
                 lambda: cf.filter_batch(bank, [[[True, 0.5], [0.1, 0.2]]], 0),
                 lambda: cf.ContextFilter(bank).run([np.array([True, False]), [0.1, 0.2]], 0)):
        with pytest.raises(cf.ParameterTypeError, match="boolean|bool|True"):
            call()
    f = cf.ContextFilter(bank)
    f.reset(0, [0.5, 0.1])
    with pytest.raises(cf.ParameterTypeError):
        f.update([np.True_, 0.1])
    # integers are real numbers
    cf.ContextFilter(bank).run([[1, 0], [0.9, 0.0]], 0)


def test_swapped_arguments_get_a_hint():
    """Review 11 #5: run(zs, policy) but reset(policy, z); a swap printed the whole trajectory."""
    bank = figure1().bank
    Z = np.array([[0.8, 0.0], [0.7, -0.05]])
    with pytest.raises(cf.ParameterTypeError, match=r"takes \(zs, policy\)"):
        cf.ContextFilter(bank).run(0, Z)
    with pytest.raises(cf.ParameterTypeError, match=r"takes \(policy, z\)"):
        cf.ContextFilter(bank).reset(Z[0], 0)
    # review 12 #15: ragged input gave NumPy's ValueError, from the hint itself and from reset/update
    ragged = [[0.1, 0.2], [0.3]]
    with pytest.raises(cf.ParameterTypeError, match=r"takes \(policy, z\).*a ragged list of 2 items"):
        cf.ContextFilter(bank).reset(ragged, 0)
    with pytest.raises(cf.ParameterTypeError, match=r"takes \(zs, policy\).*a ragged list"):
        cf.ContextFilter(bank).run(0, ragged)
    f = cf.ContextFilter(bank)
    with pytest.raises(cf.ParameterTypeError, match="'z' parameter of ContextFilter.reset"):
        f.reset(0, ragged)
    f.reset(0, Z[0])
    with pytest.raises(cf.ParameterTypeError, match="'z' parameter of ContextFilter.update"):
        f.update(ragged)


def test_masked_observations_are_missing_ones():
    """Review 12 #9: a masked row crashed update()/reset() with a raw TypeError, and run() used the hidden
    values; a masked entry now reads as missing (NaN) in every path."""
    system = figure1()
    z = system.sample_trial(policy=0, rng=3).observations
    m = np.ma.masked_array(z.copy(), mask=np.zeros_like(z, dtype=bool))
    m.mask[2] = True
    m.mask[4, 1] = True                                  # one coordinate masked: the observation is missing
    nan = np.where(m.mask, np.nan, z)
    want = cf.ContextFilter(system.bank).run(nan, 0)
    assert cf.ContextFilter(system.bank).run(m, 0) == want
    f, g = cf.ContextFilter(system.bank), cf.ContextFilter(system.bank)
    f.reset(0, m[0])
    g.reset(0, nan[0])
    for t in range(1, len(z)):
        f.update(m[t])
        g.update(nan[t])
        np.testing.assert_array_equal(f.log_mu, g.log_mu)


def test_filter_batch_takes_trials_and_their_policies():
    """Review 11 #2: a TrialSet was taken for one trajectory ('wrap it in a list')."""
    system = figure1()
    ts = cf.sample_behavior(system, None, 3, seed=1, progress=False)
    got = cf.filter_batch(system.bank, ts)
    want = cf.filter_batch(system.bank, [t.observations for t in ts], [t.policy for t in ts])
    assert got == want and [r.policy for r in got] == [t.policy for t in ts]
    with pytest.raises(cf.ValidationError, match="'policies'.*required"):
        cf.filter_batch(system.bank, [t.observations for t in ts])


def test_state_before_the_first_reset_is_refused():
    """Review 11 #14: mu read zeros (not a distribution) and context an empty set before any reset."""
    f = cf.ContextFilter(figure1().bank)
    for name in ("mu", "log_mu", "context", "context_id"):
        with pytest.raises(cf.ValidationError, match="reset"):
            getattr(f, name)
    f.reset(0, None)                      # a reset without an observation: the policy's priors
    assert abs(f.mu.sum() - 1.0) < 1e-12 and f.context


def test_filter_batch_argument_mistakes_are_named():
    """Review 12 #8, #13, #16: swapped trajectories and policies got advice for another mistake; a 0-d
    policy array, a 0-d trajectories array and a non-registry raised raw errors; a dict passed as policies."""
    system = figure1()
    bank = system.bank
    z1, z2 = (system.sample_trial(policy=0, rng=r).observations for r in (1, 2))
    with pytest.raises(cf.ParameterTypeError, match=r"takes \(bank, trajectories, policies\)"):
        cf.filter_batch(bank, [0, 0], [z1, z2])
    assert cf.filter_batch(bank, [z1, z2], np.array(0)) == cf.filter_batch(bank, [z1, z2], 0)
    with pytest.raises(cf.ParameterTypeError, match="'trajectories'"):
        cf.filter_batch(bank, np.array(5.0), 0)
    with pytest.raises(cf.ParameterTypeError, match="'policies'"):
        cf.filter_batch(bank, [z1, z2], {0: "x", 1: "y"})
    with pytest.raises(cf.ParameterTypeError, match="'policies' parameter of filter_batch: item 1 is 0.5"):
        cf.filter_batch(bank, [z1, z2], [0, 0.5])
    with pytest.raises(cf.ValidationError, match="'policies' parameter of filter_batch: item 0 is 7"):
        cf.filter_batch(bank, [z1, z2], [7, 0])
    for bad in ({}, 0):
        with pytest.raises(cf.ParameterTypeError, match="'registry' parameter of filter_batch"):
            cf.filter_batch(bank, [z1], 0, registry=bad)


def test_filter_batch_reads_masks_and_refuses_booleans_in_object_arrays():
    """Review 12 #9 / #14 through filter_batch: masked rows are missing; a bool in an object array is refused."""
    system = figure1()
    z = system.sample_trial(policy=0, rng=3).observations
    m = np.ma.masked_array(z.copy(), mask=np.zeros_like(z, dtype=bool))
    m.mask[2] = True
    want = cf.ContextFilter(system.bank).run(np.where(m.mask, np.nan, z), 0)
    got = cf.filter_batch(system.bank, [m], 0, registry=want.registry)[0]
    assert got == want
    with pytest.raises(cf.ParameterTypeError, match="trajectories\\[0\\]"):
        cf.filter_batch(system.bank, [np.array([[True, 0.0], [0.5, 0.1]], dtype=object)], 0)
