"""The Mixture of Experts: EM never decreases its objective, it recovers a known
piecewise-linear mapping that one ridge regression cannot, and it saves exactly."""
import warnings

import numpy as np
import pytest

from stages.moe import ConvergenceWarning, MixtureOfExperts, gaussian_logpdf


def piecewise(n=3000, seed=0):
    """A known continuous piecewise-linear map, y = A_k x + c_k on three bands of x0."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(-3, 3, (n, 2))
    region = np.digitize(x[:, 0], [-1, 1])
    A = np.array([[[-2.0, 1.0]], [[0.5, 1.0]], [[3.0, 1.0]]])
    c = np.array([[-2.5], [0.0], [-2.5]])      # continuous at x0 = -1 and x0 = 1
    y = np.einsum("nij,nj->ni", A[region], x) + c[region] + 0.01 * rng.normal(size=(n, 1))
    return x, y


def test_em_objective_never_decreases():
    x, y = piecewise()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        m = MixtureOfExperts(4, ridge=0.1, max_iter=40).fit(x, y)
    d = np.diff(m.objective_)
    assert len(d) >= 5
    assert np.all(d >= -1e-9 * np.abs(np.array(m.objective_[1:]))), d.min()


def test_recovers_piecewise_linear_mapping_that_ridge_cannot():
    x, y = piecewise()
    xt, yt = piecewise(1000, seed=1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        moe = MixtureOfExperts(3, ridge=1e-3, max_iter=200).fit(x, y)
        ridge = MixtureOfExperts(1, ridge=1e-3, max_iter=5).fit(x, y)
    err_moe = np.sqrt(np.mean((moe.predict(xt) - yt) ** 2))
    err_ridge = np.sqrt(np.mean((ridge.predict(xt) - yt) ** 2))
    assert err_ridge > 1.0          # one plane cannot fit three
    assert err_moe < 0.1            # small errors only near the two boundaries
    # away from the boundaries, the experts are the true planes
    inner = np.abs(np.abs(xt[:, 0]) - 1) > 0.3
    assert np.sqrt(np.mean((moe.predict(xt[inner]) - yt[inner]) ** 2)) < 0.05


def test_ridge_damping_shrinks_coefficients():
    x, y = piecewise()
    small = MixtureOfExperts(1, ridge=1e-3, max_iter=2).fit(x, y)
    big = MixtureOfExperts(1, ridge=1e5, max_iter=2).fit(x, y)
    assert np.linalg.norm(big.coef_) < 0.1 * np.linalg.norm(small.coef_)


def test_single_expert_is_weighted_ridge_closed_form():
    rng = np.random.default_rng(3)
    x = rng.normal(size=(200, 3))
    y = x @ rng.normal(size=(3, 2)) + 0.1 * rng.normal(size=(200, 2))
    lam = 5.0
    m = MixtureOfExperts(1, ridge=lam, max_iter=2).fit(x, y)
    xs = (x - x.mean(0)) / x.std(0)
    X1 = np.hstack([xs, np.ones((200, 1))])
    D = np.diag([lam, lam, lam, 0.0])
    W = np.linalg.solve(X1.T @ X1 + D, X1.T @ y).T
    np.testing.assert_allclose(m.coef_[0], W[:, :3], atol=1e-8)
    np.testing.assert_allclose(m.intercept_[0], W[:, 3], atol=1e-8)


def test_gaussian_logpdf_against_scipy():
    from scipy.stats import multivariate_normal
    rng = np.random.default_rng(0)
    a = rng.normal(size=(3, 3))
    cov = a @ a.T + np.eye(3)
    x = rng.normal(size=(10, 3))
    np.testing.assert_allclose(gaussian_logpdf(x, np.ones(3), cov),
                               multivariate_normal(np.ones(3), cov).logpdf(x))


def test_samples_follow_the_chosen_experts():
    x, y = piecewise()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        m = MixtureOfExperts(3, ridge=1e-3, max_iter=100).fit(x, y)
    q = np.array([[-2.0, 0.5], [2.0, -1.0]])
    s, k = m.sample(q, 4000, np.random.default_rng(0))
    assert s.shape == (2, 4000, 1) and k.shape == (2, 4000)
    np.testing.assert_allclose(s.mean(axis=1), m.predict(q), atol=0.05)


def test_state_round_trip():
    x, y = piecewise(500)
    with pytest.warns(ConvergenceWarning):     # 5 iterations: a state mid-EM, on purpose
        m = MixtureOfExperts(2, ridge=0.1, max_iter=5).fit(x, y)
    params, arrays = m.get_state()
    back = MixtureOfExperts.from_state(params, arrays)
    np.testing.assert_array_equal(back.predict(x), m.predict(x))


def test_too_few_samples_is_an_error():
    with pytest.raises(ValueError, match="cannot train"):
        MixtureOfExperts(5).fit(np.zeros((3, 2)), np.zeros((3, 1)))
