"""Stage 5, stepping: the trapezoidal time loop of the paper (eq. 5-7) on the reduced system.

:mod:`.system` (the numeric system), :mod:`.build` (its build, made once and bound to the
parameters' values; the builds of a process), :mod:`.solver` (the runs, the segments a
firing may start), :mod:`.kernel` (the compiled time loop), :mod:`.jitcache` (loading the
kernel, saying so while numba compiles it), :mod:`.limits` (memory and size limits checked
before a run).
"""
