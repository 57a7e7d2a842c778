"""The one non-parametric belief propagation engine: PAMPAS (Isard 2003), as used
by the paper for the 2D loose-limbed body (§4.3) and for tracking in 3D (§6).

Beliefs are weighted particle sets. The message from node i to node j is a kernel
density: every particle X_i^n of i's belief, re-weighted to leave out what j told
i, is pushed through the conditional psi_ij(X_j | X_i), itself a mixture (for the
body, a mixture of Gaussians over relative part states), so that

    m_ij(X_j) = sum_n w_n^(i\\j) psi_ij(X_j | X_i^n),
    w_n^(i\\j) ∝ w_n^i / m_ji(X_i^n).

The belief of node i, b_i(X_i) ∝ phi_i(X_i) prod_k m_ki(X_i), is sampled by
stratified importance sampling: equal shares of candidates come from the node's
proposal distribution and from each incoming message, and each candidate is
weighted by b_i / q with q the equal mixture of those sources.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Protocol, Sequence

import numpy as np


def logsumexp(a: np.ndarray, axis=None, keepdims: bool = False) -> np.ndarray:
    """log sum exp along ``axis`` (a lean version of scipy's, -inf safe)."""
    a = np.asarray(a, dtype=float)
    top = np.max(a, axis=axis, keepdims=True)
    top = np.where(np.isfinite(top), top, 0.0)
    out = np.log(np.sum(np.exp(a - top), axis=axis, keepdims=True)) + top
    return out if keepdims else np.squeeze(out, axis=axis) if axis is not None else out.item()


def viterbi(log_unary: np.ndarray, log_pairwise: np.ndarray) -> np.ndarray:
    """Exact max-product on a chain of discrete nodes: the path (T,) maximising

        sum_t log_unary[t, x_t] + sum_t log_pairwise[t, x_t, x_t+1]

    Parameters
    ----------
    log_unary : ndarray of shape (T, K)
    log_pairwise : ndarray of shape (T - 1, K, K), [t, from, to]
    """
    T, K = log_unary.shape
    acc = log_unary[0].astype(float).copy()
    back = np.zeros((T, K), int)
    for t in range(1, T):
        cand = acc[:, None] + log_pairwise[t - 1]
        back[t] = np.argmax(cand, axis=0)
        acc = cand[back[t], np.arange(K)] + log_unary[t]
    path = np.zeros(T, int)
    path[-1] = int(np.argmax(acc))
    for t in range(T - 1, 0, -1):
        path[t - 1] = back[t, path[t]]
    return path


def inverse_cdf(cdf: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Categorical draws by inverse CDF: for each u (...,) in [0, cdf[..., -1]) the
    first index k with u < cdf[..., k] (cdf (..., K), broadcast against u[..., None]),
    clipped to K - 1."""
    return np.minimum((u[..., None] > cdf).sum(axis=-1), cdf.shape[-1] - 1)


def _tree_order(edges: Sequence[tuple[int, int]], n_nodes: int) -> tuple[list, dict]:
    """The nodes depth-first from the root (parents before children) and each node's
    parent; refuses edges that do not form one tree over all nodes."""
    parent = {c: p for p, c in edges}
    children = {i: [c for p, c in edges if p == i] for i in range(n_nodes)}
    roots = [i for i in range(n_nodes) if i not in parent]
    order, stack = [], roots[:1]
    while stack:
        i = stack.pop()
        order.append(i)
        stack.extend(children[i])
    if len(roots) != 1 or len(order) != n_nodes or len(parent) != len(edges):
        raise ValueError("edges must form one tree over all nodes")
    return order, parent


def tree_max_product(edges: Sequence[tuple[int, int]], log_unary: Sequence[np.ndarray],
                     log_pairwise: Callable[[int, int], np.ndarray]) -> tuple[np.ndarray, float]:
    """Exact max-product on a tree of discrete nodes (Viterbi on a tree): the
    assignment x maximising

        sum_i log_unary[i][x_i] + sum_(p, c) log_pairwise(p, c)[x_p, x_c]

    Messages go from the leaves to the root, mu_c(x_p) = max_x_c [log psi_pc(x_p, x_c)
    + log phi_c(x_c) + sum_(children k of c) mu_k(x_c)]; the maximisers are then read
    back from the root down.

    Parameters
    ----------
    edges : (parent, child) pairs of a tree over nodes 0..P-1, its root the one node
        that is nobody's child
    log_unary : P arrays, node i's of shape (n_i,)
    log_pairwise : f(parent, child) -> ndarray of shape (n_parent, n_child)

    Returns
    -------
    idx : ndarray of shape (P,), the chosen candidate per node;  score : float, its value
    """
    P = len(log_unary)
    order, parent = _tree_order(edges, P)
    root = order[0]
    total = [np.asarray(u, float).copy() for u in log_unary]   # phi_i + incoming mu
    best_child = {}
    for c in reversed(order[1:]):          # children before parents
        p = parent[c]
        cand = np.asarray(log_pairwise(p, c), float) + total[c][None]   # (n_p, n_c)
        best_child[c] = np.argmax(cand, axis=1)
        total[p] = total[p] + cand[np.arange(len(cand)), best_child[c]]
    idx = np.zeros(P, int)
    idx[root] = int(np.argmax(total[root]))
    for c in order[1:]:
        idx[c] = best_child[c][idx[parent[c]]]
    return idx, float(total[root][idx[root]])


class Conditional(Protocol):
    """A directed edge potential psi(X_to | X_from)."""

    def log_density(self, x_from: np.ndarray, x_to: np.ndarray) -> np.ndarray:
        """log psi(x_to[m] | x_from[n]) for all pairs, shape (n, m)."""

    def sample(self, x_from: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """One draw x_to ~ psi(. | x_from[k]) per row, shape (k, D)."""


@dataclass
class Particles:
    """A weighted particle set: ``x`` (n, D), normalised ``log_w`` (n,).

    ``incoming`` maps each neighbour k to log m_kj at these particles, the message
    values that were multiplied into this belief (divided out again when this node
    sends to k).
    """

    x: np.ndarray
    log_w: np.ndarray
    incoming: dict = field(default_factory=dict)
    log_belief: np.ndarray | None = None

    @property
    def weights(self) -> np.ndarray:
        return np.exp(self.log_w)

    def best(self) -> np.ndarray:
        """The most likely particle (D,): the highest belief density phi prod m (not
        the highest importance weight, which also divides by the proposal density)."""
        score = self.log_w if self.log_belief is None else self.log_belief
        return self.x[int(np.argmax(score))]


def normalise_log(log_w: np.ndarray) -> np.ndarray:
    return log_w - logsumexp(log_w)


@dataclass
class Proposal:
    """A node's bottom-up proposal distribution: a kernel density around ``states``
    with per-dimension bandwidth; ``log_w`` weights its components."""

    states: np.ndarray
    log_w: np.ndarray
    bandwidth: np.ndarray

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        k = rng.choice(len(self.states), size=n, p=np.exp(normalise_log(self.log_w)))
        return self.states[k] + rng.standard_normal((n, self.states.shape[1])) * self.bandwidth

    def log_density(self, x: np.ndarray) -> np.ndarray:
        """log q(x) at points x (m, D), shape (m,). The squared scaled distances as
        |x'|^2 + |s'|^2 - 2 x'.s' (x' = x / h, s' = states / h): one matrix product
        instead of an (m, S, D) difference tensor."""
        xs, ss = x / self.bandwidth, self.states / self.bandwidth
        d2 = np.einsum("md,md->m", xs, xs)[:, None] + np.einsum("sd,sd->s", ss, ss)[None] \
            - 2.0 * (xs @ ss.T)
        log_k = -0.5 * np.maximum(d2, 0.0) - np.sum(np.log(self.bandwidth)) \
            - 0.5 * x.shape[1] * np.log(2 * np.pi)
        return logsumexp(log_k + normalise_log(self.log_w)[None], axis=1)


@dataclass
class Graph:
    """Nodes 0..P-1 and directed conditionals: ``edges[(i, j)]`` is psi(X_j | X_i).

    Every undirected edge appears in both directions.
    """

    n_nodes: int
    edges: dict

    def neighbours(self, j: int) -> list[int]:
        return sorted(i for (i, k) in self.edges if k == j)


@dataclass
class PampasResult:
    beliefs: list
    iterations: int
    log_evidence: np.ndarray = field(default=None)


def message_log_density(graph: Graph, beliefs: list, i: int, j: int, x: np.ndarray,
                        back: np.ndarray | None) -> np.ndarray:
    """log m_ij(x) at points x (m, D) of node j, from the belief of node i.

    ``back`` is log m_ji at i's particles (to divide out), or None.
    """
    b = beliefs[i]
    log_w = b.log_w if back is None else normalise_log(b.log_w - back)
    lp = graph.edges[(i, j)].log_density(b.x, x)                     # (n, m)
    return logsumexp(lp + log_w[:, None], axis=0)


def sample_message(graph: Graph, beliefs: list, i: int, j: int, back: np.ndarray | None,
                   n: int, rng: np.random.Generator) -> np.ndarray:
    """n draws from the kernel density m_ij."""
    b = beliefs[i]
    log_w = b.log_w if back is None else normalise_log(b.log_w - back)
    k = rng.choice(len(b.x), size=n, p=np.exp(log_w))
    return graph.edges[(i, j)].sample(b.x[k], rng)


def pampas(graph: Graph, proposals: Sequence[Proposal],
           log_likelihood: Callable[[int, np.ndarray, list], np.ndarray],
           n_particles: int = 100, n_iter: int = 5,
           rng: np.random.Generator | None = None,
           schedule: Sequence[int] | None = None) -> PampasResult:
    """Particle message passing on a (loopy) graph.

    Parameters
    ----------
    graph : the nodes and directed conditionals
    proposals : one :class:`Proposal` per node
    log_likelihood : f(node, X (n, D), beliefs) -> log phi(I | X) (n,); it may read
        the current beliefs of other nodes (occlusion reasoning)
    n_particles : particles per belief
    n_iter : message-passing iterations (all nodes updated once per iteration)
    schedule : the order in which the nodes are updated within an iteration (each
        update uses the newest beliefs of its neighbours); default 0..P-1

    Returns
    -------
    PampasResult with the final beliefs (list of :class:`Particles`).
    """
    rng = rng or np.random.default_rng(0)
    P = graph.n_nodes
    schedule = list(range(P)) if schedule is None else list(schedule)
    # iteration 0: beliefs are the likelihood-weighted proposals
    beliefs = []
    for j in range(P):
        x = proposals[j].sample(n_particles, rng)
        lw = log_likelihood(j, x, None) - proposals[j].log_density(x)
        beliefs.append(Particles(x, normalise_log(lw)))
    for _ in range(n_iter):
        for j in schedule:
            nbrs = graph.neighbours(j)
            sources = 1 + len(nbrs)
            counts = np.full(sources, n_particles // sources)
            counts[: n_particles - counts.sum()] += 1
            cand = [proposals[j].sample(counts[0], rng)]
            # m_ij leaves out what j told i: divide b_i by the m_ji it was built with
            backs = {i: beliefs[i].incoming.get(j) for i in nbrs}
            for c, i in zip(counts[1:], nbrs):
                cand.append(sample_message(graph, beliefs, i, j, backs[i], c, rng))
            x = np.concatenate(cand)
            log_msgs = np.stack([message_log_density(graph, beliefs, i, j, x, backs[i])
                                 for i in nbrs]) if nbrs else np.zeros((0, len(x)))
            # q: equal mixture of the proposal and the incoming messages (stratified)
            log_q = logsumexp(np.vstack([proposals[j].log_density(x)[None], log_msgs]),
                              axis=0) - np.log(sources)
            log_target = log_likelihood(j, x, beliefs) + log_msgs.sum(axis=0)
            # sequential (Gauss-Seidel) schedule: later nodes see this belief at once
            beliefs[j] = Particles(x, normalise_log(log_target - log_q),
                                   {i: log_msgs[k] for k, i in enumerate(nbrs)}, log_target)
    return PampasResult(beliefs=beliefs, iterations=n_iter)


def tree_sample(edges: Sequence[tuple[int, int]], log_unary: Sequence[np.ndarray],
                log_pairwise: Callable[[int, int], np.ndarray], n: int,
                rng: np.random.Generator) -> np.ndarray:
    """Exact draws from a tree of discrete nodes, p(x) ∝ exp(sum_i log_unary[i][x_i]
    + sum_(p, c) log_pairwise(p, c)[x_p, x_c]).

    Sum-product from the leaves up, m_c(x_p) = log sum_x_c exp[log psi_pc(x_p, x_c)
    + log phi_c(x_c) + sum_(children k of c) m_k(x_c)], then ancestral sampling from the
    root down: x_root from its marginal, each child from p(x_c | x_p).

    Parameters
    ----------
    edges, log_unary, log_pairwise : as :func:`tree_max_product`
    n : number of draws

    Returns
    -------
    ndarray of shape (n, P): the candidate index of every node in every draw
    """
    P = len(log_unary)
    order, parent = _tree_order(edges, P)
    root = order[0]
    total = [np.asarray(u, float).copy() for u in log_unary]
    joint = {}
    for c in reversed(order[1:]):
        joint[c] = np.asarray(log_pairwise(parent[c], c), float) + total[c][None]
        total[parent[c]] = total[parent[c]] + logsumexp(joint[c], axis=1)

    def draw(log_p: np.ndarray) -> np.ndarray:
        """One index per row of log_p (m, K), by inverse CDF."""
        cdf = np.cumsum(np.exp(log_p - log_p.max(axis=1, keepdims=True)), axis=1)
        return inverse_cdf(cdf, rng.random(len(cdf)) * cdf[:, -1])

    idx = np.zeros((n, P), int)
    idx[:, root] = draw(np.repeat(total[root][None], n, 0))
    for c in order[1:]:
        idx[:, c] = draw(joint[c][idx[:, parent[c]]])
    return idx
