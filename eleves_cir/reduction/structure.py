"""Structural analysis of a net: is each marking's system square and structurally regular?

A maximum bipartite matching between active relations and places
(``scipy.sparse.csgraph.maximum_bipartite_matching``) finds the relations and places left over
when the system is over- or under-determined.  From the unmatched ones, alternating paths give the
whole over- (under-) determined block of the Dulmage-Mendelsohn decomposition: the relations that
compete for too few places, or the places that share too few relations.  That block does not depend
on which maximum matching was found, so the error can name it, with the source lines, stably.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import maximum_bipartite_matching

from ..net import Net


def active_rows(net: Net, marking: dict[str, int]) -> list[int]:
    """Indices of the transitions that hold in ``marking``."""
    return [i for i, t in enumerate(net.transitions)
            if not t.modes or any(marking.get(m, 0) > 0 for m in t.modes)]


def initial_marking(net: Net) -> dict[str, int]:
    return {m.name: m.tokens for m in net.modes}


def incidence(net: Net, rows: list[int]) -> sp.csr_matrix:
    """Relation x place incidence (any arc) of the given rows."""
    pidx = {p.name: j for j, p in enumerate(net.places)}
    tpos = {net.transitions[i].name: k for k, i in enumerate(rows)}
    r, c = [], []
    for a in net.arcs:
        k = tpos.get(a.transition)
        if k is not None and a.place in pidx:
            r.append(k)
            c.append(pidx[a.place])
    data = np.ones(len(r))
    m = sp.csr_matrix((data, (r, c)), shape=(len(rows), len(net.places)))
    m.sum_duplicates()
    return m


@dataclass(frozen=True)
class StructuralIssue:
    """One structural problem.  Indices are into ``net.transitions`` and ``net.places``.

    ``kind`` is ``"under"`` (places no relation is left to determine: ``free_places``) or
    ``"over"`` (relations with no place left: ``free_relations``); ``places`` and ``relations``
    are the whole block involved (free ones included).
    """

    kind: str
    message: str
    free_places: tuple[int, ...]
    free_relations: tuple[int, ...]
    places: tuple[int, ...]
    relations: tuple[int, ...]


def structural_issues(net: Net, marking: dict[str, int] | None = None) -> list[StructuralIssue]:
    """The under- and over-determined blocks of the system in ``marking`` (initial by default)."""
    marking = initial_marking(net) if marking is None else marking
    rows = active_rows(net, marking)
    n_rel, n_pl = len(rows), len(net.places)
    if n_pl == 0:
        return [StructuralIssue("under", "the system has no variables", (), (), (), ())]
    inc = incidence(net, rows)
    match_row = np.asarray(maximum_bipartite_matching(inc, perm_type="column"))  # row -> col / -1
    match_col = np.full(n_pl, -1, dtype=int)
    for k, c in enumerate(match_row):
        if c >= 0:
            match_col[int(c)] = k
    free_rows = [k for k, c in enumerate(match_row) if c < 0]
    free_cols = [j for j in range(n_pl) if match_col[j] < 0]
    mode_note = ""
    if net.modes:
        marked = sorted(m for m, k in marking.items() if k > 0)
        mode_note = f" (marking: {', '.join(marked) or 'none'})"
    issues = []
    if free_cols:
        # place -> a relation that involves it -> the place that relation is matched to
        seen_c, seen_r = _alternating(inc.tocsc(), free_cols, match_row)
        kind = "under-determined" if n_rel <= n_pl else "structurally singular"
        issues.append(StructuralIssue(
            "under",
            f"the system is {kind}: {n_rel} relations for {n_pl} places{mode_note}; "
            f"no relation determines {len(free_cols)} place(s)",
            tuple(free_cols), (), tuple(sorted(seen_c)), tuple(sorted(rows[k] for k in seen_r))))
    if free_rows:
        # relation -> a place it involves -> the relation that place is matched to
        seen_r, seen_c = _alternating(inc, free_rows, match_col)
        kind = "over-determined" if n_rel >= n_pl else "structurally singular"
        issues.append(StructuralIssue(
            "over",
            f"the system is {kind}: {n_rel} relations for {n_pl} places{mode_note}; "
            f"{len(free_rows)} relation(s) have no place left to determine",
            (), tuple(rows[k] for k in free_rows), tuple(sorted(seen_c)),
            tuple(sorted(rows[k] for k in seen_r))))
    return issues


def _alternating(adj, free: list[int], match) -> tuple[set[int], set[int]]:
    """The vertices that alternating paths reach from the unmatched ``free`` ones: from a vertex
    of one side (``adj``'s compressed rows: a CSR matrix, or the CSC of the other side) to each
    neighbour, then along the matching (``match``: neighbour -> its mate, or -1) back to this
    side.  (this side's reached vertices, the other side's)."""
    seen, other = set(free), set()
    q = deque(free)
    while q:
        a = q.popleft()
        for b in adj.indices[adj.indptr[a]:adj.indptr[a + 1]]:
            b = int(b)
            if b in other:
                continue
            other.add(b)
            aa = int(match[b])
            if aa >= 0 and aa not in seen:
                seen.add(aa)
                q.append(aa)
    return seen, other


def _place_note(net: Net, j: int) -> str:
    p = net.places[j]
    return f"place {p.name}" + (f"  ({p.origin})" if p.origin else "")


def _relation_note(net: Net, i: int) -> str:
    t = net.transitions[i]
    return f"relation {t.name}" + (f"  ({t.origin})" if t.origin else "")


def structural_problems(net: Net, marking: dict[str, int] | None = None) -> list[tuple[str, tuple[str, ...]]]:
    """Problems found by matching, each as (message, notes naming places and relations)."""
    out = []
    for issue in structural_issues(net, marking):
        if issue.kind == "under":
            first = [_place_note(net, j) for j in issue.free_places]
            more = [_relation_note(net, i) for i in issue.relations]
        else:
            first = [_relation_note(net, i) for i in issue.free_relations]
            more = [_place_note(net, j) for j in issue.places]
        notes = first[:20] + ([f"... and {len(first) - 20} more"] if len(first) > 20 else [])
        if more:
            notes.append("involved: " + ", ".join(m.split("  (")[0] for m in more[:12])
                         + (f" and {len(more) - 12} more" if len(more) > 12 else ""))
        out.append((issue.message, tuple(notes)))
    return out
