"""Quantities with units in configuration files: "300 Pa", "17.92 kPa", "1.06 g/cm^3".

Only what the project's YAML needs: a value is converted to SI for one expected
dimension, and a wrong or missing unit is an error that says what was expected.
"""
import re

# unit -> (dimension, factor to SI)
UNITS = {
    "Pa": ("pressure", 1.0), "kPa": ("pressure", 1e3), "MPa": ("pressure", 1e6),
    "N": ("force", 1.0), "mN": ("force", 1e-3), "gf": ("force", 9.80665e-3),
    "m": ("length", 1.0), "mm": ("length", 1e-3), "cm": ("length", 1e-2),
    "m^2": ("area", 1.0), "mm^2": ("area", 1e-6),
    "kg/m^3": ("density", 1.0), "g/cm^3": ("density", 1e3),
    "kg": ("mass", 1.0), "g": ("mass", 1e-3),
    "Pa s": ("viscosity", 1.0), "Pa*s": ("viscosity", 1.0),
    "1/s": ("rate", 1.0),
    "N/m": ("stiffness", 1.0), "mN/mm": ("stiffness", 1.0),
    "s": ("time", 1.0), "ms": ("time", 1e-3),
    "deg": ("angle", 3.141592653589793 / 180.0), "rad": ("angle", 1.0),
    "-": ("dimensionless", 1.0), "": ("dimensionless", 1.0),
}

DIMENSION_UNITS = {}
for _u, (_d, _f) in UNITS.items():
    if _u:
        DIMENSION_UNITS.setdefault(_d, []).append(_u)

_PATTERN = re.compile(r"^\s*([-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?)\s*(.*?)\s*$")


def parse(value, dimension):
    """Return the SI value of `value` (a number for dimensionless, else "NUMBER UNIT").

    Raises ValueError naming the expected units.
    """
    if isinstance(value, bool):
        raise ValueError(f"expected a {dimension} quantity, got {value!r}")
    if isinstance(value, (int, float)):
        if dimension == "dimensionless":
            return float(value)
        raise ValueError(f"a {dimension} needs a unit, e.g. '{value} {DIMENSION_UNITS[dimension][0]}' "
                         f"(units: {', '.join(DIMENSION_UNITS[dimension])})")
    if not isinstance(value, str):
        raise ValueError(f"expected a {dimension} quantity such as '1 {DIMENSION_UNITS[dimension][0]}', got {value!r}")
    m = _PATTERN.match(value)
    if not m:
        raise ValueError(f"cannot read {value!r} as NUMBER UNIT")
    unit = m.group(4)
    if unit == "" and dimension != "dimensionless":
        raise ValueError(f"{value!r} has no unit; a {dimension} needs one of {', '.join(DIMENSION_UNITS[dimension])}")
    if unit not in UNITS:
        raise ValueError(f"unknown unit {unit!r} in {value!r}; {dimension} units are "
                         f"{', '.join(DIMENSION_UNITS[dimension])}")
    dim, factor = UNITS[unit]
    if dim != dimension:
        raise ValueError(f"{value!r} is a {dim}, expected a {dimension} "
                         f"(units: {', '.join(DIMENSION_UNITS[dimension])})")
    return float(m.group(1)) * factor
