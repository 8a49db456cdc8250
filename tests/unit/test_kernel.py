"""The kernel's sparse LU (eleves_cir/stepping/kernel.py) against numpy on random sparse matrices.

A dense LU with partial pivoting finds the row order, the pattern of the factors comes from the
structure, and the numeric factorisation reuses that pattern; solves must match
numpy.linalg.solve to rounding, a new matrix of the same structure must refactorise in the old
row order, and a pivot that vanishes in that order must be refused (the caller pivots anew)."""

import numpy as np
import pytest
import scipy.sparse as sp

from eleves_cir.stepping import kernel as K


def _system(n, density, seed):
    """A random sparse, well-conditioned matrix as the kernel's G (CSR), rows scrambled so that
    pivoting has work to do."""
    rng = np.random.default_rng(seed)
    A = sp.random(n, n, density=density, random_state=seed).toarray()
    A += np.diag(0.5 + rng.random(n))
    A = A[rng.permutation(n)]
    return A


def _csr(A):
    c = sp.csr_matrix(A)
    c.sort_indices()
    return c.indptr.astype(np.int64), c.indices.astype(np.int64), c.data.astype(float)


def pattern(Gp, Gc, Gv, Dp, Dc, Dv, jp, jc, is_state):
    """The kernel's Pattern of J = G + alpha·D + Jac (no modes, no derivative rows needed by the
    factorisation: jr empty, every row always active)."""
    m = len(Gp) - 1
    empty = np.zeros(0, np.int64)
    return K.Pattern(is_state=is_state, Gp=Gp, Gc=Gc, Gv=Gv, Dp=Dp, Dc=Dc, Dv=Dv, jr=empty, jp=jp,
                     jc=jc, row_mode_ptr=np.zeros(m + 1, np.int64), row_mode_idx=empty,
                     has_nl=np.zeros(m, np.bool_))


def _factor(A, Gv=None):
    """Pivot, find the pattern and factorise A; with Gv, refactorise new values of the same
    pattern in the row order of A. The factors: one slot of the kernel's Slots."""
    n = A.shape[0]
    Gp, Gc, Gv0 = _csr(A)
    empty = np.zeros(0, np.int64)
    Dp, Dc, Dv = np.zeros(n + 1, np.int64), empty, np.zeros(0)
    jp, jc, jbuf = np.zeros(n + 1, np.int64), empty, np.zeros(0)
    act = np.arange(n, dtype=np.int64)
    is_state = np.zeros(n, np.bool_)
    pvec = np.zeros(n, np.int64)
    assert K._pivot_rows(A.copy(), pvec)
    f = K.workspace(n, 0, 1)
    f.perm[0] = pvec
    w, colmax = np.zeros(n), np.zeros(n)
    K._symbolic(0, pvec, act, 1.0, False, pattern(Gp, Gc, Gv0, Dp, Dc, Dv, jp, jc, is_state), jbuf,
                w, f)
    vals = Gv0 if Gv is None else Gv
    ok = K._refactor(0, pvec, act, 1.0, False, pattern(Gp, Gc, vals, Dp, Dc, Dv, jp, jc, is_state),
                     jbuf, w, colmax, f, 1e-9)
    return ok, f, (Gp, Gc)


def _solve(f, b):
    x = b.copy()
    K._solve_slot(0, f, x, np.zeros(len(b)))
    return x


@pytest.mark.parametrize("n,density,seed", [(5, 0.3, 0), (30, 0.1, 1), (60, 0.05, 2), (120, 0.02, 3)])
def test_sparse_lu_solves_like_numpy(n, density, seed):
    A = _system(n, density, seed)
    ok, f, _ = _factor(A)
    assert ok
    b = np.random.default_rng(seed + 10).random(n)
    x = _solve(f, b)
    ref = np.linalg.solve(A, b)
    assert np.max(np.abs(x - ref)) <= 1e-12 * np.max(np.abs(ref))


def test_the_factors_of_a_banded_matrix_stay_banded():
    # tridiagonal (a ladder network): with partial pivoting, U gains at most one more diagonal
    # and L keeps one
    n = 200
    rng = np.random.default_rng(4)
    A = (np.diag(2.0 + rng.random(n)) + np.diag(rng.standard_normal(n - 1), 1)
         + np.diag(rng.standard_normal(n - 1), -1))
    ok, f, _ = _factor(A)
    assert ok
    assert f.Lptr[0, n] <= 3 * n  # off-diagonal entries of L and U (dense: n² - n)
    b = rng.random(n)
    ref = np.linalg.solve(A, b)
    assert np.max(np.abs(_solve(f, b) - ref)) <= 1e-10 * np.max(np.abs(ref))


def test_refactorisation_reuses_the_row_order_for_new_values():
    A = _system(40, 0.08, 7)
    _, _, (Gp, Gc) = _factor(A)
    rng = np.random.default_rng(8)
    B = A.copy()
    B[B != 0] *= 1.0 + 0.2 * rng.standard_normal(np.count_nonzero(B))  # same structure
    Gv_new = _csr(B)[2]
    ok, f, _ = _factor(A, Gv_new)
    assert ok
    b = rng.random(40)
    ref = np.linalg.solve(B, b)
    assert np.max(np.abs(_solve(f, b) - ref)) <= 1e-10 * np.max(np.abs(ref))


def test_a_pivot_that_vanishes_in_the_old_row_order_is_refused():
    # in the row order found for A the first pivot is A[1, 0]; B zeroes it (same structure)
    A = np.array([[1.0, 2.0, 0.0], [4.0, 1.0, 0.0], [0.0, 1.0, 3.0]])
    B = A.copy()
    B[1, 0] = 0.0
    Gp, Gc, Gv = _csr(A)
    Gv_new = Gv.copy()
    Gv_new[(Gp[1] + np.flatnonzero(Gc[Gp[1]:Gp[2]] == 0))[0]] = 0.0
    ok, _, _ = _factor(A, Gv_new)
    assert not ok
