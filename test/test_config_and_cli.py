"""Config checking and the CLI's bad-input contract: one clear line, exit status 2, no traceback."""
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from polibot_sim.cli import main
from polibot_sim.config import DEFAULT_CONFIG, load_config
from polibot_sim.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]


def test_every_config_number_has_a_source():
    cfg = load_config()
    for key in cfg.keys():
        e = cfg.entry(key)
        assert e.source.strip(), key
        assert ("paper" in e.source) or ("assumed" in e.source) or ("derived" in e.source), (key, e.source)


def _write_cfg(tmp_path, mutate):
    doc = yaml.safe_load(DEFAULT_CONFIG.read_text())
    mutate(doc)
    p = tmp_path / "robot.yaml"
    p.write_text(yaml.safe_dump(doc))
    return p


def test_out_of_range_value_names_key_and_range(tmp_path):
    p = _write_cfg(tmp_path, lambda d: d["suspension"].__setitem__("shock_stiffness", {"value": -5.0, "unit": "N/m",
                                                                                     "source": "x"}))
    with pytest.raises(ConfigError) as ei:
        load_config(p)
    msg = str(ei.value)
    assert "suspension.shock_stiffness" in msg and "-5.0" in msg and "allowed 1 .. 1e+07" in msg


def test_malformed_leaf_and_missing_source(tmp_path):
    p = _write_cfg(tmp_path, lambda d: d["track"].__setitem__("initial_tension", 150.0))
    with pytest.raises(ConfigError, match="track.initial_tension.*malformed"):
        load_config(p)
    p = _write_cfg(tmp_path, lambda d: d["track"]["initial_tension"].pop("source"))
    with pytest.raises(ConfigError, match="no 'source'"):
        load_config(p)


def _cli(args):
    r = subprocess.run([sys.executable, "-m", "polibot_sim", *args], capture_output=True, text=True, cwd=ROOT,
                       timeout=120)
    return r.returncode, r.stdout, r.stderr


def test_cli_unknown_scenario_exit_2_one_line():
    rc, out, err = _cli(["scenario", "moon"])
    assert rc == 2
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and "unknown scenario 'moon'" in lines[0] and "bump" in lines[0]
    assert "Traceback" not in err


def test_cli_bad_config_exit_2(tmp_path):
    p = _write_cfg(tmp_path, lambda d: d["contact"].__setitem__("mu_static", {"value": "lots", "unit": "-",
                                                                            "source": "x"}))
    rc, out, err = _cli(["--config", str(p), "static"])
    assert rc == 2 and "contact.mu_static" in err and "not a number" in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1


def test_cli_bad_terrain_exit_2():
    rc, out, err = _cli(["terrain", "iso", "--iso-class", "Z"])
    assert rc == 2 and "class 'Z'" in err and "A..H" in err and len(err.strip().splitlines()) == 1
    rc, out, err = _cli(["terrain", "lava"])
    assert rc == 2 and "unknown terrain 'lava'" in err


def test_cli_bad_speed_in_process(capsys):
    assert main(["scenario", "bump", "--speed", "50", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "speed 50" in err and "allowed" in err


def test_cli_json_not_half_written_on_error(tmp_path):
    out = tmp_path / "x.json"
    assert main(["scenario", "nope", "--json", str(out)]) == 2
    assert not out.exists()


# -- the loader's strictness (issue 14, cause 6) ---------------------------------------------------------
def _cfg_text(tmp_path, text, name="robot.yaml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def _load_error(p) -> str:
    with pytest.raises(ConfigError) as ei:
        load_config(p)
    msg = str(ei.value)
    assert "\n" not in msg and str(p) in msg
    return msg


def test_unknown_key_and_unknown_leaf_field_are_errors(tmp_path):
    text = DEFAULT_CONFIG.read_text()
    p = _cfg_text(tmp_path, text.replace("inertia:\n", "inertia:\n  mas: {value: 97.0, unit: kg, source: assumed}\n", 1))
    assert "unknown config key 'inertia.mas'" in _load_error(p) and "did you mean 'inertia.mass'" in _load_error(p)
    p = _write_cfg(tmp_path, lambda d: d["drive"]["gear_ratio"].__setitem__("note", "x"))
    msg = _load_error(p)
    assert "'drive.gear_ratio' has an unknown field 'note'" in msg and "value, unit, source" in msg
    p = _write_cfg(tmp_path, lambda d: d.__setitem__("weather", {"rain": {"value": 1.0, "unit": "-", "source": "x"}}))
    assert "unknown config key 'weather'" in _load_error(p)


def test_duplicate_key_is_an_error_not_the_last_value(tmp_path):
    text = DEFAULT_CONFIG.read_text()
    p = _cfg_text(tmp_path, text.replace("inertia:\n", "inertia:\n  mass: {value: 50.0, unit: kg, source: assumed}\n", 1))
    msg = _load_error(p)
    assert "'mass' is given twice" in msg and "lines" in msg


def test_wrong_shapes_name_the_key(tmp_path):
    p = _write_cfg(tmp_path, lambda d: d["inertia"]["cog"].__setitem__("value", [0.1, 0.2]))
    assert "'inertia.cog' = [0.1, 0.2] must have 3 elements" in _load_error(p)
    p = _write_cfg(tmp_path, lambda d: d["inertia"]["mass"].__setitem__("value", [97.0, 1.0]))
    assert "'inertia.mass'" in _load_error(p) and "one number" in _load_error(p)
    p = _write_cfg(tmp_path, lambda d: d.__setitem__("effects", 42))
    assert "'effects' = 42 must be a list" in _load_error(p)
    p = _write_cfg(tmp_path, lambda d: d.__setitem__("effects", [{"name": "rolling_resistance",
                                                                   "params": {"c_rr": "lots"}}]))
    assert "'effects[0].params.c_rr' = 'lots' is not a number" in _load_error(p)
    p = _write_cfg(tmp_path, lambda d: d.__setitem__("effects", ["rolling_resistance"]))
    assert "'effects[0]'" in _load_error(p)


def test_binary_file_tags_and_big_exponents(tmp_path):
    p = tmp_path / "blob.yaml"
    p.write_bytes(bytes(range(256)) * 8)
    assert "not a text file" in _load_error(p)
    p = _cfg_text(tmp_path, DEFAULT_CONFIG.read_text() + "\nx: !!python/object/apply:os.system ['true']\n")
    msg = _load_error(p)
    assert "tags are not allowed" in msg and "python/object/apply" in msg and "not valid YAML" not in msg
    # 1e308 is a number (YAML 1.1 alone reads it as a string): out of this key's range, not "not a number"
    text = DEFAULT_CONFIG.read_text().replace("stiffness_K: {value: 2.0e+11", "stiffness_K: {value: 1e308")
    assert "1e308" in text
    p = _cfg_text(tmp_path, text)
    msg = _load_error(p)
    assert "contact.stiffness_K" in msg and "out of range" in msg and "not a number" not in msg
    p.write_text(text.replace("value: 1e308", "value: 1e3"))
    assert load_config(p)["contact.stiffness_K"] == 1000.0
