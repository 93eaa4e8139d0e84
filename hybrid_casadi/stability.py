"""Second-order test of a constrained equilibrium: is it a strict local minimum?

An equilibrium x* of min U s.t. c(x) = 0 is a strict local minimum when the Hessian
of the Lagrangian is positive definite on the tangent space {dx : J dx = 0} of the
equality and active inequality constraints (Nocedal & Wright, Thm 12.6).
The tangent basis is built by eliminating the dependent variables of a square block
first (the tube's collocated states, given its strains), then taking the null space
of the remaining (few) constraint rows.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla


def tangent_basis(J: np.ndarray, dep_cols: np.ndarray, dep_rows: np.ndarray) -> np.ndarray:
    """Basis Z of {dx : J dx = 0}; rows `dep_rows` are solved for the columns `dep_cols`."""
    n = J.shape[1]
    dep_cols = np.asarray(dep_cols, dtype=int)
    dep_rows = np.asarray(dep_rows, dtype=int)
    ind_cols = np.setdiff1d(np.arange(n), dep_cols)
    if dep_cols.size:
        A = J[np.ix_(dep_rows, dep_cols)]
        B = J[np.ix_(dep_rows, ind_cols)]
        Z0 = np.zeros((n, ind_cols.size))
        Z0[dep_cols] = -sla.lu_solve(sla.lu_factor(A), B)
        Z0[ind_cols] = np.eye(ind_cols.size)
    else:
        Z0 = np.eye(n)
    rest = np.setdiff1d(np.arange(J.shape[0]), dep_rows)
    if rest.size:
        M = J[rest] @ Z0
        N = sla.null_space(M, rcond=1e-10)
        Z0 = Z0 @ N
    return Z0


def reduced_hessian_min_eig(H, J, dep_cols, dep_rows) -> float:
    """Smallest eigenvalue of Z^T H Z (Z orthonormalised), relative to the largest |eigenvalue|."""
    Z = tangent_basis(np.asarray(J), dep_cols, dep_rows)
    if Z.shape[1] == 0:
        return 1.0
    Z, _ = np.linalg.qr(Z)
    Hr = Z.T @ np.asarray(H) @ Z
    w = np.linalg.eigvalsh(0.5 * (Hr + Hr.T))
    return float(w[0] / max(np.abs(w).max(), 1e-300))
