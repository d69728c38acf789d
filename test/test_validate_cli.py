"""Offline validation end to end: the chain's own error, the bundled bag, bad input."""
import json
import subprocess
import sys
from pathlib import Path

import pytest

from polibot_sim.effects import make_effect
from polibot_sim.tools.fieldgen import FIELD_EFFECTS, RUNS, generate
from polibot_sim.validation.validate import validate_bag

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("run", ["shuttle", "circle_r30"])
def test_chain_adds_no_error_on_a_bag_without_hidden_effects_or_noise(tmp_path, run):
    """Bag = the nominal twin itself, noiseless: validating it must give (almost) nothing (issue 4).

    What this checks is the chain (bag writer and reader, the encoder stream resampled into sprocket speeds,
    the start at the first fix with the IMU's heading, the sampling at the fixes), on runs whose dynamics
    do not amplify a difference: straight there and back, and a 65 m circle. What the chain can lose is the
    speed profile between 50 Hz encoder samples, a few mm of path, and the start pose; 0.2 % of the path
    (4 cm on the shuttle, 13 cm on the circle) and 0.2 deg hold that with margin and still catch a speed
    reconstruction off by 1 % (1 % of the path) or a heading at the start off by 0.2 deg. Pivots are not here:
    on them the track-ground model's sensitivity, not the chain, sets the error (issue 10's convergence
    tests); on the diag_loop this bound moved between mujoco 4.0.1 and 4.1.0 (E_psi 0.34 against 0.71 deg).
    """
    p = generate(RUNS[run], tmp_path, effects=[], noise=False)
    m = validate_bag(p).metrics
    print(run, {k: round(m[k], 4) for k in ("E", "E_p", "E_psi_deg")})
    assert m["E"] < 0.2 and m["E_p"] < 0.2 and m["E_psi_deg"] < 0.2
    assert m["samples_excluded_near_origin"] > 0 and m["samples_used"] > 100


def test_bundled_asphalt_bag_shows_errors_of_the_papers_order(tmp_path):
    out = tmp_path / "v.json"
    r = subprocess.run([sys.executable, "-m", "polibot_sim", "validate", str(ROOT / "bags" / "asphalt_turns"),
                        "--json", str(out), "--report", str(tmp_path / "rep")], capture_output=True, text=True,
                       cwd=ROOT, timeout=300)
    assert r.returncode == 0, r.stderr
    print(r.stdout.splitlines()[0])
    m = json.loads(out.read_text())
    for k in ("E", "E_p", "E_psi_deg", "torque_rms_error_Nm", "torque_rms_error_pct", "samples_used",
              "samples_excluded_near_origin"):
        assert k in m
    # paper (asphalt): E 3.25 %, E_p 6.23 %, E_psi 2.30 deg: the hidden effects give errors of that order
    assert m["E"] > 3.25 / 3 and m["E_p"] > 6.23 / 3 and m["E_psi_deg"] > 2.30 / 3
    # The bag is the twin plus known hidden effects (fieldgen.FIELD_EFFECTS["asphalt"]) plus sensor noise.
    # A twin that models them must explain the bag down to the noise: the errors left are those of the
    # GNSS noise (the config's 2 cm per fix, averaged by E, E_p over ~580 fixes) and of the chain itself, a
    # small fraction of the nominal errors. Half is a margin that a twin broken anywhere on the path (drive,
    # contact, sensors, metrics) cannot meet; the nominal errors are several times the fitted ones in the
    # README's loop table.
    true = validate_bag(ROOT / "bags" / "asphalt_turns",
                        effects=[make_effect(n, **p) for n, p in FIELD_EFFECTS["asphalt"]]).metrics
    print({k: (round(m[k], 3), round(true[k], 3)) for k in ("E", "E_p", "E_psi_deg", "torque_rms_error_pct")})
    for k in ("E", "E_p", "E_psi_deg", "torque_rms_error_pct"):
        assert true[k] < 0.5 * m[k], k
    html = (tmp_path / "rep" / "report.html").read_text()
    assert "data:image/png;base64" in html and (tmp_path / "rep" / "history.jsonl").exists()


@pytest.mark.parametrize("kind", ["garbage", "missing", "empty_dir"])
def test_validate_bad_bag_is_one_line_exit_2_nothing_written(tmp_path, kind):
    bag = tmp_path / "bag"
    if kind == "garbage":
        bag.mkdir()
        (bag / "x.mcap").write_bytes(b"\x00not an mcap file at all" * 50)
    elif kind == "empty_dir":
        bag.mkdir()
    out = tmp_path / "v.json"
    rep = tmp_path / "rep"
    r = subprocess.run([sys.executable, "-m", "polibot_sim", "validate", str(bag), "--json", str(out),
                        "--report", str(rep)], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and str(bag) in lines[0] and "Traceback" not in r.stderr
    assert not out.exists() and not (rep / "report.html").exists()
