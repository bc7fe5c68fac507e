"""Parameter sets (config/*.yaml): loaded, checked against a schema, converted to SI.

Every leaf has a dimension and an allowed range; unknown keys, missing keys,
wrong units and out-of-range values raise ConfigError naming the file and the key.
Quantities with units are written "300 Pa", "80 mN", "1.06 g/cm^3" (see units.py).
"""
from importlib import resources
from pathlib import Path

import yaml

from . import units
from .activation import TAU_MAX, TAU_MIN

# The parameter sets are package data, found the same way in every install (editable, pip, colcon
# with or without --symlink-install). config/ at the repo root is the one place they are edited;
# eye_orbit_core/data/config is a symlink to it, so an in-place install reads config/ itself and a
# build copies the files through the link into the package (docs/setup.md, "Package data").
CONFIG_DIR = resources.files(__package__) / "data" / "config"


class ConfigError(ValueError):
    pass


def Q(dimension, lo, hi, lo_open=False):
    """A leaf: a quantity of `dimension` in [lo, hi] (lo excluded if lo_open)."""
    return ("quantity", dimension, lo, hi, lo_open)


MAPPINGS = ("identity", "max_active_stress", "hill")

_TISSUE = {
    "E": Q("pressure", 0.0, 1e9, True),
    "nu": Q("dimensionless", 0.0, 0.49999, True),
    "density": Q("density", 100.0, 5000.0),
    "viscosity": Q("viscosity", 0.0, 1e4),
}

SCHEMA = {
    "parameter_set": ("string",),
    "description": ("string",),
    "muscle": {
        "mu": Q("pressure", 0.0, 1e7, True),
        "alpha": Q("dimensionless", 0.0, 100.0, True),
        "beta": Q("dimensionless", 0.0, 100.0, True),
        "w0": Q("dimensionless", 0.0, 1.0),
        "kappa": Q("dimensionless", 0.0, 1e8, True),
        "density": Q("density", 100.0, 5000.0),
        "viscosity": Q("viscosity", 0.0, 1e4),
        "activation_mapping": ("choice", MAPPINGS),
        "max_active_stress": Q("pressure", 0.0, 1e8, True),
        "force_length_width": Q("dimensionless", 0.0, 10.0, True),
        "optimal_stretch": Q("dimensionless", 0.3, 3.0),
        "max_shortening_rate": Q("rate", 0.0, 1e3),
        "pretension": ("per_muscle", Q("force", 0.0, 2.0)),
    },
    "fat": {"intraconal": _TISSUE, "extraconal": _TISSUE},
    "contact": _TISSUE,
    "globe": {
        "density": Q("density", 100.0, 5000.0),
        "radius": Q("length", 0.005, 0.02),
        "retraction_stiffness": Q("stiffness", 0.0, 1e6),
    },
    # the oblique cables of the six-muscle models (obliques.py); four-recti models ignore it
    "obliques": {"pretension": ("per_muscle", Q("force", 0.0, 2.0))},
    "dynamics": {
        "mass_damping": Q("rate", 0.0, 1e4),
        "rho_inf": Q("dimensionless", 0.0, 1.0),
        "dt": Q("time", 1e-6, 0.1, True),
    },
    # time constants of the excitation -> activation filter (activation.py); absent or null: none.
    # An input filter, not part of the FE model: the model hash leaves it out (simulation.model_hash)
    "activation_dynamics": {
        "tau_activation": Q("time", TAU_MIN, TAU_MAX),
        "tau_deactivation": Q("time", TAU_MIN, TAU_MAX),
    },
}

OPTIONAL = {("muscle", "max_active_stress"), ("muscle", "force_length_width"), ("muscle", "optimal_stretch"),
            ("muscle", "max_shortening_rate"),
            ("description",), ("globe", "retraction_stiffness"), ("obliques",), ("activation_dynamics",)}
OBLIQUE_NAMES = ("SO", "IO")
NULLABLE = {("activation_dynamics",)}  # optional mappings that may also be written `null` (= absent)
HILL_KEYS = ("max_active_stress", "force_length_width", "optimal_stretch")  # max_shortening_rate optional


def _check(node, schema, path, where):
    out = {}
    if not isinstance(node, dict):
        raise ConfigError(f"{where}: {'.'.join(path) or 'top level'} must be a mapping, got {node!r}")
    for key in node:
        if key not in schema:
            raise ConfigError(f"{where}: unknown key {'.'.join(path + (key,))!r}; allowed here: "
                              f"{', '.join(sorted(schema))}")
    for key, sub in schema.items():
        kpath = path + (key,)
        name = ".".join(kpath)
        if key not in node:
            if kpath in OPTIONAL:
                continue
            raise ConfigError(f"{where}: missing key {name!r}")
        value = node[key]
        if value is None and kpath in NULLABLE:
            continue
        if isinstance(sub, dict):
            out[key] = _check(value, sub, kpath, where)
        elif sub[0] == "string":
            if not isinstance(value, str):
                raise ConfigError(f"{where}: {name} must be a string, got {value!r}")
            out[key] = value
        elif sub[0] == "choice":
            if value not in sub[1]:
                raise ConfigError(f"{where}: {name} must be one of {', '.join(sub[1])}, got {value!r}")
            out[key] = value
        elif sub[0] == "per_muscle":
            if not isinstance(value, dict) or not value:
                raise ConfigError(f"{where}: {name} must map muscle names to values, got {value!r}")
            out[key] = {m: _leaf(v, sub[1], f"{name}.{m}", where) for m, v in value.items()}
        else:
            out[key] = _leaf(value, sub, name, where)
    return out


def _leaf(value, spec, name, where):
    _, dim, lo, hi, lo_open = spec
    try:
        x = units.parse(value, dim)
    except ValueError as e:
        raise ConfigError(f"{where}: {name}: {e}") from None
    if (x <= lo if lo_open else x < lo) or x > hi:
        lo_s = f"({lo:g}" if lo_open else f"[{lo:g}"
        raise ConfigError(f"{where}: {name} = {value!r} is out of range {lo_s}, {hi:g}] (SI units)")
    return x


def validate(data, where="<config>"):
    """Check a parsed config mapping; returns it with every quantity in SI."""
    cfg = _check(data, SCHEMA, (), where)
    m = cfg["muscle"]
    if m["activation_mapping"] == "max_active_stress" and "max_active_stress" not in m:
        raise ConfigError(f"{where}: muscle.max_active_stress is required with activation_mapping "
                          "max_active_stress")
    if m["activation_mapping"] == "hill":
        missing = [k for k in HILL_KEYS if k not in m]
        if missing:
            raise ConfigError(f"{where}: activation_mapping hill needs muscle.{', muscle.'.join(missing)}")
    else:
        extra = [k for k in HILL_KEYS[1:] + ("max_shortening_rate",) if k in m]
        if extra:
            raise ConfigError(f"{where}: muscle.{', muscle.'.join(extra)} only apply with activation_mapping hill")
    if "obliques" in cfg:
        names = set(cfg["obliques"]["pretension"])
        if names != set(OBLIQUE_NAMES):
            raise ConfigError(f"{where}: obliques.pretension must give SO and IO, got {', '.join(sorted(names))}")
    return cfg


def known_sets():
    """Names of the shipped parameter sets (CONFIG_DIR/*.yaml)."""
    if not CONFIG_DIR.is_dir():
        return []
    return sorted(f.name[:-len(".yaml")] for f in CONFIG_DIR.iterdir() if f.name.endswith(".yaml"))


def load(name_or_path):
    """A parameter set by name (config/<name>.yaml, shipped as package data) or by path."""
    p = Path(name_or_path)
    if not p.suffix:
        p = CONFIG_DIR / f"{name_or_path}.yaml"
        if not p.is_file():
            known = ", ".join(known_sets()) or f"none (no *.yaml in {CONFIG_DIR}: a broken install?)"
            raise ConfigError(f"unknown parameter set {name_or_path!r}; known: {known}")
    if not p.is_file():
        raise ConfigError(f"{p}: no such file")
    try:
        data = yaml.safe_load(p.read_text())
    except yaml.YAMLError as e:
        raise ConfigError(f"{p}: not valid YAML ({e})") from None
    return validate(data, str(p))
