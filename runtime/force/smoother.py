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
        x_s[k] = x_post[k] + C @ (x_s[k + 1] - x_prior[k])
        P = P_post[k] + C @ (P_s[k + 1] - P_prior[k]) @ C.T
        P_s[k] = (P + P.T) / 2
    return x_s, P_s
