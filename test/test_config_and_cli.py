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
