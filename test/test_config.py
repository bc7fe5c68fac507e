"""Parameter-set files: units, ranges, unknown and missing keys give errors naming file and key."""

import pytest
import yaml

from eye_orbit_core import config, units


def seed_data():
    return yaml.safe_load((config.CONFIG_DIR / "seed.yaml").read_text())


def test_seed_set_loads_in_si():
    cfg = config.load("seed")
    m = cfg["muscle"]
    assert (m["mu"], m["alpha"], m["beta"], m["w0"]) == (17.92, 15.0, 1.0, 0.7866)
    assert m["density"] == 1870.0 and cfg["globe"]["density"] == 1270.0
    assert cfg["fat"]["intraconal"]["E"] == 300.0 and cfg["fat"]["intraconal"]["density"] == 1000.0
    assert m["pretension"] == {"LR": 0.08, "MR": 0.08, "SR": 0.08, "IR": 0.08}
    assert cfg["globe"]["radius"] == pytest.approx(0.012)
    assert cfg["dynamics"]["dt"] == pytest.approx(1e-3)


@pytest.mark.parametrize("text,dim,si", [("300 Pa", "pressure", 300.0), ("17.92 kPa", "pressure", 17920.0),
                                         ("80 mN", "force", 0.08), ("1.06 g/cm^3", "density", 1060.0),
                                         ("12 mm", "length", 0.012), ("2.5e-3 Pa s", "viscosity", 2.5e-3),
                                         (0.49, "dimensionless", 0.49), ("1 ms", "time", 1e-3)])
def test_units_convert_to_si(text, dim, si):
    assert units.parse(text, dim) == pytest.approx(si, rel=1e-12)


@pytest.mark.parametrize("path,value,words", [
    (("muscle", "mu"), "17.92", ["muscle.mu", "no unit", "Pa"]),
    (("muscle", "mu"), 17.92, ["muscle.mu", "needs a unit"]),
    (("muscle", "mu"), "17.92 N", ["muscle.mu", "force", "pressure"]),
    (("muscle", "mu"), "17.92 furlongs", ["muscle.mu", "unknown unit"]),
    (("fat", "intraconal", "nu"), 0.6, ["fat.intraconal.nu", "out of range"]),
    (("muscle", "w0"), -0.1, ["muscle.w0", "out of range"]),
    (("muscle", "activation_mapping"), "magic", ["muscle.activation_mapping", "identity"]),
    (("muscle", "pretension", "MR"), "-1 mN", ["muscle.pretension.MR", "out of range"]),
])
def test_bad_values_name_file_and_key(path, value, words):
    d = seed_data()
    node = d
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    with pytest.raises(config.ConfigError) as e:
        config.validate(d, "my.yaml")
    msg = str(e.value)
    assert msg.startswith("my.yaml:")
    for w in words:
        assert w in msg, msg


def test_unknown_and_missing_keys():
    d = seed_data()
    d["globe"]["colour"] = "blue"
    with pytest.raises(config.ConfigError, match=r"unknown key 'globe.colour'.*density, radius"):
        config.validate(d, "f.yaml")
    d = seed_data()
    del d["fat"]["extraconal"]["E"]
    with pytest.raises(config.ConfigError, match=r"f.yaml: missing key 'fat.extraconal.E'"):
        config.validate(d, "f.yaml")
    d = seed_data()
    d["muscle"]["activation_mapping"] = "max_active_stress"
    with pytest.raises(config.ConfigError, match="max_active_stress is required"):
        config.validate(d, "f.yaml")


def test_load_errors(tmp_path):
    with pytest.raises(config.ConfigError, match="unknown parameter set 'nope'; known: .*seed"):
        config.load("nope")
    bad = tmp_path / "bad.yaml"
    bad.write_text("muscle: [unclosed\n")
    with pytest.raises(config.ConfigError, match="not valid YAML"):
        config.load(bad)
    with pytest.raises(config.ConfigError, match="no such file"):
        config.load(tmp_path / "missing.yaml")
