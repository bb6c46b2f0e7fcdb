"""Factorisations and solves written out in SX: LDLᵀ for symmetric positive definite matrices
(M, the innovation covariance), LU without pivoting for matrices near one (M + hD + h²K),
and the Gaussian negative log-likelihood by LDLᵀ. No square roots, no pivoting: the
structure is known, and the expressions stay short."""

from __future__ import annotations

import casadi as ca


def spd_solve(A, B):
    """A⁻¹B for a symmetric positive definite A by an LDLᵀ factorisation written out in SX.

    n³/6 multiplications for the factor and n² per right-hand side; no pivoting (A ≻ 0), no
    square roots. Cheaper and shorter than CasADi's general symbolic QR behind ``ca.solve``.
    """
    L, D = ldl_factor(A)
    n = len(D)

    def back(y):                               # D Lᵀ x = y
        x = [None] * n
        for i in reversed(range(n)):
            x[i] = y[i] / D[i] - sum((L[k][i] * x[k] for k in range(i + 1, n)), ca.SX(0))
        return x

    return solve_columns(L, back, B)


def ldl_factor(A):
    """A = L D Lᵀ of a symmetric positive definite A in SX: L (unit lower, rows of lists) and
    D (a list); log det A = Σ log D_i."""
    n = A.shape[0]
    L = [[None] * n for _ in range(n)]
    D = [None] * n
    for j in range(n):
        D[j] = A[j, j] - sum((L[j][k] ** 2 * D[k] for k in range(j)), ca.SX(0))
        for i in range(j + 1, n):
            L[i][j] = (A[i, j] - sum((L[i][k] * L[j][k] * D[k] for k in range(j)),
                                     ca.SX(0))) / D[j]
    return L, D


def gaussian_nll(nu, S):
    """−log N(ν; 0, S) = ½ log det S + ½ νᵀS⁻¹ν + (n/2) log 2π, by S = L D Lᵀ."""
    L, D = ldl_factor(S)
    n = len(D)
    y = solve_columns(L, lambda y: y, nu)     # L y = ν: νᵀS⁻¹ν = Σ y_i²/D_i
    return sum((0.5 * ca.log(D[i]) + 0.5 * y[i] ** 2 / D[i] for i in range(n)),
               ca.SX(0)) + 0.5 * n * ca.log(2 * ca.pi)


def solve_columns(L, back, B):
    """Column by column: L y = b (L unit lower, rows of lists), then ``back(y)``."""
    n = len(L)
    columns = []
    for c in range(B.shape[1]):
        y = []
        for i in range(n):                     # L y = b
            y.append(B[i, c] - sum((L[i][k] * y[k] for k in range(i)), ca.SX(0)))
        columns.append(ca.vertcat(*back(y)))
    return ca.horzcat(*columns)


def lu_factor(A):
    """A = L U (L unit lower, U upper) written out in SX, no pivoting: for matrices near an
    SPD one (M + hD + h²K), whose leading minors are positive. Returns the rows of both."""
    n = A.shape[0]
    U = [[A[i, j] for j in range(n)] for i in range(n)]
    L = [[None] * n for _ in range(n)]
    for k in range(n):
        for i in range(k + 1, n):
            L[i][k] = U[i][k] / U[k][k]
            for j in range(k + 1, n):
                U[i][j] = U[i][j] - L[i][k] * U[k][j]
    return L, U


def lu_solve(factors, B):
    """A⁻¹B from :func:`lu_factor`'s ``(L, U)``, column by column."""
    L, U = factors
    n = len(U)

    def back(y):                               # U x = y
        x = [None] * n
        for i in reversed(range(n)):
            x[i] = (y[i] - sum((U[i][k] * x[k] for k in range(i + 1, n)), ca.SX(0))) / U[i][i]
        return x

    return solve_columns(L, back, B)
