"""Maximum bipartite matching in pure Python (Hopcroft-Karp), without scipy.

``elevesc check`` and ``elevesc compile`` need one maximum matching per marking (the structural
analysis and the index reduction).  ``scipy.sparse.csgraph.maximum_bipartite_matching`` gave it,
but importing ``scipy.sparse`` costs 0.17 s of a 0.36 s ``elevesc check`` (scipy's array-API
layer clones numpy's namespace, which imports ``numpy.f2py`` and ``numpy.testing``; measured with
``python -X importtime``, scipy 1.17): more than the whole analysis of the nets we check.

:func:`maximum_matching` visits the graph in the order scipy's Hopcroft-Karp does (breadth
first from the free rows in index order; depth first with an explicit stack, each row's columns
in ascending order), so it returns the very matching scipy returned: the index reduction, whose
differentiated relations and dummy derivatives follow from which maximum matching is found,
stays the same.  ``tests/unit/test_matching.py`` checks it against scipy on random graphs.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence


def adjacency(n_rows: int, edges: Iterable[tuple[int, int]]) -> list[list[int]]:
    """Per row, its distinct columns in ascending order (a canonical CSR pattern's rows)."""
    sets: list[set[int]] = [set() for _ in range(n_rows)]
    for r, c in edges:
        sets[r].add(c)
    return [sorted(s) for s in sets]


def maximum_matching(adj: Sequence[Sequence[int]], n_cols: int) -> list[int]:
    """A maximum matching of the bipartite graph whose row ``r`` has the columns ``adj[r]``
    (ascending, distinct): per row, its column, or -1 when the row is left unmatched.

    The same matching as ``maximum_bipartite_matching(csr, perm_type="column")`` for the CSR
    matrix of that pattern.  Time O(E sqrt(V)) phases of breadth- and depth-first search."""
    n_rows = len(adj)
    free = n_rows  # the auxiliary row every unmatched column is matched to
    inf = float("inf")
    row_of = [free] * n_cols  # column -> row (``free``: unmatched)
    col_of = [-1] * n_rows  # row -> column
    dist = [inf] * (n_rows + 1)
    parent = [0] * n_rows
    while True:
        # breadth first: the level of each row from the free rows; dist[free] the shortest
        # augmenting path's length, or inf when there is none left
        queue = []
        for v in range(n_rows):
            if col_of[v] < 0:
                dist[v] = 0
                queue.append(v)
            else:
                dist[v] = inf
        dist[free] = inf
        head = 0
        while head < len(queue):
            v = queue[head]
            head += 1
            if dist[v] < dist[free]:
                dv = dist[v] + 1
                for u in adj[v]:
                    w = row_of[u]
                    if dist[w] == inf:
                        dist[w] = dv
                        queue.append(w)
        if dist[free] == inf:
            break
        # depth first from each free row along the levels; a row on an augmenting path is
        # taken out of the levels (dist inf) so that the paths of a phase are disjoint
        for root in range(n_rows):
            if col_of[root] >= 0:
                continue
            stack = [root]
            done = False
            while stack and not done:
                v = stack.pop()
                if dist[v] == inf:  # not reached (scipy's integer levels: no column matches)
                    continue
                dv = dist[v] + 1
                for u in adj[v]:
                    w = row_of[u]
                    if dist[w] != dv:
                        continue
                    if w == free:
                        while True:  # flip the path back to the root
                            dist[v] = inf
                            before = col_of[v]
                            row_of[u] = v
                            col_of[v] = u
                            u = before
                            if v == root:
                                break
                            v = parent[v]
                        done = True
                        break
                    stack.append(w)
                    parent[w] = v
    return col_of
