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
    mas = "inertia:\n  mas: {value: 97.0, unit: kg, source: assumed}\n"
    p = _cfg_text(tmp_path, text.replace("inertia:\n", mas, 1))
    assert "unknown config key 'inertia.mas'" in _load_error(p) and "did you mean 'inertia.mass'" in _load_error(p)
    p = _write_cfg(tmp_path, lambda d: d["drive"]["gear_ratio"].__setitem__("note", "x"))
    msg = _load_error(p)
    assert "'drive.gear_ratio' has an unknown field 'note'" in msg and "value, unit, source" in msg
    p = _write_cfg(tmp_path, lambda d: d.__setitem__("weather", {"rain": {"value": 1.0, "unit": "-", "source": "x"}}))
    assert "unknown config key 'weather'" in _load_error(p)


def test_duplicate_key_is_an_error_not_the_last_value(tmp_path):
    text = DEFAULT_CONFIG.read_text()
    again = "inertia:\n  mass: {value: 50.0, unit: kg, source: assumed}\n"
    p = _cfg_text(tmp_path, text.replace("inertia:\n", again, 1))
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


# -- CLI arguments and output paths (issue 14, causes 5 and 7) ---------------------------------------------
BAG = str(ROOT / "bags" / "asphalt_turns")


def _main(args, capsys):
    """main() in this process: (exit status, stdout, stderr); argparse's own errors exit through SystemExit."""
    try:
        rc = main(args)
    except SystemExit as exc:
        rc = exc.code
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.mark.parametrize("args, expected", [
    (["fit", BAG, "--effect", "warp_drive", "--save", "{tmp}/f.yaml"], "unknown effect 'warp_drive'"),
    (["diagnose", BAG, "--effect", "warp_drive"], "unknown effect 'warp_drive'"),
    (["terrain", "iso", "--seed", "-1"], "'-1' is out of range; expected a seed >= 0"),
    (["terrain", "iso", "--length", "nan"], "'nan' is out of range"),
    (["scenario", "bump", "--cutoff", "nan"], "--cutoff: 'nan' is out of range; expected a bandwidth >= 0 Hz"),
    (["scenario", "bump", "--cutoff", "-5"], "--cutoff: '-5' is out of range"),
    (["scenario", "bump", "--speed", "inf"], "--speed: 'inf' is out of range"),
    (["fit", BAG, "--effect", "rolling_resistance", "--effect", "rolling_resistance", "--save", "{tmp}/f.yaml"],
     "--effect rolling_resistance is given twice"),
    (["diagnose", BAG, "--workers", "0"], "--workers: '0' is out of range; expected at least 1 process"),
    (["diagnose", BAG, "--workers", "-3"], "--workers: '-3' is out of range"),
    (["fit", BAG, "--effect", "rolling_resistance", "--save", "{tmp}/f.yaml", "--check", "{tmp}/MISSING"],
     "MISSING: no such bag"),
    (["scenario"], "give a NAME or --all"),
    (["validate"], "the following arguments are required: bag"),
])
def test_bad_cli_arguments_one_line_exit_2_before_any_work(tmp_path, capsys, args, expected):
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    rc, out, err = _main(args, capsys)
    assert rc == 2 and expected in err, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert "=" not in out and "E " not in out  # no fit, no validation ran before the error
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("option, target", [
    ("--json", "{tmp}"),  # a folder where a file is wanted
    ("--json", "/proc/polibot_out.json"),  # a place nothing can be created in
    ("--report", "{tmp}/file.txt"),  # a file where a folder is wanted
    ("--report", "{tmp}/file.txt/sub"),  # under a file
    ("--json", "/proc/1/nope/out.json"),
])
def test_unwritable_outputs_fail_before_the_run(tmp_path, capsys, option, target):
    (tmp_path / "file.txt").write_text("x")
    target = target.replace("{tmp}", str(tmp_path))
    rc, out, err = _main(["validate", BAG, option, target], capsys)
    assert rc == 2 and option in err and target in err, err
    assert len(err.strip().splitlines()) == 1 and out == ""  # nothing validated
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file.txt"]


def test_a_failed_report_leaves_no_temporary_and_no_history(tmp_path):
    """A disk that fills during the report (a file-size limit in the child: writes past 64 kB fail with
    EFBIG, as on a full disk): one line, exit 2, no *.tmp, and history.jsonl not appended."""
    from fuzzbags import moving_bag
    bag = moving_bag(tmp_path / "run", T=2.5)
    rep, js = tmp_path / "rep", tmp_path / "out.json"
    code = ("import resource, signal, sys; signal.signal(signal.SIGXFSZ, signal.SIG_IGN); "
            "resource.setrlimit(resource.RLIMIT_FSIZE, (65536, 65536)); "
            "from polibot_sim.cli import main; sys.exit(main(sys.argv[1:]))")
    r = subprocess.run([sys.executable, "-c", code, "validate", str(bag), "--report", str(rep), "--json", str(js)],
                       capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr and "polibot-sim: error:" in lines[0]
    assert not (rep / "history.jsonl").exists() and not (rep / "report.html").exists() and not js.exists()
    left = [p for p in tmp_path.rglob("*") if p.name.endswith(".tmp") or "tmp" in p.name]
    assert left == []
