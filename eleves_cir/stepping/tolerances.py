"""The numbers that judge a step's linear algebra and Newton's failures, shared by the Python
reference (solver.py), the compiled kernel (kernel.py, which explains them where they act) and
the native loop (native_loop.py). Plain numbers, no import: whoever needs them loads nothing.

- GROWTH_MAX: a row order whose factors grow beyond this on the equilibrated scale (rows, then
  columns, scaled by powers of two to a largest entry in [1/2, 1)) is found again on the
  row-equilibrated matrix (scaled partial pivoting);
- GROWTH_VERIFY: beyond this growth, every solve of a linear net is refined;
- VERIFY_SIZE: the one solve of a linear net that moved the point by more than this many
  tolerances is checked by iterative refinement;
- MAX_REFINE: corrections of a refinement, after which the run stops (accuracy lost);
- NOISE: the rounding of a relation's terms, relative to their size (about 90 roundings of
  1.1e-16): a correction within what that leaves in a place is rounding;
- SUBSTEP_HALVINGS, SUBSTEP_MERGE: a step whose Newton fails is taken again in halves, at most
  this many times in a grid step; a sub-step that would leave less than SUBSTEP_MERGE of a
  sub-step before the grid point goes to the grid point.
"""

GROWTH_MAX = 1e13
GROWTH_VERIFY = 1e6
VERIFY_SIZE = 1e4
MAX_REFINE = 8
NOISE = 1e-14
SUBSTEP_HALVINGS = 10
SUBSTEP_MERGE = 1e-3


def digest() -> str:
    """The numbers above as one text (stepping/kernel.py compares it with its own copy)."""
    return (f"{GROWTH_MAX!r} {GROWTH_VERIFY!r} {VERIFY_SIZE!r} {MAX_REFINE!r} {NOISE!r} "
            f"{SUBSTEP_HALVINGS!r} {SUBSTEP_MERGE!r}")
