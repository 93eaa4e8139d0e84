"""Second-order test of a constrained equilibrium: is it a strict local minimum?

An equilibrium x* of min U s.t. c(x) = 0 is a strict local minimum when the Hessian
of the Lagrangian is positive definite on the tangent space {dx : J dx = 0} of the
equality and active inequality constraints (Nocedal & Wright 2006, Thm 12.6), i.e. when
the KKT matrix [[H, J^T], [J, 0]] has exactly as many positive eigenvalues as variables.

Three implementations:

* `StructuredTest` (the package's test, O(intervals)): the tube's collocation rows make
  its states a chain of interval maps of its strains, so the reduced Hessian in the
  strain coordinates is factorised by a backward Riccati recursion over the intervals
  (`riccati`: one 12 x 12 Cholesky per interval, Sylvester's law of inertia), and the few
  chain variables, chain rows and Hessian terms that couple intervals form a small dense
  border whose inertia completes the count (Haynsworth). Margin: the reduced Hessian must
  exceed ``SHIFT`` times its scale in the strain/chain coordinates.
* `sparse_min_eig`: the reported diagnostic (the smallest eigenvalue relative to the
  largest, Euclidean metric) by Lanczos on sparse LU factorisations.
* `reduced_hessian_min_eig`: the dense reference (an explicit tangent basis, a generalised
  symmetric eigenproblem), kept for the cases the structured test cannot decide and for
  small problems (the sequential model's chain block).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

if TYPE_CHECKING:
    import scipy.sparse as sp

_CONTROLLER = None


def _scipy():
    """scipy's linalg, sparse and sparse.linalg, imported on first use (a third of a forward
    process's start-up: the structured test and the chain's dense test need none of them)."""
    import scipy.linalg as sla
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    return sla, sp, spla


def single_thread():
    """A context in which BLAS/LAPACK run on one thread: the matrices here are small, and a
    multithreaded call on a shared machine costs milliseconds of thread start-up."""
    global _CONTROLLER
    if _CONTROLLER is None:
        from threadpoolctl import ThreadpoolController

        _CONTROLLER = ThreadpoolController()
    return _CONTROLLER.limit(limits=1)


def to_scipy(m) -> sp.csc_matrix:
    """A CasADi DM (sparse) as a scipy CSC matrix."""
    _, sp, _ = _scipy()
    m = ca.DM(m)
    colind, row = m.sparsity().get_ccs()
    return sp.csc_matrix((np.asarray(m.nonzeros()), row, colind), shape=m.shape)


def tangent_basis(J, dep_cols, dep_rows) -> np.ndarray:
    """Basis Z of {dx : J dx = 0}; rows `dep_rows` are solved for the columns `dep_cols`."""
    sla, sp, spla = _scipy()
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
    with single_thread():
        return _reduced_hessian_min_eig(H, J, dep_cols, dep_rows)


def _reduced_hessian_min_eig(H, J, dep_cols, dep_rows) -> float:
    sla, sp, _ = _scipy()
    Z = tangent_basis(J, dep_cols, dep_rows)
    if Z.shape[1] == 0:
        return 1.0
    Hs = sp.csr_matrix(H)
    Hr = Z.T @ (Hs @ Z)
    Gr = Z.T @ Z
    Hr = 0.5 * (Hr + Hr.T)
    w = sla.eigh(Hr, Gr, eigvals_only=True)
    return float(w[0] / max(np.abs(w).max(), 1e-300))


def dense_reduced_min_eig(H, J, rcond: float = 1e-10) -> float:
    """`reduced_hessian_min_eig` for small dense H and J (no dependent columns) in numpy alone:
    Z an orthonormal basis of {dx : J dx = 0} from the SVD of J (singular values below
    ``rcond`` times the largest count as zero, as `scipy.linalg.null_space`), then the
    eigenvalues of Z^T H Z (Z^T Z = I). The sequential model's chain block uses it."""
    H, J = np.asarray(H, float), np.asarray(J, float)
    n = H.shape[0]
    if J.shape[0]:
        _, sv, vh = np.linalg.svd(J, full_matrices=True)
        rank = int(np.sum(sv > rcond * sv.max())) if sv.size and sv.max() > 0 else 0
        Z = vh[rank:].T
    else:
        Z = np.eye(n)
    if Z.shape[1] == 0:
        return 1.0
    Hr = Z.T @ H @ Z
    w = np.linalg.eigvalsh(0.5 * (Hr + Hr.T))
    return float(w[0] / max(np.abs(w).max(), 1e-300))


# ---------------------------------------------------------------------------------------------
# Structured test: a Riccati recursion over the collocation intervals plus a small border
# ---------------------------------------------------------------------------------------------
STATE, STAGE, STRAIN = 7, 14, 12  # node state (p/L, q); two stage states; two stage strains
ROWS = 21  # collocation residuals of one interval: two stages, one continuity
SHIFT = 1e-9
"""Relative margin of the test: stable iff the reduced Hessian exceeds ``SHIFT`` times its
scale (the largest diagonal entry over the independent coordinates) in the coordinates of
the independent variables (the stage strains and the chain's variables)."""
MAX_BORDER = 600
"""Largest border (coupling coordinates, constraint rows, chain variables) solved densely;
beyond it the structured test gives up and the dense reference decides."""


class Undecided(Exception):
    """The structured test cannot decide (singular pivot, unexpected sparsity): use the dense one."""


class StageLayout:
    """Where the collocated tube's blocks sit in the NLP's variable and constraint vectors.

    Parameters
    ----------
    n : int
        Intervals.
    x_start, y_start, w_start : int
        Offsets of the blocks ``tube_X`` (7 n: node states 1..n), ``tube_Y`` (14 n: stage
        states) and ``tube_W`` (12 n: stage strains) in the variable vector (`tube.TubeCollocation`).
    nx : int
        Number of variables.
    row_start : int
        Offset of the tube's 21 n collocation rows in the constraint vector.
    """

    def __init__(self, n: int, x_start: int, y_start: int, w_start: int, nx: int, row_start: int = 0):
        self.n, self.nx = n, nx
        j = np.arange(n)[:, None]
        self.node = x_start + STATE * j + np.arange(STATE)  # (n, 7): node j + 1
        self.stage = np.concatenate([y_start + STAGE * j + np.arange(STAGE),
                                     w_start + STRAIN * j + np.arange(STRAIN)], axis=1)  # (n, 26)
        self.rows = row_start + ROWS * j + np.arange(ROWS)  # (n, 21)
        tube = np.zeros(nx, dtype=bool)
        tube[self.node.ravel()] = True
        tube[self.stage.ravel()] = True
        self.tube = tube
        self.others = np.flatnonzero(~tube)  # the chain's variables
        # group of each variable: stage blocks 0..n-1, node blocks n..2n-1 (node j+1 -> n + j)
        self.group = np.full(nx, -1)
        self.local = np.full(nx, -1)
        self.group[self.stage] = j
        self.local[self.stage] = np.arange(STAGE + STRAIN)
        self.group[self.node] = n + j
        self.local[self.node] = np.arange(STATE)
        # interval-local Jacobian columns: [x_j (7) | Y_j (14) | W_j (12) | x_{j+1} (7)]
        self._row_interval = None

    # -------------------------------------------------------------- scatter maps (per pattern)
    def hessian_map(self, rows: np.ndarray, cols: np.ndarray) -> dict:
        """Where each nonzero (rows[k], cols[k]) of a Hessian (upper triangle or full, each
        unordered pair once) goes: stage blocks, node blocks, or the coupling remainder."""
        n = self.n
        gr, gc = self.group[rows], self.group[cols]
        lr, lc = self.local[rows], self.local[cols]
        same = (gr == gc) & (gr >= 0)
        # node blocks of nodes coupled outside their block (the chain's contacts, balls,
        # magnetic terms) go to the border whole: the tube's own recursion keeps the tube
        cross = ~same
        touched = np.unique(np.concatenate([rows[cross], cols[cross]]))
        border_nodes = np.unique(gr[np.isin(rows, touched) & (gr >= n)])
        border_nodes = np.union1d(border_nodes, np.unique(gc[np.isin(cols, touched) & (gc >= n)]))
        same &= ~np.isin(gr, border_nodes)
        st = same & (gr < n)
        nd = same & (gr >= n)
        k = np.arange(rows.size)
        m = {
            "stage_src": k[st], "stage_a": (gr[st] * 26 + lr[st]) * 26 + lc[st],
            "stage_b": (gr[st] * 26 + lc[st]) * 26 + lr[st],
            "node_src": k[nd], "node_a": ((gr[nd] - n) * 7 + lr[nd]) * 7 + lc[nd],
            "node_b": ((gr[nd] - n) * 7 + lc[nd]) * 7 + lr[nd],
        }
        rest = ~(st | nd)
        m["rest_src"], m["rest_r"], m["rest_c"] = k[rest], rows[rest], cols[rest]
        # the tube coordinates coupled outside their own block, and the chain's variables
        coupled = np.unique(np.concatenate([rows[rest], cols[rest]]))
        m["border_tube"] = coupled[self.tube[coupled]]
        return m

    def jacobian_map(self, rows: np.ndarray, cols: np.ndarray, n_tube_rows: int) -> dict:
        """Scatter map of the collocation rows' Jacobian nonzeros into per-interval blocks
        (n, 21, 40); raises `Undecided` when a collocation row reaches outside its interval."""
        n = self.n
        tube_row = rows < n_tube_rows
        r, c = rows[tube_row], cols[tube_row]
        j = r // ROWS
        lr = r % ROWS
        lc = np.full(r.size, -1)
        g = self.group[c]
        in_stage = g == j
        lc[in_stage] = STATE + self.local[c[in_stage]]
        in_end = g == n + j  # node j + 1
        lc[in_end] = STATE + STAGE + STRAIN + self.local[c[in_end]]
        in_start = (g == n + j - 1) & (j > 0)  # node j
        lc[in_start] = self.local[c[in_start]]
        if np.any(lc < 0):
            raise Undecided("a collocation row reaches outside its interval")
        k = np.flatnonzero(tube_row)
        return {"src": k, "dst": (j * ROWS + lr) * 40 + lc}


def riccati(HB: np.ndarray, HN: np.ndarray, JB: np.ndarray, shift: float,
            rhs: tuple[np.ndarray, np.ndarray] | None = None, indefinite: bool = False):
    """Positive definiteness of the tube's reduced Hessian by a backward Riccati recursion.

    The collocation rows of interval j give the stage states and the next node state as
    linear maps of the node state and the stage strains, dY = F [dx_j; dw_j],
    dx_{j+1} = A [dx_j; dw_j] (the interval's 21 x 21 block is nonsingular: the implicit
    Gauss step). The reduced Hessian Z^T H Z in the strain coordinates w (Nocedal & Wright
    2006, section 16.2) is then a sum of interval terms, and the cost-to-go recursion
    (dynamic programming on the linearised shooting map, as in discrete-time LQR)

        Q = T_j^T H_j T_j + A^T P A,  T_j = [F; 0 I],   chol(Q_ww - shift I),
        P <- Q_xx - Q_xw Q_ww^{-1} Q_wx + H_node(j)

    is a block LDL^T of Z^T H Z - shift I ordered from the tip to the base: it is positive
    definite iff every pivot Q_ww - shift I is (Sylvester). Cost O(n).

    Parameters
    ----------
    HB : (n, 26, 26) stage blocks of the Lagrangian Hessian over (Y_j, W_j).
    HN : (n, 7, 7) node blocks (nodes 1..n).
    JB : (n, 21, 40) Jacobian of interval j's rows over (x_j, Y_j, W_j, x_{j+1}).
    shift : subtracted from the strain diagonal.
    rhs : optional (bS (n, 26, k), bN (n, 7, k)): also solve min 1/2 t^T H t - b^T t on the
        constraints' tangent space; returns its t in the same layout.

    indefinite : pivot by symmetric eigen-decompositions (any nonsingular pivots; raises
        `Undecided` on a singular one) instead of Cholesky.

    Returns
    -------
    ok : bool, or int when `indefinite`
        Every pivot positive definite; or the number of negative eigenvalues of Z^T H Z - shift I
        (the sum over the pivots, Sylvester's law of inertia).
    solution : (tS, tN) or None
    """
    n = HB.shape[0]
    C_s, C_e = JB[:, :STAGE], JB[:, STAGE:]
    try:
        cols_xw = np.r_[0:STATE, STATE + STAGE:STATE + STAGE + STRAIN]
        F = -np.linalg.solve(C_s[:, :, STATE:STATE + STAGE], C_s[:, :, cols_xw])  # (n, 14, 19)
        end = C_e[:, :, STATE + STAGE + STRAIN:]
        A = -np.linalg.solve(end, C_e[:, :, cols_xw] + C_e[:, :, STATE:STATE + STAGE] @ F)  # (n, 7, 19)
    except np.linalg.LinAlgError as exc:
        raise Undecided("singular collocation block") from exc
    T = np.zeros((n, STAGE + STRAIN, STATE + STRAIN))
    T[:, :STAGE] = F
    T[:, STAGE:, STATE:] = np.eye(STRAIN)
    HT = HB @ T
    Q = np.swapaxes(T, 1, 2) @ HT  # (n, 19, 19)
    Q[:, STATE:, STATE:] -= shift * np.eye(STRAIN)
    if rhs is not None:
        bS, bN = rhs
        q = -(np.swapaxes(T, 1, 2) @ bS)  # (n, 19, k)
        gains, feeds = [None] * n, [None] * n
        pv = -bN[n - 1]
    P = HN[n - 1].copy()
    x, w = slice(0, STATE), slice(STATE, None)
    negative = 0
    for j in range(n - 1, -1, -1):
        Aj = A[j]
        PA = P @ Aj
        Qj = Q[j] + Aj.T @ PA
        # the pivot as Q_ww^{-1} = Li^T diag(sgn) Li: Cholesky, or (indefinite) eigenvectors
        if indefinite:
            ev, V = np.linalg.eigh(Qj[w, w])
            if np.abs(ev).min() <= 1e-13 * max(float(np.abs(ev).max()), 1e-300):
                raise Undecided("singular pivot")
            sgn = np.sign(ev)
            negative += int(np.sum(ev < 0))
            Li = (V / np.sqrt(np.abs(ev))).T
        else:
            try:
                Lw = np.linalg.cholesky(Qj[w, w])
            except np.linalg.LinAlgError:
                return False, None
            sgn = 1.0
            Li = np.linalg.inv(Lw)  # 12 x 12 (numpy: no thread start-up of scipy's LAPACK calls)
        if j == 0:
            if rhs is not None:
                qj = q[0] + Aj.T @ pv
                feeds[0] = Li.T @ (sgn[:, None] * (Li @ qj[w]) if indefinite else Li @ qj[w])
            break
        Kx = Li @ Qj[w, x]  # L^{-1} Q_wx
        sKx = (sgn[:, None] * Kx) if indefinite else Kx
        P = Qj[x, x] - Kx.T @ sKx + HN[j - 1]
        if rhs is not None:
            qj = q[j] + Aj.T @ pv
            kq = Li @ qj[w]
            skq = (sgn[:, None] * kq) if indefinite else kq
            pv = qj[x] - Kx.T @ skq - bN[j - 1]
            gains[j] = Li.T @ sKx  # Q_ww^{-1} Q_wx
            feeds[j] = Li.T @ skq  # Q_ww^{-1} q_w
    if rhs is None:
        return (negative if indefinite else True), None
    k = bS.shape[2]
    tS = np.empty((n, STAGE + STRAIN, k))
    tN = np.empty((n, STATE, k))
    xj = np.zeros((STATE, k))
    for j in range(n):
        wj = -feeds[j] if j == 0 else -(gains[j] @ xj + feeds[j])
        z = np.concatenate([xj, wj])
        tS[j] = T[j] @ z
        xj = A[j] @ z
        tN[j] = xj
    return (negative if indefinite else True), (tS, tN)


class StructuredTest:
    """Second-order test of one NLP structure: the tube's intervals by `riccati`, everything
    else (the chain's variables, the chain's constraint rows, Hessian terms that couple
    different intervals) as a small dense border.

    With t the tube's variables, z the chain's, u = L t the few tube coordinates the border
    sees (those coupled outside their interval, and the chain rows' tube parts), the KKT
    matrix of the problem is congruent to blockdiag(K_tube, S) with (Haynsworth inertia
    additivity)

        S = [[M,  E^T, N^T],      M = Hessian over (u, z) outside the interval blocks,
             [E,  -W,   0 ],      W = L Z G^{-1} Z^T L^T (the tube's reduced inverse on u),
             [N,   0,   0 ]]      N = chain rows over (u, z), E = [I 0]

    and the equilibrium is a strict local minimum iff K has as many positive eigenvalues as
    variables: iff S has dim(u) + dim(z) + neg(G) positive eigenvalues, neg(G) the negative
    eigenvalues of G (the tube block's reduced Hessian, which the chain's terms may leave
    indefinite; counted by an indefinite `riccati`). Undecidable cases (a zero eigenvalue of
    S, a singular pivot) raise
    `Undecided`.
    """

    def __init__(self, layout: StageLayout, h_rows, h_cols, j_rows, j_cols, n_tube_rows: int):
        self.layout = lay = layout
        self.h_rows, self.h_cols = np.asarray(h_rows), np.asarray(h_cols)
        self.j_rows, self.j_cols = np.asarray(j_rows), np.asarray(j_cols)
        self.n_tube_rows = n_tube_rows
        self.hmap = lay.hessian_map(self.h_rows, self.h_cols)
        self.jmap = lay.jacobian_map(self.j_rows, self.j_cols, n_tube_rows)
        rest = self.j_rows >= n_tube_rows
        self.jrest = np.flatnonzero(rest)
        self.border_tube = self.hmap["border_tube"]
        # tube coordinates touched by the chain rows (a superset over any active set)
        self.row_tube = np.unique(self.j_cols[rest][lay.tube[self.j_cols[rest]]])

    def __call__(self, h_nz: np.ndarray, j_nz: np.ndarray, rows: np.ndarray) -> bool:
        """Strict local minimum? `h_nz`, `j_nz`: the Hessian and Jacobian nonzeros in the
        patterns given at construction; `rows`: the constraint rows beyond the tube's that
        hold as equalities (equality rows and active inequalities)."""
        lay, n = self.layout, self.layout.n
        m = self.hmap
        HB = np.zeros(n * 26 * 26)
        HB[m["stage_a"]] = h_nz[m["stage_src"]]
        HB[m["stage_b"]] = h_nz[m["stage_src"]]
        HN = np.zeros(n * 49)
        HN[m["node_a"]] = h_nz[m["node_src"]]
        HN[m["node_b"]] = h_nz[m["node_src"]]
        JB = np.zeros(n * ROWS * 40)
        JB[self.jmap["dst"]] = j_nz[self.jmap["src"]]
        HB, HN, JB = HB.reshape(n, 26, 26), HN.reshape(n, 7, 7), JB.reshape(n, ROWS, 40)
        zi = lay.others
        rest_src = m["rest_src"]
        # the scale of the shift: the largest diagonal over the independent coordinates
        diag_w = np.abs(HB[:, STAGE + np.arange(STRAIN), STAGE + np.arange(STRAIN)])
        diag_z = np.abs(h_nz[rest_src][m["rest_r"] == m["rest_c"]]) if rest_src.size else np.zeros(0)
        scale = max(float(diag_w.max()) if diag_w.size else 0.0, float(diag_z.max()) if diag_z.size else 0.0, 1e-300)
        delta = SHIFT * scale
        if rows.size == 0 and self.border_tube.size == 0 and zi.size == 0:
            return riccati(HB, HN, JB, delta)[0]
        # the border: u = (tube coordinates coupled outside their blocks, chain rows' tube parts)
        jr = self.jrest
        row_of = {int(r): i for i, r in enumerate(rows)}
        keep = np.array([int(r) in row_of for r in self.j_rows[jr]], dtype=bool) if jr.size else np.zeros(0, bool)
        kr = jr[keep]
        r_loc = np.array([row_of[int(r)] for r in self.j_rows[kr]], dtype=int)
        nS, mr, nz = self.border_tube.size, rows.size, zi.size
        nu = nS + mr
        if 2 * nu + nz + mr > MAX_BORDER:
            raise Undecided("border too large")
        # L (nu x nx): selection rows, then the chain rows' tube columns
        Lmat = np.zeros((nu, lay.nx))
        Lmat[np.arange(nS), self.border_tube] = 1.0
        cols = self.j_cols[kr]
        tube_c = lay.tube[cols]
        np.add.at(Lmat, (nS + r_loc[tube_c], cols[tube_c]), j_nz[kr][tube_c])
        rhs = (Lmat.T[lay.stage], Lmat.T[lay.node])
        ok, sol = riccati(HB, HN, JB, delta, rhs=rhs)
        neg_g = 0
        if not ok:  # the tube's block alone is indefinite: count its negative pivots
            neg_g, sol = riccati(HB, HN, JB, delta, rhs=rhs, indefinite=True)
        tS, tN = sol
        t = np.zeros((lay.nx, nu))
        t[lay.stage] = tS
        t[lay.node] = tN
        W = Lmat @ t
        # M over (u_S, u_R, z): the Hessian entries outside the interval blocks
        pos = np.full(lay.nx, -1)
        pos[self.border_tube] = np.arange(nS)
        pos[zi] = nu + np.arange(nz)
        dim = nu + nz
        M = np.zeros((dim, dim))
        a, b = pos[m["rest_r"]], pos[m["rest_c"]]
        v = h_nz[rest_src]
        np.add.at(M, (a, b), v)
        off = a != b
        np.add.at(M, (b[off], a[off]), v[off])
        M[nu + np.arange(nz), nu + np.arange(nz)] -= delta
        N = np.zeros((mr, dim))
        N[np.arange(mr), nS + np.arange(mr)] = 1.0
        z_c = ~tube_c
        np.add.at(N, (r_loc[z_c], pos[cols[z_c]]), j_nz[kr][z_c])
        size = dim + nu + mr
        S = np.zeros((size, size))
        S[:dim, :dim] = M
        S[dim:dim + nu, :nu] = np.eye(nu)
        S[:nu, dim:dim + nu] = np.eye(nu)
        S[dim:dim + nu, dim:dim + nu] = -W
        S[dim + nu:, :dim] = N
        S[:dim, dim + nu:] = N.T
        ev = np.linalg.eigvalsh(S)
        tiny = 1e-12 * max(float(np.abs(ev).max()), 1e-300)
        if np.any(np.abs(ev) <= tiny):
            raise Undecided("zero eigenvalue in the border (dependent constraints?)")
        n_pos = int(np.sum(ev > 0))
        # In(K) = In(K_tube) + In(S), In(K_tube) = (m + 12 n - neg_g, m + neg_g, 0): stable iff
        # K has as many positive eigenvalues as variables
        return n_pos == dim + neg_g


def sparse_min_eig(H, J, stable: bool, order: np.ndarray | None = None, tol: float = 1e-6,
                   starts: dict | None = None) -> float:
    """Smallest eigenvalue of H on {dx : J dx = 0} relative to the largest |eigenvalue|, the
    quantity of `reduced_hessian_min_eig` (the Euclidean metric: the eigenvalues of Q^T H Q,
    Q an orthonormal basis), by Lanczos on sparse factorisations instead of a dense basis.

    The x part of [[H, J^T], [J, 0]]^{-1} [v; 0] is Q (Q^T H Q)^{-1} Q^T v (Nocedal & Wright
    2006, section 16.2), whose largest eigenvalue is 1 / lambda_min when Q^T H Q is positive
    definite (shift-invert Lanczos at 0, fast when lambda_min is the smallest in magnitude);
    the largest |eigenvalue| (Lanczos stopped at a relative change of 1e-4: the result to
    about 1e-2 relative, a diagnostic) and, when the equilibrium is not `stable`
    (decided by the caller), the smallest are those of P H P, P the orthogonal projector onto the
    tangent space (the x part of [[I, J^T], [J, 0]]^{-1} [v; 0]). `order`: a fill-reducing order of the KKT
    matrix (variables then rows), e.g. interval by interval (banded). `starts`: a dict kept by
    the caller between calls on one structure; the Lanczos runs start from (and leave there)
    the last extreme Ritz vectors, a few steps when the equilibrium moved little (warm
    re-solves along a path). Raises `Undecided` when a factorisation is singular (dependent rows).
    """
    _, sp, spla = _scipy()
    H, J = sp.csr_matrix(H), sp.csr_matrix(J)
    n, m = H.shape[0], J.shape[0]
    zeros = np.zeros(m)
    try:
        if m:
            Hc, Jc = H.tocoo(), J.tocoo()
            rows = np.concatenate([Hc.row, n + Jc.row, Jc.col])
            cols = np.concatenate([Hc.col, Jc.col, n + Jc.row])
            vals = np.concatenate([Hc.data, Jc.data, Jc.data])
            perm = None if order is None else np.asarray(order)
            if perm is not None:  # K[perm][:, perm] without fancy indexing: renumber the entries
                where = np.empty(n + m, dtype=int)
                where[perm] = np.arange(n + m)
                rows, cols = where[rows], where[cols]
            spec = "MMD_AT_PLUS_A" if perm is None else "NATURAL"
            K = sp.csc_matrix((vals, (rows, cols)), shape=(n + m, n + m))
            kkt = spla.splu(K, permc_spec=spec)
            # the projector's matrix [[I, J^T], [J, 0]]: the same pattern without H
            nh = Hc.nnz
            eye = np.arange(n) if perm is None else where[np.arange(n)]
            Kp = sp.csc_matrix((np.concatenate([np.ones(n), vals[nh:]]),
                                (np.concatenate([eye, rows[nh:]]), np.concatenate([eye, cols[nh:]]))),
                               shape=(n + m, n + m))
            proj_lu = spla.splu(Kp, permc_spec=spec)
        else:
            kkt, perm = spla.splu(H.tocsc(), permc_spec="MMD_AT_PLUS_A"), None
    except RuntimeError as exc:
        raise Undecided("singular KKT matrix") from exc

    def solve_kkt(lu, v):
        rhs = np.concatenate([v, zeros])
        if perm is None:
            return lu.solve(rhs)[:n]
        out = np.empty(n + m)
        out[perm] = lu.solve(rhs[perm])
        return out[:n]

    def proj(v):
        return solve_kkt(proj_lu, v) if m else v

    def inv(v):
        return solve_kkt(kkt, v) if m else kkt.solve(v)

    v0 = proj(np.linspace(1.0, 2.0, n))
    if not np.any(v0):
        return 1.0
    starts = {} if starts is None else starts

    def start(key: str) -> np.ndarray:
        v = starts.get(key)
        if v is None or v.size != n:
            return v0
        v = proj(v)
        return v if np.linalg.norm(v) > 1e-3 * np.linalg.norm(starts[key]) else v0

    def php(v):  # the Lanczos vectors stay in the tangent space: one projection suffices
        return proj(H @ v)

    big = {}
    ritz = _lanczos(php, start("php"), steps=min(n, 30), tol=1e-4, vectors=big)  # the scale
    starts["php"] = big["max"] if abs(ritz.max()) >= abs(ritz.min()) else None
    lmax = float(np.abs(ritz).max())
    if lmax == 0.0:
        return 0.0
    if not stable:  # the most negative eigenvalue of P H P (an extreme one: no inversion)
        return float(_lanczos(php, v0, steps=min(n, 200), tol=1e-10, which="min").min()) / lmax
    small = {}
    top = float(_lanczos(inv, start("inv"), steps=min(n, 60), tol=tol, vectors=small).max())
    starts["inv"] = small["max"]
    return (1.0 / top) / lmax if top > 0 else 0.0


def _lanczos(op, v0: np.ndarray, steps: int, tol: float, which: str = "max",
             vectors: dict | None = None) -> np.ndarray:
    """Ritz values of a symmetric operator after Lanczos with full reorthogonalisation, stopped
    when the extreme Ritz value (`which`: "max" or "min") changes by less than `tol` relative
    (Golub & Van Loan 2013, section 10.1). With `vectors`, the extreme Ritz vector is stored
    there under `which`."""
    sla, _, _ = _scipy()
    V = np.zeros((steps + 1, v0.size))
    V[0] = v0 / np.linalg.norm(v0)
    alpha, beta = [], []
    last = None
    ritz = np.zeros(1)
    for k in range(steps):
        w = op(V[k])
        a = float(V[k] @ w)
        w = w - V[: k + 1].T @ (V[: k + 1] @ w)
        w = w - V[: k + 1].T @ (V[: k + 1] @ w)
        alpha.append(a)
        b = float(np.linalg.norm(w))
        ritz = sla.eigvalsh_tridiagonal(np.array(alpha), np.array(beta)) if beta else np.array(alpha)
        ext = ritz.max() if which == "max" else ritz.min()
        if b <= 1e-14 * max(abs(ext), 1e-300) or (last is not None and abs(ext - last) <= tol * abs(ext)):
            break
        last = ext
        beta.append(b)
        V[k + 1] = w / b
    if vectors is not None:
        m = len(alpha)
        _, Y = sla.eigh_tridiagonal(np.array(alpha), np.array(beta[: m - 1])) if m > 1 else (None, np.ones((1, 1)))
        vectors[which] = V[:m].T @ Y[:, -1 if which == "max" else 0]
    return ritz
