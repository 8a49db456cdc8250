"""Analyses on the compiled net beyond the transient: the same relations, reduction and
Jacobians as the run (:mod:`eleves_cir.stepping.numerics`).

- :mod:`.op`: the operating point, ``elevesc op``: the equilibrium with every derivative zero
  and the sources at their value at a time T; Newton, then damped Newton, then source and gmin
  stepping; the places that cannot settle named from the structure.
- :mod:`.linearize`: the linear state-space model (A, B, C, D) around the operating point or the
  state at a time of a transient, ``elevesc linearize``; its eigenvalues, frequencies, damping
  ratios and participation factors.
- :mod:`.ac`: the small-signal frequency response, ``elevesc ac`` and ``.ac``: the descriptor
  system (jω·D + G + ∂f/∂x) solved sparsely at each frequency.
- :mod:`.metrics`: figures of merit of a run's result, expressions of its columns with
  reductions (``final(vx)``, ``mean(r, 20, 35)``); the ``.metric`` directive.
- :mod:`.sweep`: design-space sweeps, ``elevesc sweep`` and ``eleves_cir.sweep``: many runs of
  one or more models over grids and quasi-random designs, one table of metrics, on worker
  processes or a Dask cluster, resumable from a journal.

The inputs of the last two are an independent source's value or a signal source's output (a
held place ``@in.NAME`` added to its relations, :func:`eleves_cir.stepping.numerics.augmented_net`)
or a parameter (central differences of the relations); the outputs any ``.output`` or place.

- :mod:`.metrics`: figures of merit of a result (``--metric``, ``.metric``), in the netlist's
  expression language with reductions (final, max, mean, rms, integral, time_to, ...).
- :mod:`.sweep`: design-space sweeps over parameters and models, ``elevesc sweep``, on the cores
  of this machine or a Dask cluster, resumable from a journal.
"""
