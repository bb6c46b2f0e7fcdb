"""The fixed-interval (Rauch–Tung–Striebel) smoother over a filter's record: the estimate of each
sample from the whole record, with its covariance (Rauch, Tung & Striebel 1965; Särkkä,
*Bayesian Filtering and Smoothing*, 2013, Thm 8.2, for the extended form).

Numerics only: the filter's posteriors, its one-step predictions and their transition matrices
come in as arrays (from the generated force observer, or any EKF).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg


def rts(x_post, P_post, x_prior, P_prior, Phi):
    """Smoothed means and covariances, samples along the first axis.

    Parameters
    ----------
    x_post, P_post : (N, m), (N, m, m)
        The filter's estimate after each sample's update.
    x_prior, P_prior : (N, m), (N, m, m)
        Row k: its prediction of sample k + 1 (the last row is not used).
    Phi : (N, m, m)
        Row k: the transition matrix of that prediction.

    Returns
    -------
    x_s, P_s : (N, m), (N, m, m)
        With the gain C_k = P⁺_k Φ_kᵀ (P⁻_{k+1})⁻¹,
        x^s_k = x⁺_k + C_k (x^s_{k+1} − x⁻_{k+1}) and
        P^s_k = P⁺_k + C_k (P^s_{k+1} − P⁻_{k+1}) C_kᵀ, from x^s_{N−1} = x⁺_{N−1}.
    """
    x_post, P_post = np.asarray(x_post, float), np.asarray(P_post, float)
    x_s, P_s = x_post.copy(), P_post.copy()
    for k in range(len(x_post) - 2, -1, -1):
        factor = scipy.linalg.cho_factor(P_prior[k])
        C = scipy.linalg.cho_solve(factor, Phi[k] @ P_post[k]).T       # P⁺Φᵀ(P⁻)⁻¹
        x_s[k], P_s[k] = rts_step(x_post[k], P_post[k], x_prior[k], P_prior[k], C, x_s[k + 1],
                                  P_s[k + 1])
    return x_s, P_s


def rts_step(x_post, P_post, x_prior, P_prior, C, x_next, P_next):
    """One step back of the RTS recursion: sample k's smoothed mean and covariance from
    k + 1's (``x_next``, ``P_next``), with the gain C = P⁺_k Φ_kᵀ (P⁻_{k+1})⁻¹ (symmetrised)."""
    x = x_post + C @ (x_next - x_prior)
    P = P_post + C @ (P_next - P_prior) @ C.T
    return x, (P + P.T) / 2


def fixed_lag(x_post, P_post, x_prior, P_prior, Phi, lag: int):
    """The fixed-lag smoother: the estimate of each sample k from the samples up to k + ``lag``
    (to the record's end where it comes first), with its covariance. The same arrays as
    :func:`rts`; ``lag`` 0 gives the filter's estimate back, and ``lag`` ≥ N − 1 the full
    smoother.

    Each sample's estimate is the RTS recursion run back from x⁺_{k+lag}: the gains C_k are
    the fixed-interval smoother's, once for the whole record (the estimate of k from the data
    up to j is the RTS smoother of the record cut at j, whose gains below j do not depend on
    j), and the ``lag`` backward steps run for every sample at once.
    """
    if lag < 0:
        raise ValueError(f"lag must be ≥ 0 samples, not {lag}")
    x_post, P_post = np.asarray(x_post, float), np.asarray(P_post, float)
    N = len(x_post)
    if lag == 0 or N < 2:
        return x_post.copy(), P_post.copy()
    k = np.arange(N)
    end = np.minimum(k + lag, N - 1)                  # the last sample each estimate sees
    # C_k = P⁺_k Φ_kᵀ (P⁻_{k+1})⁻¹ for k < N − 1 (P⁻ symmetric: solve and transpose)
    C = np.linalg.solve(P_prior[:-1], Phi[:-1] @ P_post[:-1]).transpose(0, 2, 1)
    x_s, P_s = x_post[end].copy(), P_post[end].copy()
    for i in range(min(lag, N - 1) - 1, -1, -1):      # step back to k + i, for every k at once
        active = np.flatnonzero(k + i < end)
        j = active + i
        x_s[active] = x_post[j] + np.einsum("kab,kb->ka", C[j], x_s[active] - x_prior[j])
        P = P_post[j] + C[j] @ (P_s[active] - P_prior[j]) @ C[j].transpose(0, 2, 1)
        P_s[active] = (P + P.transpose(0, 2, 1)) / 2
    return x_s, P_s
