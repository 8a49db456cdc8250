"""The pure-Python matching and small LU that ``elevesc check`` uses in place of scipy's
(eleves_cir/reduction/matching.py, reduction/index.py: _lu_diagonal): the same answers."""

from __future__ import annotations

import random
import warnings

import numpy as np
import pytest
import scipy.linalg as sla
import scipy.sparse as sp
from scipy.sparse.csgraph import maximum_bipartite_matching

from eleves_cir.reduction import index as I
from eleves_cir.reduction.matching import adjacency, maximum_matching


def _scipy(n_rows: int, n_cols: int, edges: list[tuple[int, int]]) -> list[int]:
    r = [e[0] for e in edges]
    c = [e[1] for e in edges]
    m = sp.csr_matrix((np.ones(len(r)), (r, c)), shape=(n_rows, n_cols))
    return [int(v) for v in maximum_bipartite_matching(m, perm_type="column")]


def _random_graphs(seed: int, count: int):
    rng = random.Random(seed)
    for _ in range(count):
        n_rows, n_cols = rng.randint(0, 40), rng.randint(0, 40)
        dens = rng.random() * 0.3
        edges = [(r, c) for r in range(n_rows) for c in range(n_cols) if rng.random() < dens]
        edges += [rng.choice(edges) for _ in range(len(edges) // 3)] if edges else []  # repeats
        rng.shuffle(edges)
        yield n_rows, n_cols, edges


def test_the_matching_is_scipys_on_random_graphs():
    """Not only a maximum matching: the very one scipy's Hopcroft-Karp returns (which relations
    the index reduction differentiates follows from it)."""
    n = 0
    for n_rows, n_cols, edges in _random_graphs(13, 3000):
        assert maximum_matching(adjacency(n_rows, edges), n_cols) == _scipy(n_rows, n_cols, edges)
        n += 1
    assert n == 3000


@pytest.mark.parametrize("n", [1, 7, 64, 300])
def test_the_matching_is_scipys_on_chains_and_near_perfect_patterns(n):
    rng = random.Random(n)
    chain = [(k, k) for k in range(n)] + [(k, k + 1) for k in range(n - 1)]
    banded = chain + [(k + 1, k) for k in range(n - 1)]
    dropped = [e for e in banded if rng.random() < 0.8]  # some places left free, some rows too
    for edges in (chain, banded, dropped, [(r, 0) for r in range(n)]):
        assert maximum_matching(adjacency(n, edges), n) == _scipy(n, n, edges)


def test_maximum_matching_edge_cases():
    assert maximum_matching([], 0) == []
    assert maximum_matching([[], []], 0) == [-1, -1]
    assert maximum_matching([], 3) == []
    assert maximum_matching([[2], [0, 1]], 3) == _scipy(2, 3, [(0, 2), (1, 0), (1, 1)]) == [2, 0]
    assert adjacency(2, [(1, 3), (1, 0), (1, 3)]) == [[], [0, 3]]


def _lapack_singular(A: np.ndarray) -> bool:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", sla.LinAlgWarning)
        lu, _ = sla.lu_factor(A, check_finite=False)
    return bool(np.any(np.abs(np.diag(lu)) <= 1e-13))


def test_the_small_lu_has_lapacks_pivots():
    """_lu_diagonal's pivots are LAPACK's up to roundings (same pivot order on matrices with
    distinct column maxima), and singular_matrix answers as LAPACK's factorisation does: on
    regular matrices, on exactly singular ones (a repeated row) and on near-singular ones."""
    rng = np.random.default_rng(5)
    for trial in range(400):
        n = int(rng.integers(1, 80))
        A = rng.standard_normal((n, n)) * (rng.random((n, n)) < 0.3) + np.eye(n) * 0.1
        A = I._equilibrated(A)
        lu, _ = sla.lu_factor(A, check_finite=False)
        np.testing.assert_allclose(np.abs(I._lu_diagonal(A)), np.abs(np.diag(lu)),
                                   rtol=1e-9, atol=1e-13)
        kinds = [A]
        if n > 1:
            S = A.copy()
            S[-1] = S[0]  # exactly singular
            N = A.copy()
            N[-1] = N[0] + 1e-12 * rng.standard_normal(n)  # singular but for roundings
            kinds += [S, N]
        for M in kinds:
            assert I.singular_matrix(M) == _lapack_singular(I._equilibrated(M)), (trial, n)


def test_singular_matrix_beyond_the_small_size_asks_lapack(monkeypatch):
    calls = []
    real = I._lu_diagonal
    monkeypatch.setattr(I, "_lu_diagonal", lambda A: calls.append(A.shape) or real(A))
    rng = np.random.default_rng(1)
    big = np.eye(I.SMALL_LU + 1) + 0.01 * rng.standard_normal((I.SMALL_LU + 1,) * 2)
    assert I.singular_matrix(big) is False and calls == []
    assert I.singular_matrix(np.eye(3)) is False and calls == [(3, 3)]
    assert I.singular_matrix(np.array([[1.0, 2.0], [2.0, 4.0]])) is True
