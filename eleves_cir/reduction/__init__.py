"""Stage 3, structure and reduction: the net's relations -> the system the solver steps.

:mod:`.elimination` (alias, explicit and terminal elimination), :mod:`.index` (index reduction:
Pantelides, dummy derivatives, hidden constraints, tied initial values), :mod:`.structure`
(matching: what is over- or under-determined, named by place and line), :mod:`.params` (the
decisions a build makes on the parameters' values, checked for other values).
"""
