"""One pivot order for a whole frequency sweep: the LU of A(ω) = M + jω·D refactored at each
frequency in the order and pattern of an earlier factorisation, as SPICE's ``.ac`` does.

SuperLU (scipy's ``splu``) orders the columns (COLAMD) and pivots the rows afresh at each call:
13 ms a frequency for the 6,495 places of the 10,000-component battery chain, nearly all of it
overhead, where its factors hold 78,000 non-zeros.  Here the first frequency (or any frequency
where the order fails) is factorised by SuperLU; its row and column permutations and the
pattern of its factors L and U are kept, and every later frequency is a numeric refactorisation
into that pattern without pivoting (a left-looking LU in numba, with the matrix's entries
gathered into the permuted pattern by one vector operation).  The order is judged at every
frequency: a pivot below ``PIVOT_TOL`` of its column's largest entry, or a backward error of
the solve beyond ``BACKWARD_TOL`` (|A·x - b| against |A|·|x| + |b|), takes that frequency again
with SuperLU and adopts its order from there.  The answers are SuperLU's to rounding.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numba import njit

PIVOT_TOL = 1e-8      # a refactored pivot this small against its column: take a new order
BACKWARD_TOL = 1e-12  # the solve's componentwise backward error beyond this: take a new order


@njit(cache=True)
def _mag(z):
    """|re| + |im|: within √2 of |z|, without the square root (the checks' measure)."""
    return abs(z.real) + abs(z.imag)


@njit(cache=True)
def _refactor(n, Ap, Ai, Ax, Lp, Li, Lx, Up, Ui, Ux, work, colmax):
    """Left-looking LU of the CSC matrix (Ap, Ai, Ax) into the fixed patterns of L (unit lower,
    its diagonal first in each column) and U (upper, its diagonal last, rows ascending); returns
    the smallest |pivot| / (its column's largest entry), 0 for a zero pivot."""
    worst = np.inf
    for j in range(n):
        big = 0.0
        for q in range(Ap[j], Ap[j + 1]):
            work[Ai[q]] = Ax[q]
            a = _mag(Ax[q])
            if a > big:
                big = a
        colmax[j] = big
        # the column of U, in ascending rows: each row's value is final when its turn comes
        for q in range(Up[j], Up[j + 1] - 1):
            k = Ui[q]
            xk = work[k]
            Ux[q] = xk
            work[k] = 0.0
            if xk != 0.0:
                for r in range(Lp[k] + 1, Lp[k + 1]):
                    work[Li[r]] -= Lx[r] * xk
        piv = work[j]
        work[j] = 0.0
        Ux[Up[j + 1] - 1] = piv
        ratio = _mag(piv) / big if big > 0.0 else 0.0
        if ratio < worst:
            worst = ratio
        if piv == 0.0:
            for r in range(Lp[j] + 1, Lp[j + 1]):
                work[Li[r]] = 0.0
            return 0.0
        Lx[Lp[j]] = 1.0
        for r in range(Lp[j] + 1, Lp[j + 1]):
            i = Li[r]
            Lx[r] = work[i] / piv
            work[i] = 0.0
    return worst


@njit(cache=True)
def _solve(n, Lp, Li, Lx, Up, Ui, Ux, b):
    """x = U⁻¹·L⁻¹·b in place (b already row-permuted)."""
    for j in range(n):
        xj = b[j]
        if xj != 0.0:
            for r in range(Lp[j] + 1, Lp[j + 1]):
                b[Li[r]] -= Lx[r] * xj
    for j in range(n - 1, -1, -1):
        b[j] /= Ux[Up[j + 1] - 1]
        xj = b[j]
        if xj != 0.0:
            for q in range(Up[j], Up[j + 1] - 1):
                b[Ui[q]] -= Ux[q] * xj
    return b


@njit(cache=True)
def _backward_error(n, Sp, Si, Sx, x, b, r, scale):
    """max_i |A·x - b|_i / (|A|·|x| + |b|)_i for the CSC matrix (Sp, Si, Sx), |z| measured as
    |re| + |im|."""
    for i in range(n):
        r[i] = -b[i]
        scale[i] = _mag(b[i])
    for j in range(n):
        xj = x[j]
        ax = _mag(xj)
        for q in range(Sp[j], Sp[j + 1]):
            i = Si[q]
            r[i] += Sx[q] * xj
            scale[i] += _mag(Sx[q]) * ax
    worst = 0.0
    for i in range(n):
        e = _mag(r[i])
        if scale[i] > 0.0:
            e = e / scale[i]
        if e > worst:
            worst = e
    return worst


class SweepLU:
    """Solves (M + jω·D)·x = b for a sequence of ω with one kept pivot order (module docstring).
    ``fresh`` counts the SuperLU factorisations, ``refactored`` the others."""

    def __init__(self, M: sp.spmatrix, D: sp.spmatrix):
        n = M.shape[0]
        self.n = n
        S = (abs(sp.csc_matrix(M)) + abs(sp.csc_matrix(D))).tocsc()
        S.sum_duplicates()
        S.sort_indices()
        S.data[:] = 1.0
        # M and D on the union pattern S, aligned entry for entry with S's data
        self.pattern = S
        self.Sp, self.Si = S.indptr.astype(np.int64), S.indices.astype(np.int64)
        self.m = self._on(S, sp.csc_matrix(M))
        self.d = self._on(S, sp.csc_matrix(D))
        self.fresh = 0
        self.refactored = 0
        self.order = None

    @staticmethod
    def _on(S: sp.csc_matrix, A: sp.csc_matrix) -> np.ndarray:
        """A's values at S's entries, aligned with S.data (S holds A's pattern)."""
        n = S.shape[0]
        cols = np.repeat(np.arange(S.shape[1], dtype=np.int64), np.diff(S.indptr))
        key = cols * n + S.indices.astype(np.int64)  # ascending: CSC, rows sorted
        C = A.tocoo()
        pos = np.searchsorted(key, C.col.astype(np.int64) * n + C.row.astype(np.int64))
        out = np.zeros(S.nnz, C.data.dtype)
        np.add.at(out, pos, C.data)
        return out

    def matrix(self, w: float) -> sp.csc_matrix:
        A = self.pattern.copy().astype(complex)
        A.data = self.m + 1j * w * self.d
        return A

    def _adopt(self, A: sp.csc_matrix):
        """Factorise A with SuperLU and keep its order and the pattern of its factors; returns the
        SuperLU object."""
        lu = spla.splu(A)
        self.fresh += 1
        n = self.n
        pr, pc = lu.perm_r, lu.perm_c
        # Pr·A·Pc = L·U (scipy's convention): row i of A goes to row pr[i], column i to pc[i]
        P = self.pattern
        rows = pr[P.indices]
        cols = np.repeat(np.arange(n), np.diff(P.indptr))
        newcol = pc[cols]
        order = np.lexsort((rows, newcol))
        self.gather = order  # data of the permuted CSC = values[order]
        self.Ap = np.searchsorted(newcol[order], np.arange(n + 1)).astype(np.int64)
        self.Ai = rows[order].astype(np.int64)
        L, U = lu.L.tocsc(), lu.U.tocsc()
        L.sort_indices()
        U.sort_indices()
        self.Lp, self.Li = L.indptr.astype(np.int64), L.indices.astype(np.int64)
        self.Up, self.Ui = U.indptr.astype(np.int64), U.indices.astype(np.int64)
        # the diagonal first in each column of L and last in each column of U (sorted rows)
        ok = all(self.Li[self.Lp[j]] == j for j in range(n)) and \
            all(self.Ui[self.Up[j + 1] - 1] == j for j in range(n))
        self.Lx = np.zeros(len(self.Li), complex)
        self.Ux = np.zeros(len(self.Ui), complex)
        self.pr, self.pc = pr, pc
        self.order = True if ok else None
        self.work = np.zeros(n, complex)
        self.colmax = np.zeros(n)
        return lu

    def solve(self, w: float, b: np.ndarray) -> np.ndarray:
        """x with (M + jω·D)·x = b."""
        values = self.m + 1j * w * self.d
        b = np.asarray(b, complex)
        if self.order is not None:
            Ax = values[self.gather]
            self.work[:] = 0.0  # an entry outside the kept pattern would linger there
            worst = _refactor(self.n, self.Ap, self.Ai, Ax, self.Lp, self.Li, self.Lx, self.Up,
                              self.Ui, self.Ux, self.work, self.colmax)
            if worst >= PIVOT_TOL:
                bp = np.empty(self.n, complex)
                bp[self.pr] = b
                y = _solve(self.n, self.Lp, self.Li, self.Lx, self.Up, self.Ui, self.Ux, bp)
                x = y[self.pc]
                err = _backward_error(self.n, self.Sp, self.Si, values, x, b, self.work,
                                      self.colmax)
                if err <= BACKWARD_TOL:
                    self.refactored += 1
                    return x
        A = self.pattern.copy().astype(complex)
        A.data = values
        lu = self._adopt(A)
        return lu.solve(b)
