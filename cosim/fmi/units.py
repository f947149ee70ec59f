"""Unit names as FMI and SSP write them ("m/s2", "N.m/(rad.s)", "mm", "deg"), as SI
base-unit exponents and a factor: value_SI = factor * value + offset.

SSP 1.0 defines a unit by its exponents of kg, m, s, A, K, mol, cd and rad
(``ssc:BaseUnit``); a connection between connectors of one dimension but other
units converts linearly.  ``cosim export-ssp`` writes the units of its connectors
this way, and ``cosim.files.ssp`` converts on connections with it.
"""
import math
import re
from dataclasses import dataclass

#: The SI base units of SSP's ssc:BaseUnit, in its order.
BASE = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")


@dataclass(frozen=True)
class Unit:
    """A unit: its exponents of ``BASE`` and ``value_SI = factor * value + offset``."""

    exponents: tuple
    factor: float = 1.0
    offset: float = 0.0

    def converts_to(self, other):
        """(gain, bias) with value_other = gain * value_self + bias; None if the dimensions
        differ."""
        if self.exponents != other.exponents:
            return None
        gain = self.factor / other.factor
        return gain, (self.offset - other.offset) / other.factor


def _base(**exponents):
    return tuple(exponents.get(b, 0) for b in BASE)


#: Symbols (no prefix) as (exponents, factor).  "g" is the gram; the standard
#: acceleration of gravity, as accelerometers report it, is "gn".
_SYMBOLS = {
    "1": (_base(), 1.0), "kg": (_base(kg=1), 1.0), "g": (_base(kg=1), 1e-3),
    "m": (_base(m=1), 1.0), "s": (_base(s=1), 1.0), "A": (_base(A=1), 1.0),
    "K": (_base(K=1), 1.0), "mol": (_base(mol=1), 1.0), "cd": (_base(cd=1), 1.0),
    "rad": (_base(rad=1), 1.0), "deg": (_base(rad=1), math.pi / 180.0),
    "N": (_base(kg=1, m=1, s=-2), 1.0), "Hz": (_base(s=-1), 1.0),
    "J": (_base(kg=1, m=2, s=-2), 1.0), "W": (_base(kg=1, m=2, s=-3), 1.0),
    "V": (_base(kg=1, m=2, s=-3, A=-1), 1.0), "Pa": (_base(kg=1, m=-1, s=-2), 1.0),
    "min": (_base(s=1), 60.0), "h": (_base(s=1), 3600.0),
    "gn": (_base(m=1, s=-2), 9.80665),
}
_PREFIXES = {"k": 1e3, "c": 1e-2, "m": 1e-3, "u": 1e-6, "µ": 1e-6, "n": 1e-9}
_FACTOR = re.compile(r"^([A-Za-zµ]+|1)(-?\d+)?$")


def parse(name):
    """The Unit of an FMI/SSP unit name, or None when it cannot be read (then no
    conversion is made with it).

    Grammar: factors joined by "." (product) and "/" (quotient, one level), each a
    symbol with an optional prefix and integer exponent ("s2", "m-1"); one pair of
    parentheses after "/" groups a product ("N.m/(rad.s)").
    """
    if not isinstance(name, str) or not name.strip():
        return None
    numerator, _, denominator = name.strip().partition("/")
    if "/" in denominator:
        return None
    up = _product(numerator)
    down = _product(denominator.removeprefix("(").removesuffix(")")) if denominator else \
        (_base(), 1.0)
    if up is None or down is None:
        return None
    exponents = tuple(a - b for a, b in zip(up[0], down[0]))
    return Unit(exponents, up[1] / down[1])


def _product(text):
    exponents, factor = [0] * len(BASE), 1.0
    for part in text.split("."):
        symbol = _symbol(part)
        if symbol is None:
            return None
        for i, e in enumerate(symbol[0]):
            exponents[i] += e
        factor *= symbol[1]
    return tuple(exponents), factor


def _symbol(text):
    """(exponents, factor) of one factor such as "s2", "mm", "deg"."""
    match = _FACTOR.match(text)
    if not match:
        return None
    name, power = match.group(1), int(match.group(2) or 1)
    if name in _SYMBOLS:
        exponents, factor = _SYMBOLS[name]
    elif name[0] in _PREFIXES and name[1:] in _SYMBOLS and name[1:] not in ("kg", "1"):
        exponents, factor = _SYMBOLS[name[1:]]
        factor *= _PREFIXES[name[0]]
    else:
        return None
    return tuple(e * power for e in exponents), factor ** power
