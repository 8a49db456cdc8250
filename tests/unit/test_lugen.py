"""The generated sparse LU (llvmgen.compile_lu) against the kernel's (kernel._refactor, _solve_slot).

Random sparse systems are built as the kernel sees them: G row-compressed (constants), D entries
scaled by alpha, Jacobian entries read from a jbuf, all on the same rows and sometimes the same
entries.  The row order comes from kernel._pivot_rows and the pattern from kernel._symbolic; the
generated factorisation and solve must then give the kernel's numbers bit for bit (the same
operations in the same order), and the kernel's verdict on the pivots.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.sparse as sp

from eleves_cir.codegen import llvm as llvmgen
from eleves_cir.codegen.pysource import CodegenError
from eleves_cir.stepping import kernel as K
from tests.unit.test_kernel import pattern

NAN, INF = math.nan, math.inf
SMALL = 1e-9  # the kernel's pivot threshold


def _csr(A):
    c = sp.csr_matrix(A)
    c.sort_indices()
    return c.indptr.astype(np.int64), c.indices.astype(np.int64), c.data.astype(float)


class Net:
    """J = G + alpha·D + Jac: G and D row-compressed with their values, Jac's pattern
    row-compressed (jp, jc) with its values in a jbuf (entry q of the CSR order)."""

    def __init__(self, G, D, Jmask, jbuf=None, seed=0):
        n = G.shape[0]
        self.n = n
        self.Gp, self.Gc, self.Gv = _csr(G)
        self.Dp, self.Dc, self.Dv = _csr(D)
        self.jp, self.jc, _ = _csr(Jmask.astype(float))
        rng = np.random.default_rng(seed)
        self.jbuf = rng.standard_normal(len(self.jc)) if jbuf is None else np.asarray(jbuf, float)
        self.act = np.arange(n, dtype=np.int64)
        self.is_state = np.zeros(n, np.bool_)

    def args(self, alpha, jbuf, Gv=None):
        """The arguments of _symbolic and _refactor from act to jbuf (the kernel's Pattern)."""
        pat = pattern(self.Gp, self.Gc, self.Gv if Gv is None else Gv, self.Dp, self.Dc, self.Dv,
                      self.jp, self.jc, self.is_state)
        return (self.act, alpha, False, pat, jbuf)

    def dense(self, alpha, jbuf):
        J = np.zeros((self.n, self.n))
        for r in range(self.n):
            for q in range(self.Gp[r], self.Gp[r + 1]):
                J[r, self.Gc[q]] += self.Gv[q]
            for q in range(self.Dp[r], self.Dp[r + 1]):
                J[r, self.Dc[q]] += alpha * self.Dv[q]
            for q in range(self.jp[r], self.jp[r + 1]):
                J[r, self.jc[q]] += jbuf[q]
        return J

    def rows(self, perm, Gv=None):
        """compile_lu's terms of A = P·J, in _scatter_row's order: G, then D, then Jac."""
        Gv = self.Gv if Gv is None else Gv
        out = []
        for r in perm:
            terms = [(int(self.Gc[q]), 0, float(Gv[q])) for q in range(self.Gp[r], self.Gp[r + 1])]
            terms += [(int(self.Dc[q]), 1, float(self.Dv[q]))
                      for q in range(self.Dp[r], self.Dp[r + 1])]
            terms += [(int(self.jc[q]), 2, q) for q in range(self.jp[r], self.jp[r + 1])]
            out.append(terms)
        return out


class Slot:
    """One kernel slot: row order from a dense pivoting of J(alpha, jbuf), then the pattern."""

    def __init__(self, net, alpha, jbuf=None, perm=None):
        n = net.n
        self.net = net
        jbuf = net.jbuf if jbuf is None else jbuf
        if perm is None:
            perm = np.zeros(n, np.int64)
            assert K._pivot_rows(net.dense(alpha, jbuf), perm)
        self.perm = np.asarray(perm, np.int64)
        self.sl = K.workspace(n, 0, 1)  # one slot of the kernel's
        self.sl.perm[0] = self.perm
        self.LUv, self.LUc, self.Lptr, self.Uptr = self.sl.LUv, self.sl.LUc, self.sl.Lptr, self.sl.Uptr
        self.dinv = self.sl.dinv
        K._symbolic(0, self.perm, *net.args(alpha, jbuf), np.zeros(n), self.sl)
        self.nnz = int(self.Lptr[0, n])

    def pattern(self):
        return self.Lptr[0], self.Uptr[0], self.LUc[0, :self.nnz]

    def refactor(self, alpha, jbuf, Gv=None):
        """_refactor's verdict and its output laid out as f_factor's."""
        n = self.net.n
        ok = K._refactor(0, self.perm, *self.net.args(alpha, jbuf, Gv), np.zeros(n), np.zeros(n),
                         self.sl, SMALL)
        return ok, np.concatenate([self.LUv[0, :self.nnz], self.dinv[0], [1.0 if ok else 0.0]])

    def solve(self, b):
        x = b.copy()
        K._solve_slot(0, self.sl, x, np.zeros(len(b)))
        return x

    def compile(self, Gv=None):
        return llvmgen.compile_lu(self.net.n, self.perm, self.net.rows(self.perm, Gv),
                                  *self.pattern(), small=SMALL)


def _random_net(n, density, seed):
    """A well-conditioned random system whose rows are scrambled (pivoting has work to do); D on
    part of the diagonal and some other entries, Jac on random entries and on some of the
    diagonal, so that entries sum two or three terms."""
    rng = np.random.default_rng(seed)
    G = sp.random(n, n, density=density, random_state=seed).toarray()
    G += np.diag(0.5 + rng.random(n))
    D = np.where(rng.random((n, n)) < density / 2, rng.standard_normal((n, n)), 0.0)
    D[np.diag_indices(n)] = np.where(rng.random(n) < 0.5, 0.1 + rng.random(n), 0.0)
    Jmask = rng.random((n, n)) < density / 2
    Jmask[np.diag_indices(n)] |= rng.random(n) < 0.3
    order = rng.permutation(n)
    return Net(G[order], D[order], Jmask[order], seed=seed + 100)


def _check_identical(slot, f_factor, f_solve, alpha, jbuf, rng, exact=True):
    """f_factor against _refactor and, when the factors are ok, f_solve against _solve_slot (and
    numpy, unless exact is False); returns _refactor's verdict and f_factor's output."""
    ok, ref = slot.refactor(alpha, jbuf)
    out = f_factor(jbuf, alpha, np.full(f_factor.out_len, 7.0))
    assert np.array_equal(out, ref, equal_nan=True)
    assert out[-1] == (1.0 if ok else 0.0)
    if ok:
        b = rng.standard_normal(slot.net.n)
        x = b.copy()
        f_solve(x, 0.0, out)
        assert np.array_equal(x, slot.solve(b), equal_nan=True)
        if exact:
            ref = np.linalg.solve(slot.net.dense(alpha, jbuf), b)
            assert np.max(np.abs(x - ref)) <= 1e-12 * np.max(np.abs(ref))
    return ok, out


@pytest.mark.parametrize("n,density,seed", [(5, 0.3, 0), (12, 0.2, 1), (35, 0.06, 2), (100, 0.01, 6)])
def test_factor_and_solve_are_the_kernels_bit_for_bit(n, density, seed):
    net = _random_net(n, density, seed)
    slot = Slot(net, 0.7)
    f_factor, f_solve = slot.compile()
    assert f_factor.x_len == len(net.jbuf) and f_factor.out_len == slot.nnz + n + 1
    assert f_solve.x_len == n and f_solve.out_len == slot.nnz + n
    rng = np.random.default_rng(seed)
    # kind 1 and 2 terms change between calls: alpha (the step size) and the Jacobian values
    for alpha in (0.7, 1.3, 0.02):
        jbuf = net.jbuf * (1.0 + 0.1 * rng.standard_normal(len(net.jbuf)))
        ok, _ = _check_identical(slot, f_factor, f_solve, alpha, jbuf, rng)
        assert ok


def test_the_terms_of_an_entry_add_in_the_given_order():
    # A[0, 0] = ((0 + 1e16) + alpha·1) + 1 is 1e16 (each + 1 is a tie, rounded to even), where
    # 1e16 + (1 + 1) would be 1e16 + 2: G, then alpha·D, then Jac, as _scatter_row adds them;
    # a -0.0 term adds to +0.0
    net = Net(np.zeros((2, 2)), np.zeros((2, 2)), np.eye(2, dtype=bool), jbuf=[1.0, -0.0])
    net.Gp, net.Gc, net.Gv = np.array([0, 2, 3]), np.array([0, 1, 1]), np.array([1e16, -0.0, 2.0])
    net.Dp, net.Dc, net.Dv = np.array([0, 1, 2]), np.array([0, 1]), np.array([1.0, -0.0])
    slot = Slot(net, 1.0, perm=[0, 1])
    assert slot.nnz == 1
    f_factor, _ = slot.compile()
    out = f_factor(net.jbuf, 1.0, np.zeros(f_factor.out_len))
    ok, ref = slot.refactor(1.0, net.jbuf)
    assert ok and np.array_equal(out, ref)
    assert out[1] == 1.0 / 1e16 != 1.0 / (1e16 + 2.0)
    assert out[0] == 0.0 and math.copysign(1.0, out[0]) == 1.0  # U(0, 1) = 0.0 + -0.0
    a00 = (0.0 + 1e16 + 3.0) + 1.0  # alpha = 3
    assert f_factor(net.jbuf, 3.0, out)[1] == 1.0 / a00
    assert np.array_equal(out, slot.refactor(3.0, net.jbuf)[1])


def test_a_pivot_that_vanishes_in_the_row_order_is_refused():
    # in the row order found for A the first pivot is A[1, 0]; a zero there (same structure,
    # as a clamp's slope can be) must be refused as _refactor refuses it
    A = np.array([[1.0, 2.0, 0.0], [4.0, 1.0, 0.0], [0.0, 1.0, 3.0]])
    mask = A != 0
    net = Net(np.zeros((3, 3)), np.zeros((3, 3)), mask, jbuf=_csr(A)[2])
    slot = Slot(net, 1.0)
    assert list(slot.perm[:1]) == [1]
    f_factor, f_solve = slot.compile()
    rng = np.random.default_rng(0)
    assert _check_identical(slot, f_factor, f_solve, 1.0, net.jbuf, rng)[0]
    jbuf = net.jbuf.copy()
    jbuf[2] = 0.0  # A[1, 0]
    ok, out = _check_identical(slot, f_factor, f_solve, 1.0, jbuf, rng)
    assert not ok and out[-1] == 0.0
    # a pivot small against its column (the kernel's final check)
    jbuf[2] = 4.0
    jbuf[0] = 1e12  # A[0, 0]: the column's maximum
    ok, out = _check_identical(slot, f_factor, f_solve, 1.0, jbuf, rng)
    assert not ok and out[-1] == 0.0


def test_non_finite_jacobian_entries():
    net = _random_net(12, 0.2, 5)
    slot = Slot(net, 0.5)
    f_factor, f_solve = slot.compile()
    rng = np.random.default_rng(1)
    # the jbuf entries on the diagonal of A = P·J
    diag = [q for i, r in enumerate(slot.perm) for q in range(net.jp[r], net.jp[r + 1])
            if net.jc[q] == i]
    assert diag
    verdicts = []
    for q in range(len(net.jbuf)):
        for bad in (NAN, INF, -INF):
            jbuf = net.jbuf.copy()
            jbuf[q] = bad
            ok, out = _check_identical(slot, f_factor, f_solve, 0.5, jbuf, rng)
            if q in diag or math.isinf(bad):
                # a NaN pivot, or an infinite column maximum, fails the check
                assert not ok and out[-1] == 0.0
            verdicts.append(ok)
    assert not any(verdicts)


def test_a_nan_that_no_pivot_sees_is_the_kernels_verdict_too():
    # U(0, 1) = NaN with nothing below row 0: the pivots stay 1 and the column maxima skip NaN,
    # so _refactor accepts these factors (the solve then gives a NaN); f_factor agrees
    net = Net(np.zeros((2, 2)), np.zeros((2, 2)), np.array([[True, True], [False, True]]),
              jbuf=[1.0, NAN, 1.0])
    slot = Slot(net, 1.0, perm=[0, 1])
    f_factor, f_solve = slot.compile()
    ok, out = _check_identical(slot, f_factor, f_solve, 1.0, net.jbuf, np.random.default_rng(0),
                               exact=False)
    assert ok and out[-1] == 1.0 and math.isnan(out[0])


def test_a_zero_multiplier_skips_an_overflowed_row():
    # u(1, 2) = 1 - 1e8 * 1e305 overflows to -Inf, and L(2, 1) is a structural zero now: the
    # kernel skips row 1 for row 2 (lv == 0), so row 2 keeps its pivot, where 0 * -Inf would
    # make it NaN
    A = np.array([[1.0, 0.0, 1e305], [1e8, 1.0, 1.0], [0.0, 1.0, 1e305]])
    mask = A != 0
    net = Net(np.zeros((3, 3)), np.zeros((3, 3)), mask, jbuf=_csr(A)[2])
    slot = Slot(net, 1.0, perm=[0, 1, 2])
    f_factor, f_solve = slot.compile()
    jbuf = net.jbuf.copy()
    jbuf[5] = 0.0  # A[2, 1]
    ok, out = _check_identical(slot, f_factor, f_solve, 1.0, jbuf, np.random.default_rng(0),
                               exact=False)
    assert ok and out[-1] == 1.0  # (the kernel's verdict: its check sees pivots, not U)
    assert out[2] == -INF  # u(1, 2)


def test_one_by_one_and_diagonal():
    net = Net(np.array([[2.0]]), np.array([[0.5]]), np.array([[True]]), jbuf=[0.25])
    slot = Slot(net, 3.0)
    assert slot.nnz == 0
    f_factor, f_solve = slot.compile()
    rng = np.random.default_rng(0)
    for alpha in (3.0, -4.5):  # 2 + alpha/2 + 0.25 is 0 at alpha = -4.5
        ok, out = _check_identical(slot, f_factor, f_solve, alpha, net.jbuf, rng)
        assert ok == (alpha == 3.0)
    assert out.tolist() == [1.0, 0.0]  # 1 / 1.0 in place of the zero pivot; not ok

    n = 9
    rng = np.random.default_rng(3)
    net = Net(np.diag(1.0 + rng.random(n)), np.diag(rng.random(n)), np.eye(n, dtype=bool))
    slot = Slot(net, 1.0)
    assert slot.nnz == 0
    f_factor, f_solve = slot.compile()
    for alpha in (1.0, 0.1):
        assert _check_identical(slot, f_factor, f_solve, alpha, net.jbuf, rng)[0]


def test_lu_flops():
    # 3x3 dense: L(1,0) 1 + 2 updates; L(2,0) 1 + 2, L(2,1) 1 + 1: 8 = (27 - 3) / 3
    Lptr, Uptr = [0, 2, 4, 6], [0, 3, 6, 6]
    LUc = [1, 2, 0, 2, 0, 1]
    assert llvmgen.lu_flops(Lptr, Uptr, LUc) == 8
    # a dense pattern from the kernel's symbolic factorisation
    n = 7
    net = Net(np.ones((n, n)) + n * np.eye(n), np.zeros((n, n)), np.zeros((n, n), bool))
    slot = Slot(net, 1.0)
    assert slot.nnz == n * n - n
    assert llvmgen.lu_flops(*slot.pattern()) == sum((n - 1 - k) ** 2 for k in range(n)) \
        + n * (n - 1) // 2 == (n ** 3 - n) // 3
    # tridiagonal without pivoting: one multiplier and one update per row below the first
    n = 6
    net = Net(np.diag(np.full(n, 4.0)) + np.diag(np.ones(n - 1), 1) + np.diag(np.ones(n - 1), -1),
              np.zeros((n, n)), np.zeros((n, n), bool))
    assert llvmgen.lu_flops(*Slot(net, 1.0, perm=np.arange(n)).pattern()) == 2 * (n - 1)
    assert llvmgen.lu_flops([0], [0], []) == 0


def test_a_second_compile_of_the_same_pattern_reuses_the_module():
    net = _random_net(10, 0.2, 9)
    slot = Slot(net, 1.0)
    f1, s1 = slot.compile()
    f2, s2 = slot.compile()
    assert f1._module is f2._module is s1._module is s2._module
    assert f1.address == f2.address and s1.address == s2.address
    # other constants: another module
    f3, _ = slot.compile(Gv=net.Gv * 2.0)
    assert f3._module is not f1._module
    assert "fast" not in f1.ir and "contract" not in f1.ir


def test_bad_input_is_refused():
    net = _random_net(6, 0.3, 11)
    slot = Slot(net, 1.0)
    Lptr, Uptr, LUc = slot.pattern()
    rows = net.rows(slot.perm)
    with pytest.raises(CodegenError, match="permutation"):
        llvmgen.compile_lu(6, np.zeros(6, np.int64), rows, Lptr, Uptr, LUc)
    missing = next(c for c in range(6) if c != 0 and c not in LUc[Lptr[0]:Lptr[1]])
    bad = [list(r) for r in rows]
    bad[0].append((missing, 0, 1.0))
    with pytest.raises(CodegenError, match="outside the pattern"):
        llvmgen.compile_lu(6, slot.perm, bad, Lptr, Uptr, LUc)
    bad = [list(r) for r in rows]
    bad[0].append((0, 2, 1.5))
    with pytest.raises(CodegenError, match="jbuf index"):
        llvmgen.compile_lu(6, slot.perm, bad, Lptr, Uptr, LUc)
    bad[0][-1] = (0, 0, NAN)
    with pytest.raises(CodegenError, match="non-finite"):
        llvmgen.compile_lu(6, slot.perm, bad, Lptr, Uptr, LUc)
    with pytest.raises(CodegenError, match="fill"):  # a dense row 2 but a sparse row 1
        llvmgen.compile_lu(3, [0, 1, 2], [[], [], []], [0, 2, 3, 5], [0, 3, 5, 5],
                           [1, 2, 0, 0, 1])
