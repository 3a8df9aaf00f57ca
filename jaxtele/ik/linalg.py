"""Small dense linear algebra for the IK kernels: damped pseudo-inverses and SPD solves.

Everything here is written for one matrix and batched with ``vmap``. The symmetric positive
definite solve is an unrolled Cholesky factorisation (the matrices are at most 6 x 6 in IK), which
XLA fuses into elementwise code — much faster under ``vmap`` on CPU than a batched LAPACK call, and
differentiable in forward and reverse mode.
"""

from __future__ import annotations

import jax.numpy as jnp

# Default constants of the σ_min damping rule (Maciejewski & Klein 1988 / Chiaverini 1997):
# no damping while the smallest singular value is above SIGMA_EPS; below it the damping grows
# smoothly to LAMBDA_MAX at an exact singularity.
SIGMA_EPS = 0.04
LAMBDA_MAX = 0.04


def spd_solve(A, b):
    """Solve ``A x = b`` for a symmetric positive definite ``A`` (m, m), ``b`` (m,) or (m, k).

    Unrolled Cholesky ``A = L Lᵀ`` with forward/back substitution; ``m`` is static (≤ ~8 is
    where unrolling pays). The pivots are floored at a tiny positive value so a (numerically)
    semi-definite ``A`` gives a large but finite answer instead of NaN.
    """
    m = A.shape[-1]
    tiny = jnp.asarray(jnp.finfo(A.dtype).tiny, A.dtype) * 1e6
    L = [[None] * m for _ in range(m)]
    for j in range(m):
        s = A[j, j]
        for k in range(j):
            s = s - L[j][k] * L[j][k]
        d = jnp.sqrt(jnp.maximum(s, tiny))
        L[j][j] = d
        for i in range(j + 1, m):
            s = A[i, j]
            for k in range(j):
                s = s - L[i][k] * L[j][k]
            L[i][j] = s / d
    vec = b.ndim == 1
    B = b[:, None] if vec else b
    y = []
    for i in range(m):
        s = B[i]
        for k in range(i):
            s = s - L[i][k] * y[k]
        y.append(s / L[i][i])
    x = [None] * m
    for i in reversed(range(m)):
        s = y[i]
        for k in range(i + 1, m):
            s = s - L[k][i] * x[k]
        x[i] = s / L[i][i]
    X = jnp.stack(x)
    return X[:, 0] if vec else X


def damped_pinv(A, damping=0.0):
    """Damped (Tikhonov) pseudo-inverse of ``A`` (m, n): ``Aᵀ (A Aᵀ + λ² I)⁻¹``, shape (n, m).

    .. math:: A^{+}_{\\lambda} = A^\\top (A A^\\top + \\lambda^2 I_m)^{-1}
              = (A^\\top A + \\lambda^2 I_n)^{-1} A^\\top

    (the smaller Gram matrix is inverted). In SVD terms every singular value σ becomes
    σ / (σ² + λ²): ``damping = 0`` gives the Moore-Penrose pseudo-inverse of a full-rank ``A``,
    ``damping > 0`` keeps the result bounded (norm ≤ 1 / (2λ)) at and near singularities.
    ``damping`` is λ (not λ²), a scalar, traced.

    With ``damping = 0`` the matrix must have full rank; use :func:`adaptive_pinv` when it may not.
    """
    m, n = A.shape
    lam2 = jnp.asarray(damping, A.dtype) ** 2
    if m <= n:
        G = A @ A.T + lam2 * jnp.eye(m, dtype=A.dtype)
        return spd_solve(G, A).T
    G = A.T @ A + lam2 * jnp.eye(n, dtype=A.dtype)
    return spd_solve(G, A.T)


def sigma_min(A):
    """Smallest singular value of ``A`` (m, n), from the eigenvalues of the smaller Gram matrix."""
    m, n = A.shape
    G = A @ A.T if m <= n else A.T @ A
    ev = jnp.linalg.eigvalsh(G)
    return jnp.sqrt(jnp.maximum(ev[0], 0.0))


def sigma_damping(s_min, eps=SIGMA_EPS, lambda_max=LAMBDA_MAX):
    """Damping λ from the smallest singular value (Maciejewski-Klein / Chiaverini rule).

    .. math:: \\lambda^2 = \\begin{cases} 0 & \\sigma_{min} \\ge \\varepsilon \\\\
              \\left(1 - (\\sigma_{min}/\\varepsilon)^2\\right) \\lambda_{max}^2 & \\text{otherwise}
              \\end{cases}

    Returns λ (). Zero away from singularities, so the result is then the exact pseudo-inverse.
    """
    r = jnp.clip(s_min / eps, 0.0, 1.0)
    return lambda_max * jnp.sqrt(1.0 - r * r)


def adaptive_pinv(A, eps=SIGMA_EPS, lambda_max=LAMBDA_MAX):
    """:func:`damped_pinv` with λ from :func:`sigma_damping` of ``A``'s smallest singular value.

    Exact Moore-Penrose pseudo-inverse while σ_min ≥ ``eps``; bounded (≤ 1/(2 λ_max) per
    direction) at singular configurations. Returns ``(A⁺ (n, m), λ ())``.
    """
    lam = sigma_damping(sigma_min(A), eps, lambda_max)
    return damped_pinv(A, lam), lam
