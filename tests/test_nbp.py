"""PAMPAS on a 3-node chain with Gaussian potentials against the exact marginals."""
import numpy as np
import pytest

from stages import nbp


class GaussianStep:
    """psi(x_to | x_from) = N(x_to; x_from + offset, sigma^2 I)."""

    def __init__(self, offset, sigma):
        self.offset, self.sigma = np.asarray(offset, float), sigma

    def log_density(self, x_from, x_to):
        d = x_to[None] - x_from[:, None] - self.offset
        return (-0.5 * np.sum(d * d, -1) / self.sigma ** 2
                - x_to.shape[1] * np.log(self.sigma * np.sqrt(2 * np.pi)))

    def sample(self, x_from, rng):
        return x_from + self.offset + self.sigma * rng.standard_normal(x_from.shape)


def exact_chain_marginals(y, tau, offsets, sigma):
    """Joint Gaussian of x_0..x_2 (scalar) with observations y_i ~ N(x_i, tau^2) and
    steps x_{i+1} - x_i ~ N(offset_i, sigma^2): the marginal means and variances."""
    n = len(y)
    J = np.diag(np.full(n, 1 / tau ** 2))
    h = np.asarray(y) / tau ** 2
    for i, o in enumerate(offsets):
        a = np.zeros(n)
        a[i], a[i + 1] = -1, 1
        J += np.outer(a, a) / sigma ** 2
        h += a * o / sigma ** 2
    C = np.linalg.inv(J)
    return C @ h, np.diag(C)


def test_chain_against_exact_marginals():
    y, tau, sigma = [0.0, 2.5, 3.0], 1.0, 0.7
    offsets = [1.0, 1.0]
    mean, var = exact_chain_marginals(y, tau, offsets, sigma)
    edges = {}
    for i, o in enumerate(offsets):
        edges[(i, i + 1)] = GaussianStep([o], sigma)
        edges[(i + 1, i)] = GaussianStep([-o], sigma)
    graph = nbp.Graph(3, edges)
    # broad proposals around each observation: the messages must do the work
    proposals = [nbp.Proposal(np.array([[yi]]), np.zeros(1), np.array([2.0])) for yi in y]
    loglik = lambda j, x, beliefs: -0.5 * (x[:, 0] - y[j]) ** 2 / tau ** 2
    means, variances = [], []
    for seed in range(6):
        res = nbp.pampas(graph, proposals, loglik, n_particles=400, n_iter=4,
                         rng=np.random.default_rng(seed))
        m = [np.sum(b.weights * b.x[:, 0]) for b in res.beliefs]
        v = [np.sum(b.weights * (b.x[:, 0] - mi) ** 2) for b, mi in zip(res.beliefs, m)]
        means.append(m)
        variances.append(v)
    np.testing.assert_allclose(np.mean(means, 0), mean, atol=0.08)
    np.testing.assert_allclose(np.mean(variances, 0), var, rtol=0.2)
    # without the edges, the middle node's mean would be its observation 2.5
    assert abs(mean[1] - 2.5) > 0.15


def test_kernel_proposal_density_integrates_to_one():
    p = nbp.Proposal(np.array([[0.0, 0.0], [3.0, 1.0]]), np.log([0.3, 0.7]),
                     np.array([0.5, 0.8]))
    g = np.linspace(-6, 9, 301)
    X, Yg = np.meshgrid(g, g)
    dens = np.exp(p.log_density(np.c_[X.ravel(), Yg.ravel()]))
    assert abs(dens.sum() * (g[1] - g[0]) ** 2 - 1) < 1e-3


def test_tree_max_product_is_the_brute_force_optimum():
    # a 5-node tree with a branching root (0 -> 1 -> 2, 0 -> 3, 3 -> 4), 2-4 states each
    import itertools
    rng = np.random.default_rng(3)
    edges = [(0, 1), (1, 2), (0, 3), (3, 4)]
    sizes = [3, 2, 4, 3, 2]
    unary = [rng.normal(0, 1, n) for n in sizes]
    pair = {e: rng.normal(0, 2, (sizes[e[0]], sizes[e[1]])) for e in edges}

    def total(x):
        return (sum(unary[i][x[i]] for i in range(5))
                + sum(pair[(p, c)][x[p], x[c]] for p, c in edges))

    best = max(itertools.product(*[range(n) for n in sizes]), key=total)
    idx, score = nbp.tree_max_product(edges, unary, lambda p, c: pair[(p, c)])
    assert tuple(idx) == best
    assert score == pytest.approx(total(best))


def test_tree_max_product_refuses_a_graph_that_is_not_one_tree():
    unary = [np.zeros(2)] * 3
    with pytest.raises(ValueError):
        nbp.tree_max_product([(0, 1)], unary, lambda p, c: np.zeros((2, 2)))
    with pytest.raises(ValueError):
        nbp.tree_max_product([(0, 1), (1, 0)], unary, lambda p, c: np.zeros((2, 2)))


def test_tree_sample_draws_the_exact_joint():
    # a 4-node tree (0 -> 1, 0 -> 2, 2 -> 3), 2-3 states each: the frequencies of 40000
    # draws against the enumerated joint distribution
    import itertools
    rng = np.random.default_rng(5)
    edges = [(0, 1), (0, 2), (2, 3)]
    sizes = [2, 3, 2, 3]
    unary = [rng.normal(0, 1, k) for k in sizes]
    pair = {e: rng.normal(0, 1, (sizes[e[0]], sizes[e[1]])) for e in edges}
    configs = list(itertools.product(*[range(k) for k in sizes]))
    logp = np.array([sum(unary[i][x[i]] for i in range(4)) +
                     sum(pair[(p, c)][x[p], x[c]] for p, c in edges) for x in configs])
    exact = np.exp(logp - logp.max())
    exact /= exact.sum()
    n = 40000
    idx = nbp.tree_sample(edges, unary, lambda p, c: pair[(p, c)], n, rng)
    code = {x: k for k, x in enumerate(configs)}
    freq = np.bincount([code[tuple(r)] for r in idx], minlength=len(configs)) / n
    np.testing.assert_allclose(freq, exact, atol=4 * np.sqrt(exact.max() / n))


def test_proposal_density_against_the_mixture_by_hand():
    # the kernel density q(x) = sum_s w_s N(x; states_s, diag(h^2)), summed term by term
    from scipy.stats import multivariate_normal
    rng = np.random.default_rng(4)
    states = rng.normal(0, 5.0, (7, 3))
    h = np.array([0.5, 1.0, 2.0])
    log_w = rng.normal(0, 1, 7)
    x = states[[0, 3, 6]] + rng.normal(0, 1, (3, 3))
    q = nbp.Proposal(states, log_w, h)
    w = np.exp(log_w) / np.exp(log_w).sum()
    by_hand = [np.log(sum(w[s] * multivariate_normal(states[s], np.diag(h ** 2)).pdf(p)
                          for s in range(7))) for p in x]
    np.testing.assert_allclose(q.log_density(x), by_hand, rtol=1e-10, atol=1e-10)
