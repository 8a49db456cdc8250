"""Units: parse unit expressions (``[V*s/rad]``) and number suffixes (``10mH``, ``2meg``).

Rule for numbers (documented in the README):

* A literal may end in letters: an optional SI prefix then an optional unit word.
  Prefixes: ``f p n u m k meg g t`` (``meg`` in any case, the others lowercase or upper case,
  except that a bare ``M`` is refused: SPICE reads it as milli, most people as mega).
  A bare prefix is always a prefix: ``1m`` is 1e-3, ``1f`` is 1e-15.
* A unit word (``10mH``, ``12V``, ``1.5kohm``) is allowed only as the whole value of a parameter
  that declares a unit, and must have that unit's dimension; the value is converted to the declared
  unit's scale.  A unit word anywhere else, or on a parameter without a unit, is an error: it is
  never silently dropped.

Dimensions are vectors over (m, kg, s, A, K, mol, cd); radians are dimensionless as in SI.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

PREFIXES = {"f": 1e-15, "p": 1e-12, "n": 1e-9, "u": 1e-6, "µ": 1e-6, "m": 1e-3, "k": 1e3,
            "K": 1e3, "meg": 1e6, "g": 1e9, "G": 1e9, "t": 1e12, "T": 1e12}

_D = {"m": 0, "kg": 1, "s": 2, "A": 3, "K": 4, "mol": 5, "cd": 6}


def _dim(**powers: int) -> tuple[int, ...]:
    v = [0] * 7
    for k, p in powers.items():
        v[_D[k]] = p
    return tuple(v)


# unit word -> (scale to SI, dimension)
UNITS: dict[str, tuple[float, tuple[int, ...]]] = {
    "1": (1.0, _dim()), "rad": (1.0, _dim()), "deg": (math.pi / 180, _dim()),
    "rev": (2 * math.pi, _dim()), "rpm": (2 * math.pi / 60, _dim(s=-1)), "pct": (0.01, _dim()),
    "m": (1.0, _dim(m=1)), "km": (1e3, _dim(m=1)), "mm": (1e-3, _dim(m=1)),
    "kg": (1.0, _dim(kg=1)), "s": (1.0, _dim(s=1)), "min": (60.0, _dim(s=1)),
    "h": (3600.0, _dim(s=1)), "Hz": (1.0, _dim(s=-1)),
    "A": (1.0, _dim(A=1)), "K": (1.0, _dim(K=1)), "mol": (1.0, _dim(mol=1)),
    "N": (1.0, _dim(kg=1, m=1, s=-2)), "J": (1.0, _dim(kg=1, m=2, s=-2)),
    "W": (1.0, _dim(kg=1, m=2, s=-3)), "Wh": (3600.0, _dim(kg=1, m=2, s=-2)),
    "V": (1.0, _dim(kg=1, m=2, s=-3, A=-1)), "C": (1.0, _dim(A=1, s=1)),
    "Ah": (3600.0, _dim(A=1, s=1)),
    "ohm": (1.0, _dim(kg=1, m=2, s=-3, A=-2)), "Ohm": (1.0, _dim(kg=1, m=2, s=-3, A=-2)),
    "Ω": (1.0, _dim(kg=1, m=2, s=-3, A=-2)), "S": (1.0, _dim(kg=-1, m=-2, s=3, A=2)),
    "F": (1.0, _dim(kg=-1, m=-2, s=4, A=2)), "H": (1.0, _dim(kg=1, m=2, s=-2, A=-2)),
    "Wb": (1.0, _dim(kg=1, m=2, s=-2, A=-1)), "T": (1.0, _dim(kg=1, s=-2, A=-1)),
    "Pa": (1.0, _dim(kg=1, m=-1, s=-2)), "g": (1e-3, _dim(kg=1)),
}
TABLE_UNIT = "table"  # a parameter that names a time table rather than holding a number


class UnitError(ValueError):
    pass


@dataclass(frozen=True)
class Unit:
    """A parsed unit: its text, scale to SI and dimension."""

    text: str
    scale: float
    dim: tuple[int, ...]


_TOKEN = re.compile(r"\s*(?:(?P<num>\d+(?:\.\d*)?)|(?P<word>[A-Za-zµΩ_][A-Za-z0-9µΩ_]*)|(?P<op>[*/^()·.]))")


def parse_unit(text: str) -> Unit:
    """Parse a unit expression such as ``V*s/rad``, ``kg*m^2`` or ``N·m``."""
    text = text.strip()
    if text == TABLE_UNIT:
        return Unit(text, 1.0, _dim())
    pos = 0
    tokens: list[tuple[str, str]] = []
    while pos < len(text):
        m = _TOKEN.match(text, pos)
        if not m or m.end() == pos:
            raise UnitError(f"cannot read unit '{text}' at '{text[pos:]}'")
        pos = m.end()
        kind = m.lastgroup or ""
        tokens.append((kind, m.group(kind)))
    scale, dim, rest = _unit_product(tokens, text)
    if rest:
        raise UnitError(f"cannot read unit '{text}'")
    return Unit(text, scale, dim)


def _unit_product(tokens, text):
    scale, dim, tokens = _unit_factor(tokens, text)
    while tokens and tokens[0][1] in ("*", "/", "·", "."):
        op = tokens[0][1]
        s2, d2, tokens = _unit_factor(tokens[1:], text)
        if op == "/":
            scale, dim = scale / s2, tuple(a - b for a, b in zip(dim, d2))
        else:
            scale, dim = scale * s2, tuple(a + b for a, b in zip(dim, d2))
    return scale, dim, tokens


def _unit_factor(tokens, text):
    if not tokens:
        raise UnitError(f"unit '{text}' ends early")
    kind, val = tokens[0]
    tokens = tokens[1:]
    if val == "(":
        scale, dim, tokens = _unit_product(tokens, text)
        if not tokens or tokens[0][1] != ")":
            raise UnitError(f"unbalanced brackets in unit '{text}'")
        tokens = tokens[1:]
    elif kind == "num" and val == "1":
        scale, dim = 1.0, _dim()
    elif kind == "word":
        scale, dim = word_unit(val)
    else:
        raise UnitError(f"cannot read unit '{text}' at '{val}'")
    if tokens and tokens[0][1] == "^":
        if len(tokens) < 2:
            raise UnitError(f"unit '{text}' ends early")
        sign = 1
        if tokens[1][1] == "-":  # pragma: no cover - '-' is not tokenised
            sign, tokens = -1, tokens[1:]
        if tokens[1][0] != "num":
            raise UnitError(f"exponent in unit '{text}' must be a number")
        p = sign * int(float(tokens[1][1]))
        scale, dim = scale ** p, tuple(d * p for d in dim)
        tokens = tokens[2:]
    return scale, dim, tokens


def word_unit(word: str) -> tuple[float, tuple[int, ...]]:
    """Scale and dimension of one unit word, with an optional SI prefix (``mH``, ``kohm``)."""
    if word in UNITS:
        return UNITS[word]
    for pre in sorted(PREFIXES, key=len, reverse=True):
        if word.startswith(pre) and word[len(pre):] in UNITS:
            s, d = UNITS[word[len(pre):]]
            return PREFIXES[pre] * s, d
    raise UnitError(f"unknown unit '{word}'")


def split_suffix(suffix: str) -> tuple[float, str | None]:
    """Split the letters after a number into (prefix multiplier, unit word or None)."""
    if not suffix:
        return 1.0, None
    if suffix == "M":
        raise UnitError("'M' is ambiguous (SPICE reads it as milli): write 'meg' for 1e6 or "
                        "'m' for 1e-3")
    if suffix.lower() == "meg":
        return 1e6, None
    if suffix in PREFIXES:
        return PREFIXES[suffix], None
    if suffix.lower().startswith("meg") and suffix[3:] in UNITS:
        return 1e6, suffix[3:]
    if suffix in UNITS:
        return 1.0, suffix
    if suffix[0] in PREFIXES and suffix[1:] in UNITS:
        return PREFIXES[suffix[0]], suffix[1:]
    if suffix[0] == "M" and suffix[1:] in UNITS:
        raise UnitError(f"'{suffix}' is ambiguous: write 'meg{suffix[1:]}' for mega or "
                        f"'m{suffix[1:]}' for milli")
    raise UnitError(f"unknown suffix '{suffix}' (SI prefixes: f p n u m k meg g t; "
                    "a unit word may follow)")


def convert(value: float, word: str, declared: str | None) -> float:
    """Convert ``value`` written with unit word ``word`` to the declared unit, checking dimensions."""
    if declared is None:
        raise UnitError(f"unit '{word}' given, but the parameter declares no unit; declare it "
                        f"(for instance [{word}]) or drop the unit word")
    ws, wd = word_unit(word)
    du = parse_unit(declared)
    if wd != du.dim:
        raise UnitError(f"unit '{word}' does not match the parameter's unit [{declared}]")
    return value * ws / du.scale
