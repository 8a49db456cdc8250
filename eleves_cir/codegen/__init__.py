"""Stage 4, code generation: expression trees -> code that holds only indices and numbers.

:mod:`.lowering` (each tree lowered once into a backend-neutral list of operations with shared
sub-expressions), :mod:`.pysource` (the Python printer of that list), :mod:`.llvm` (the LLVM IR
printer, native code through llvmlite, and the generated sparse LU).
"""
