"""Second-order test of a constrained equilibrium: is it a strict local minimum?

An equilibrium x* of min U s.t. c(x) = 0 is a strict local minimum when the Hessian
of the Lagrangian is positive definite on the tangent space {dx : J dx = 0} of the
equality and active inequality constraints (Nocedal & Wright 2006, Thm 12.6).
The tangent basis is built by eliminating the dependent variables of a square block
first (the tube's collocated states given its strains, a sparse LU), then taking the
null space of the remaining few constraint rows (dense SVD).
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from threadpoolctl import threadpool_limits


def to_scipy(m) -> sp.csc_matrix:
    """A CasADi DM (sparse) as a scipy CSC matrix."""
    m = ca.DM(m)
    colind, row = m.sparsity().get_ccs()
    return sp.csc_matrix((np.asarray(m.nonzeros()), row, colind), shape=m.shape)


def tangent_basis(J, dep_cols, dep_rows) -> np.ndarray:
    """Basis Z of {dx : J dx = 0}; rows `dep_rows` are solved for the columns `dep_cols`."""
    J = sp.csr_matrix(J)
    n = J.shape[1]
    dep_cols = np.asarray(dep_cols, dtype=int)
    dep_rows = np.asarray(dep_rows, dtype=int)
    ind_cols = np.setdiff1d(np.arange(n), dep_cols)
    if dep_cols.size:
        Jd = J[dep_rows]
        A = Jd[:, dep_cols].tocsc()
        B = Jd[:, ind_cols].toarray()
        Z0 = np.zeros((n, ind_cols.size))
        Z0[dep_cols] = -spla.splu(A).solve(B)
        Z0[ind_cols] = np.eye(ind_cols.size)
    else:
        Z0 = np.eye(n)
    rest = np.setdiff1d(np.arange(J.shape[0]), dep_rows)
    if rest.size:
        M = J[rest] @ Z0
        N = sla.null_space(np.asarray(M), rcond=1e-10)
        Z0 = Z0 @ N
    return Z0


def reduced_hessian_min_eig(H, J, dep_cols, dep_rows) -> float:
    """Smallest eigenvalue of the Hessian restricted to the tangent space, relative to the
    largest |eigenvalue| (generalised problem Z^T H Z x = lambda Z^T Z x)."""
    with threadpool_limits(limits=1):
        return _reduced_hessian_min_eig(H, J, dep_cols, dep_rows)


def _reduced_hessian_min_eig(H, J, dep_cols, dep_rows) -> float:
    Z = tangent_basis(J, dep_cols, dep_rows)
    if Z.shape[1] == 0:
        return 1.0
    Hs = sp.csr_matrix(H)
    Hr = Z.T @ (Hs @ Z)
    Gr = Z.T @ Z
    Hr = 0.5 * (Hr + Hr.T)
    w = sla.eigh(Hr, Gr, eigvals_only=True)
    return float(w[0] / max(np.abs(w).max(), 1e-300))
