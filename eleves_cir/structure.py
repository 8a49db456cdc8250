"""Structural analysis of a net: is each marking's system square and structurally regular?

A maximum bipartite matching between active relations and places
(``scipy.sparse.csgraph.maximum_bipartite_matching``) finds the relations and places left over
when the system is over- or under-determined, so the error can name them with their source lines.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import maximum_bipartite_matching

from .net import Net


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
    return sp.csr_matrix((data, (r, c)), shape=(len(rows), len(net.places)))


def structural_problems(net: Net, marking: dict[str, int] | None = None) -> list[tuple[str, tuple[str, ...]]]:
    """Problems found by matching, each as (message, notes naming places and relations)."""
    marking = initial_marking(net) if marking is None else marking
    rows = active_rows(net, marking)
    n_rel, n_pl = len(rows), len(net.places)
    if n_pl == 0:
        return [("the system has no variables", ())]
    inc = incidence(net, rows)
    match_row = maximum_bipartite_matching(inc, perm_type="column")  # row -> column or -1
    matched_cols = set(int(c) for c in match_row if c >= 0)
    free_rows = [rows[k] for k, c in enumerate(match_row) if c < 0]
    free_cols = [j for j in range(n_pl) if j not in matched_cols]
    problems = []
    mode_note = ""
    if net.modes:
        marked = sorted(m for m, k in marking.items() if k > 0)
        mode_note = f" (marking: {', '.join(marked)})"
    if free_cols:
        notes = tuple(f"place {net.places[j].name}" + (f"  ({net.places[j].origin})"
                                                       if net.places[j].origin else "")
                      for j in free_cols[:20])
        if len(free_cols) > 20:
            notes += (f"... and {len(free_cols) - 20} more",)
        kind = "under-determined" if n_rel <= n_pl else "structurally singular"
        problems.append((f"the system is {kind}: {n_rel} relations for {n_pl} places{mode_note}; "
                         f"no relation determines {len(free_cols)} place(s)", notes))
    if free_rows:
        notes = tuple(f"relation {net.transitions[i].name}" + (f"  ({net.transitions[i].origin})"
                                                               if net.transitions[i].origin else "")
                      for i in free_rows[:20])
        if len(free_rows) > 20:
            notes += (f"... and {len(free_rows) - 20} more",)
        kind = "over-determined" if n_rel >= n_pl else "structurally singular"
        problems.append((f"the system is {kind}: {n_rel} relations for {n_pl} places{mode_note}; "
                         f"{len(free_rows)} relation(s) have no place left to determine", notes))
    return problems
