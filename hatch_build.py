"""Wheel build hook: compile the stepping kernel once, while the wheel is built, and ship
numba's cache of it inside the wheel.

Without it the first ``elevesc run`` after an install spends 15-35 s in numba's compile of the
stepping kernel (eleves_cir/stepping/kernel.py), then every later run loads it from numba's
cache in under a second.  numba (>= 0.57) keys its cache on the SHA-256 of the source file, its
own version and the machine's code generator (target triple, CPU name and features), and looks
for it in the ``__pycache__`` beside the source when that folder is writable (a virtual
environment's site-packages is).  ``pip install .`` builds the wheel on the machine it installs
on, with the newest numba, the one it then installs: the cache built here is the one the first
run finds.  When it is not (another numba, another CPU, a read-only site-packages), numba
compiles on the first run as before, and ``elevesc`` says so while it does.

The native loop's IR (stepping/native.py) is made here too and shipped beside numba's cache, so
the first run of a short net without events does not make it (3 s).

``ELEVES_NO_PRECOMPILE=1`` skips the compile (a wheel without the cache); so does a build
environment without numba.  Editable installs run from the source tree, where the first run
writes the cache beside kernel.py.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from hatchling.builders.hooks.plugin.interface import BuildHookInterface

KERNEL = Path("eleves_cir") / "stepping" / "kernel.py"
NATIVE_IR = "native_loop.ll"  # (stepping/native.py: SHIPPED)


class KernelCacheHook(BuildHookInterface):
    PLUGIN_NAME = "custom"

    def initialize(self, version: str, build_data: dict) -> None:
        if self.target_name != "wheel" or version != "standard":
            return
        if os.environ.get("ELEVES_NO_PRECOMPILE"):
            self.app.display_info("eleves-cir: ELEVES_NO_PRECOMPILE set, the stepping kernel is "
                                  "compiled on the first run instead")
            return
        root = Path(self.root)
        cache = root / KERNEL.parent / "__pycache__"
        env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}  # in-tree cache
        self.app.display_info("eleves-cir: compiling the stepping kernel for numba's cache "
                              "(once per build, 15-35 s) ...")
        # a separate process: the build's own interpreter, the source tree first on its path
        code = (f"import sys; sys.path.insert(0, {str(root)!r}); "
                "from eleves_cir.stepping import kernel, jitcache; "
                "sys.exit(0 if jitcache.kernel_cached() else 3)")
        done = subprocess.run([sys.executable, "-c", code], cwd=root, env=env,
                              capture_output=True, text=True)
        if done.returncode != 0:
            why = (done.stderr.strip().splitlines() or ["no cache written"])[-1]
            self.app.display_warning(f"eleves-cir: the stepping kernel was not precompiled "
                                     f"({why}); the first run compiles it")
            return
        files = sorted(cache.glob(f"{KERNEL.stem}.*.nb[ic]"))
        for f in files:
            build_data["force_include"][str(f)] = f"{KERNEL.parent.as_posix()}/__pycache__/{f.name}"
        self.app.display_info(f"eleves-cir: {len(files)} files of numba's cache in the wheel")
        # the native loop's IR (stepping/native.py), made by numba here too, so that the first
        # run of a net without events does not spend 3 s making it
        code = (f"import sys; sys.path.insert(0, {str(root)!r}); "
                "from eleves_cir.stepping import native; native.write_shipped_ir()")
        done = subprocess.run([sys.executable, "-c", code], cwd=root, env=env,
                              capture_output=True, text=True)
        shipped = cache / NATIVE_IR
        if done.returncode != 0 or not shipped.is_file():
            why = (done.stderr.strip().splitlines() or ["no IR written"])[-1]
            self.app.display_warning(f"eleves-cir: the native loop was not made ({why}); the "
                                     f"first run that needs it makes it")
            return
        build_data["force_include"][str(shipped)] = f"{KERNEL.parent.as_posix()}/__pycache__/{NATIVE_IR}"
        self.app.display_info("eleves-cir: the native loop's IR in the wheel")
