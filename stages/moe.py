"""Mixture of Experts with Gaussian gates, learned by EM (paper §5, eq. 1).

    p(Y | X) = sum_k p_g(k | X) p_e,k(Y | X)                                  (1)

Experts are linear regressors with an offset, ``Y = A_k X + C_k``, with full output
covariance Lambda_k; gates are Gaussians on the (standardised) input,
``p_g(k | X) = pi_k N(X; mu_k, Sigma_k) / sum_j pi_j N(X; mu_j, Sigma_j)``.

EM maximises the penalised joint log-likelihood

    L = sum_n log sum_k pi_k N(x_n; mu_k, Sigma_k) N(y_n; A_k x_n + C_k, Lambda_k)
        - sum_k [ lambda/2 tr(A_k^T Lambda_k^-1 A_k)
                  + r_y/2 tr(Lambda_k^-1) + r_x/2 tr(Sigma_k^-1) ],

the ridge term being the damping R(A) = lambda ||A||^2 of §5 (a prior on A scaled by
the expert's own noise, so that the weighted ridge solution is exact) and the r terms
keeping the covariances positive definite. Each M-step maximises L over one block
of parameters with the others fixed, so L never decreases.

The interface follows scikit-learn's estimators: ``__init__`` stores parameters,
``fit`` returns self, fitted state ends in ``_``, non-convergence is a warning.
"""
from __future__ import annotations

import warnings

import numpy as np
from scipy.linalg import cho_factor, cho_solve, solve_triangular
from scipy.special import logsumexp

LOG_2PI = np.log(2 * np.pi)


class ConvergenceWarning(UserWarning):
    """EM stopped at ``max_iter`` before the objective settled."""


def gaussian_logpdf(x: np.ndarray, mean: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """log N(x; mean, cov) for rows x (N, D) and one mean (D,) or per-row means (N, D)."""
    L = np.linalg.cholesky(cov)
    diff = (x - mean).T
    m = solve_triangular(L, diff, lower=True, check_finite=False)
    logdet = 2 * np.sum(np.log(np.diag(L)))
    return -0.5 * (x.shape[1] * LOG_2PI + logdet + np.sum(m * m, axis=0))


class MixtureOfExperts:
    """A mixture of linear experts with Gaussian gates (paper §5).

    Parameters
    ----------
    n_experts : int
        Number of experts M.
    ridge : float
        Damping lambda of the regression matrices (on standardised inputs).
    max_iter : int
        Maximum EM iterations.
    tol : float
        Stop when the per-sample objective rises by less than this.
    reg_input : float
        r_x, added to the gate covariances (standardised input units).
    reg_output : float
        r_y, added to the expert covariances (output units squared).
    random_state : int
        Seed of the K-means initialisation.

    Attributes
    ----------
    x_mean_, x_scale_ : ndarray of shape (Dx,)
        Input standardisation (§5, footnote 1: inputs divided by their std).
    weights_ : ndarray of shape (M,)
        Mixing proportions pi_k.
    gate_means_ : ndarray of shape (M, Dx)
    gate_covariances_ : ndarray of shape (M, Dx, Dx)
    coef_ : ndarray of shape (M, Dy, Dx)
        A_k, acting on standardised inputs.
    intercept_ : ndarray of shape (M, Dy)
        C_k.
    expert_covariances_ : ndarray of shape (M, Dy, Dy)
        Lambda_k.
    objective_ : list of float
        Penalised log-likelihood per sample after each EM iteration.
    n_iter_ : int
    converged_ : bool
    """

    def __init__(self, n_experts: int = 10, ridge: float = 1.0, max_iter: int = 100,
                 tol: float = 1e-5, reg_input: float = 1e-3, reg_output: float = 1e-6,
                 random_state: int = 0):
        self.n_experts = n_experts
        self.ridge = ridge
        self.max_iter = max_iter
        self.tol = tol
        self.reg_input = reg_input
        self.reg_output = reg_output
        self.random_state = random_state

    # ---------------------------------------------------------------- fitting
    def fit(self, X: np.ndarray, Y: np.ndarray) -> "MixtureOfExperts":
        """Learn the experts and gates from pairs (X, Y).

        Parameters
        ----------
        X : ndarray of shape (N, Dx)
        Y : ndarray of shape (N, Dy)
        """
        X = np.asarray(X, dtype=float)
        Y = np.asarray(Y, dtype=float)
        if X.ndim != 2 or Y.ndim != 2 or len(X) != len(Y):
            raise ValueError("X and Y must be 2D arrays with the same number of rows")
        if len(X) < self.n_experts:
            raise ValueError(f"{len(X)} samples cannot train {self.n_experts} experts")
        self.x_mean_ = X.mean(axis=0)
        self.x_scale_ = X.std(axis=0)
        self.x_scale_[self.x_scale_ < 1e-12] = 1.0
        Xs = self._standardise(X)
        z = self._kmeans_ownership(Y)
        self.objective_ = []
        self.converged_ = False
        for it in range(self.max_iter):
            self._m_step(Xs, Y, z)
            log_joint = self._log_joint(Xs, Y)                   # (N, M)
            obj = (logsumexp(log_joint, axis=1).sum() - self._penalty()) / len(X)
            self.objective_.append(float(obj))
            # z_k^n = p_e,k p_g,k / sum_j p_e,j p_g,j                (E-step, §5)
            z = np.exp(log_joint - logsumexp(log_joint, axis=1, keepdims=True))
            self.n_iter_ = it + 1
            if it > 0 and abs(self.objective_[-1] - self.objective_[-2]) < self.tol:
                self.converged_ = True
                break
        if not self.converged_:
            warnings.warn(f"EM did not converge in {self.max_iter} iterations "
                          f"(last change {self.objective_[-1] - self.objective_[-2]:.2e})",
                          ConvergenceWarning, stacklevel=2)
        return self

    def _standardise(self, X: np.ndarray) -> np.ndarray:
        return (np.asarray(X, dtype=float) - self.x_mean_) / self.x_scale_

    def _kmeans_ownership(self, Y: np.ndarray) -> np.ndarray:
        """Hard ownerships from K-means on the outputs (the paper's initialisation)."""
        from sklearn.cluster import KMeans
        labels = KMeans(n_clusters=self.n_experts, n_init=3,
                        random_state=self.random_state).fit_predict(Y)
        z = np.zeros((len(Y), self.n_experts))
        z[np.arange(len(Y)), labels] = 1.0
        return z

    def _m_step(self, Xs: np.ndarray, Y: np.ndarray, z: np.ndarray) -> None:
        N, dx = Xs.shape
        dy = Y.shape[1]
        M = self.n_experts
        Nk = np.maximum(z.sum(axis=0), 1e-10)
        X1 = np.hstack([Xs, np.ones((N, 1))])
        D = np.full(dx + 1, self.ridge)
        D[-1] = 0.0                                        # the offset C_k is not damped
        self.weights_ = Nk / N                             # pi_k
        self.gate_means_ = np.empty((M, dx))
        self.gate_covariances_ = np.empty((M, dx, dx))
        self.coef_ = np.empty((M, dy, dx))
        self.intercept_ = np.empty((M, dy))
        self.expert_covariances_ = np.empty((M, dy, dy))
        for k in range(M):
            w = z[:, k]
            # mu_k = sum_n z_k^n X^n / sum_n z_k^n                      (gates, §5)
            mu = w @ Xs / Nk[k]
            d = Xs - mu
            # Sigma_k = sum_n z_k^n (X^n - mu_k)(X^n - mu_k)^T / sum_n z_k^n
            S = (d * w[:, None]).T @ d
            self.gate_means_[k] = mu
            self.gate_covariances_[k] = (S + self.reg_input * np.eye(dx)) / Nk[k]
            # weighted ridge: [A_k C_k] = Y^T Z X1 (X1^T Z X1 + lambda D)^-1   (experts)
            Xw = X1 * w[:, None]
            G = Xw.T @ X1 + np.diag(D)
            G[np.diag_indices_from(G)] += 1e-10
            W = cho_solve(cho_factor(G), Xw.T @ Y).T               # (dy, dx + 1)
            A, C = W[:, :dx], W[:, dx]
            r = Y - X1 @ W.T
            # Lambda_k = (sum_n z r r^T + lambda A A^T + r_y I) / sum_n z
            L = (r * w[:, None]).T @ r + self.ridge * A @ A.T + self.reg_output * np.eye(dy)
            self.coef_[k], self.intercept_[k] = A, C
            self.expert_covariances_[k] = L / Nk[k]

    def _penalty(self) -> float:
        total = 0.0
        for k in range(self.n_experts):
            Li = np.linalg.inv(self.expert_covariances_[k])
            A = self.coef_[k]
            total += 0.5 * self.ridge * np.sum(A * (Li @ A))
            total += 0.5 * self.reg_output * np.trace(Li)
            total += 0.5 * self.reg_input * np.trace(np.linalg.inv(self.gate_covariances_[k]))
        return total

    # ------------------------------------------------------------- densities
    def _log_gate_joint(self, Xs: np.ndarray) -> np.ndarray:
        """log pi_k N(x; mu_k, Sigma_k), shape (N, M)."""
        return np.stack([np.log(max(self.weights_[k], 1e-300)) +
                         gaussian_logpdf(Xs, self.gate_means_[k], self.gate_covariances_[k])
                         for k in range(self.n_experts)], axis=1)

    def _expert_means_std(self, Xs: np.ndarray) -> np.ndarray:
        return np.einsum("kdx,nx->nkd", self.coef_, Xs) + self.intercept_[None]

    def _log_joint(self, Xs: np.ndarray, Y: np.ndarray) -> np.ndarray:
        means = self._expert_means_std(Xs)
        log_e = np.stack([gaussian_logpdf(Y, means[:, k], self.expert_covariances_[k])
                          for k in range(self.n_experts)], axis=1)
        return self._log_gate_joint(Xs) + log_e

    def gate_posteriors(self, X: np.ndarray) -> np.ndarray:
        """p_g(k | X), shape (N, M); rows sum to one."""
        lg = self._log_gate_joint(self._standardise(X))
        return np.exp(lg - logsumexp(lg, axis=1, keepdims=True))

    def expert_means(self, X: np.ndarray) -> np.ndarray:
        """A_k X + C_k for every expert, shape (N, M, Dy)."""
        return self._expert_means_std(self._standardise(X))

    def predict(self, X: np.ndarray) -> np.ndarray:
        """The expectation E[Y | X] = sum_k p_g(k|X) (A_k X + C_k), shape (N, Dy)."""
        return np.einsum("nk,nkd->nd", self.gate_posteriors(X), self.expert_means(X))

    def log_likelihood(self, X: np.ndarray, Y: np.ndarray) -> np.ndarray:
        """log p(Y | X) per row, shape (N,)."""
        Xs = self._standardise(X)
        lj = self._log_joint(Xs, np.asarray(Y, float))
        return logsumexp(lj, axis=1) - logsumexp(self._log_gate_joint(Xs), axis=1)

    def sample(self, X: np.ndarray, n_samples: int,
               rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Draw Y ~ p(Y | X): an expert from the gates, then its Gaussian.

        Returns
        -------
        samples : ndarray of shape (N, n_samples, Dy)
        experts : ndarray of shape (N, n_samples), the chosen expert of each sample
        """
        g = self.gate_posteriors(X)
        means = self.expert_means(X)
        N, M, dy = means.shape
        cdf = np.cumsum(g, axis=1)
        u = rng.random((N, n_samples))
        k = np.minimum((u[:, :, None] > cdf[:, None, :]).sum(axis=2), M - 1)
        chol = np.linalg.cholesky(self.expert_covariances_)          # (M, dy, dy)
        eps = rng.standard_normal((N, n_samples, dy))
        noise = np.einsum("nsij,nsj->nsi", chol[k], eps)
        return means[np.arange(N)[:, None], k] + noise, k

    # --------------------------------------------------------------- storage
    FITTED = ("x_mean_", "x_scale_", "weights_", "gate_means_", "gate_covariances_",
              "coef_", "intercept_", "expert_covariances_")
    PARAMS = ("n_experts", "ridge", "max_iter", "tol", "reg_input", "reg_output",
              "random_state")

    def get_state(self) -> tuple[dict, dict]:
        """(parameters, fitted arrays) for saving; see :meth:`from_state`."""
        params = {p: getattr(self, p) for p in self.PARAMS}
        params.update(n_iter_=self.n_iter_, converged_=self.converged_)
        arrays = {a: getattr(self, a) for a in self.FITTED}
        arrays["objective_"] = np.asarray(self.objective_)
        return params, arrays

    @classmethod
    def from_state(cls, params: dict, arrays: dict) -> "MixtureOfExperts":
        """Rebuild a fitted model from :meth:`get_state` output."""
        model = cls(**{p: params[p] for p in cls.PARAMS})
        for a in cls.FITTED:
            setattr(model, a, np.asarray(arrays[a]))
        model.objective_ = list(np.asarray(arrays.get("objective_", [])))
        model.n_iter_ = int(params.get("n_iter_", 0))
        model.converged_ = bool(params.get("converged_", True))
        return model
