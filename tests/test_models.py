"""Model objects: logpdf semantics, sampling, validation, immutability."""

import numpy as np
import pytest

import ctxfilter as cf


def _model(**kw):
    args = dict(A=[[0.9, 0.1], [0.0, 0.8]], b=[0.0, 0.1], noise=cf.UniformNoise([0.1, 0.1]),
                domain=cf.Box([-1.0, -1.0], [1.0, 1.0]))
    args.update(kw)
    return cf.LinearPhaseModel(**args)


def test_linear_logpdf_semantics():
    # dyadic numbers: every sum below is exact, so the boundary tests are exact too
    m = _model(A=[[0.5, 0.0], [0.0, 0.5]], b=[0.0, 0.125], noise=cf.UniformNoise([0.125, 0.125]))
    y = np.array([0.5, 0.25])
    mean = np.array([0.25, 0.25])
    assert m.logpdf(y, mean) == pytest.approx(-np.log(0.25 * 0.25))
    assert m.logpdf(y, mean + [0.125, -0.125]) == pytest.approx(-np.log(0.0625))   # closed support
    assert m.logpdf(y, [np.nextafter(0.375, 1), 0.25]) == -np.inf                   # just outside the noise
    assert m.logpdf([1.5, 0.0], [0.75, 0.125]) == -np.inf                           # y outside the domain
    near = _model(A=[[0.5, 0.0], [0.0, 0.5]], b=[0.0, 0.125], noise=cf.UniformNoise([0.125, 0.125]),
                  domain=cf.Box([-1.0, -1.0], [0.3, 1.0]))
    assert near.logpdf([0.5, 0.25], [0.35, 0.25]) == -np.inf                         # y_next outside the domain
    Y = np.array([[0.5, 0.2], [0.0, 0.0]])
    out = m.logpdf(Y, Y @ m.A.T + m.b)
    assert out.shape == (2,) and np.all(np.isfinite(out))


def test_linear_sample_stays_in_model():
    m = _model(noise=cf.TruncatedGaussian(np.eye(2) * 0.01, 2.0))
    traj = m.sample([0.5, 0.5], 50, np.random.default_rng(0))
    assert traj.shape[1] == 2 and traj.shape[0] <= 51
    assert np.all(np.isfinite(m.logpdf(traj[:-1], traj[1:])))
    np.testing.assert_array_equal(traj, m.sample([0.5, 0.5], 50, 0))
    with pytest.raises(cf.ValidationError, match="'y0' parameter of LinearPhaseModel.sample must lie in"):
        m.sample([5.0, 0.0], 3, 0)


def test_linear_model_validation():
    with pytest.raises(cf.ValidationError, match=r"'A' parameter of LinearPhaseModel must have shape \(2, 2\)"):
        _model(A=np.eye(3))
    with pytest.raises(cf.ValidationError, match=r"'b' parameter of LinearPhaseModel must have shape \(2,\)"):
        _model(b=[0.0])
    with pytest.raises(cf.ValidationError, match="'domain' parameter of LinearPhaseModel must have dimension 2"):
        _model(domain=cf.Box([0.0], [1.0]))
    with pytest.raises(cf.ParameterTypeError, match="'noise' parameter"):
        _model(noise=np.eye(2))
    with pytest.raises(cf.ParameterTypeError, match="'domain' parameter"):
        _model(domain=[0, 1])
    with pytest.raises(cf.ValidationError, match="'A'.*finite"):
        _model(A=[[np.inf, 0], [0, 1]])
    with pytest.raises(cf.ParameterTypeError, match="'policy'"):
        _model(policy="left")
    with pytest.raises(cf.ValidationError, match="'policy'"):
        _model(policy=-1)
    with pytest.raises(cf.ParameterTypeError, match="'A'"):
        _model(A=[["a", "b"], ["c", "d"]])


def test_models_are_immutable_values():
    m = _model(label="A")
    with pytest.raises(ValueError):
        m.A[0, 0] = 3.0
    assert m == _model(label="A") and hash(m) == hash(_model(label="A"))
    assert m != _model(label="B")
    assert "A (policy 0)" in str(m)


def _markov():
    P = np.array([[0.5, 0.5, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
    return cf.MarkovModel(P, [0, 1, 2])


def test_markov_logpdf_exact_zeros():
    m = _markov()
    assert m.logpdf(0, 1) == pytest.approx(np.log(0.5))
    assert m.logpdf(0, 2) == -np.inf
    assert m.logpdf(1, 2) == 0.0
    np.testing.assert_array_equal(m.logpdf([0, 1], [2, 2]), [-np.inf, 0.0])
    sub = cf.MarkovModel([[1.0, 0.0, 0.0], [0.3, 0.7, 0.0], [0.0, 0.0, 0.0]], [0, 1])
    assert sub.contains(1) and not sub.contains(2)
    assert sub.logpdf(2, 0) == -np.inf          # starting outside the domain
    s = sub.sample(1, 200, np.random.default_rng(0))
    assert set(s.tolist()) <= {0, 1}
    assert np.all(np.isfinite(sub.logpdf(s[:-1], s[1:])))


def test_markov_sample_frequencies():
    m = _markov()
    s = m.sample(0, 30000, np.random.default_rng(1))
    from_0 = s[1:][s[:-1] == 0]
    assert abs(np.mean(from_0 == 1) - 0.5) < 0.02
    assert np.all(s[1:][s[:-1] == 1] == 2)


def test_markov_validation():
    with pytest.raises(cf.ValidationError, match="row 0 sums to"):
        cf.MarkovModel([[0.5, 0.4], [0.0, 1.0]], [0, 1])
    with pytest.raises(cf.ValidationError, match="non-negative"):
        cf.MarkovModel([[1.5, -0.5], [0.0, 1.0]], [0, 1])
    with pytest.raises(cf.ValidationError, match="outside the domain"):
        cf.MarkovModel([[0.5, 0.5], [0.0, 1.0]], [0])
    with pytest.raises(cf.ValidationError, match="square"):
        cf.MarkovModel([[1.0, 0.0]], [0])
    with pytest.raises(cf.ValidationError, match=r"symbols in \[0, 2\)"):
        cf.MarkovModel(np.eye(2), [0, 2])
    with pytest.raises(cf.ValidationError, match="at least one symbol"):
        cf.MarkovModel(np.eye(2), [])
    with pytest.raises(cf.ValidationError, match=r"symbol in \[0, 3\)"):
        _markov().logpdf(0, 3)


def test_booleans_as_coordinates_are_refused_everywhere():
    """Review 12 #14: a list holding a bool (or a bool array) was read as 1.0 / 0.0 by the models' and
    domains' point methods and by Trial, while the filter refused it."""
    from ctxfilter.systems import figure1
    m = figure1().bank.models[0]
    for call in (lambda y: m.logpdf(y, [0.5, 0.1]), m.mean_next, m.noise_scale, m.contains, m.domain.contains):
        for y in ([True, 0.0], np.array([True, False]), [[0.1, 0.2], [np.True_, 0.0]]):
            with pytest.raises(cf.ParameterTypeError, match="booleans"):
                call(y)
    with pytest.raises(cf.ParameterTypeError, match="'observations' parameter of Trial .* got booleans"):
        cf.Trial([[True, 0.0], [0.5, 0.1], [0.4, 0.05]], policy=0)
    assert np.isfinite(m.logpdf([1.0, 0.0], m.mean_next([1.0, 0.0])))        # numbers still pass
