"""Where the grammar and the component library live, in a checkout and in an installed wheel."""

from __future__ import annotations

from pathlib import Path

_PKG = Path(__file__).resolve().parent


def _first(*candidates: Path) -> Path:
    for c in candidates:
        if c.exists():
            return c
    return candidates[0]


def grammar_dir() -> Path:
    """``grammar/`` of the checkout, or its copy inside the installed package."""
    return _first(_PKG / "_data" / "grammar", _PKG.parent / "grammar")


def library_dir() -> Path:
    """``netlists/lib`` of the checkout, or its copy inside the installed package."""
    return _first(_PKG / "_data" / "lib", _PKG.parent / "netlists" / "lib")
