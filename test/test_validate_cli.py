"""Offline validation end to end: the chain's own error, the bundled bag, bad input."""
import json
import subprocess
import sys
from pathlib import Path

import pytest

from polibot_sim.tools.fieldgen import RUNS, generate
from polibot_sim.validation.validate import validate_bag

ROOT = Path(__file__).resolve().parents[1]


def test_chain_adds_no_error_on_a_bag_without_hidden_effects_or_noise(tmp_path):
    """Bag = the nominal twin itself, noiseless: validating it must give (almost) nothing (issue 4)."""
    p = generate(RUNS["diag_loop"], tmp_path, effects=[], noise=False)
    m = validate_bag(p).metrics
    print({k: round(m[k], 3) for k in ("E", "E_p", "E_psi_deg")})
    assert m["E"] < 1.0 and m["E_p"] < 1.0 and m["E_psi_deg"] < 0.5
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


# -- bad data that reads fine (issue 14, cause 4 and the encoder gap) -----------------------------------------
def _still_bag(path, lat=0.0, lon=0.0, T=3.0):
    """A run whose encoders turn while every fix stays at one place (status OK)."""
    from polibot_sim.bags import FieldBagWriter
    with FieldBagWriter(path) as w:
        for k in range(int(T * 50)):
            t = k / 50
            w.joint_state(t, ["left_sprocket_joint", "right_sprocket_joint"], [5 * t, 5 * t], [5.0, 5.0], [0, 0])
            w.imu(t, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 9.81))
            if k % 5 == 0:
                w.fix("/gps/fix", t, lat, lon, 0.0)
    return path


def test_zero_length_path_is_a_clear_error_exit_2(tmp_path, capsys):
    from polibot_sim.cli import main
    bag = _still_bag(tmp_path / "still")
    out = tmp_path / "v.json"
    assert main(["validate", str(bag), "--json", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "still: the measured path has no length" in err
    assert not out.exists()
    assert main(["diagnose", str(bag), "--effect", "imu_heading_bias", "--workers", "1"]) == 2
    assert "the measured path has no length" in capsys.readouterr().err


def test_a_corrupt_middle_chunk_validates_the_longest_stretch_not_across_the_gap(tmp_path):
    """The asphalt bag with its middle zstd chunk destroyed: a 20 s hole in every stream.  The validation
    keeps to the longest stretch of encoder data (the first chunk's 19.8 s) instead of interpolating the
    drive across the hole, says so, and gives finite metrics."""
    import math
    import shutil

    from mcap.reader import make_reader
    bag = tmp_path / "asphalt_turns"
    shutil.copytree(ROOT / "bags" / "asphalt_turns", bag)
    f = next(bag.glob("*.mcap"))
    with f.open("rb") as fh:
        mid = sorted(make_reader(fh).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)[1]
    data = bytearray(f.read_bytes())
    frame = mid.chunk_start_offset + 9 + 8 + 8 + 8 + 4 + 4 + len("zstd") + 8
    data[frame:frame + 4] = b"\x00\x00\x00\x00"  # no zstd frame magic any more
    f.write_bytes(bytes(data))
    v = validate_bag(bag)
    text = "\n".join(v.notes)
    assert "1 of 3 MCAP chunks corrupt and skipped" in text and "truncated" not in text
    assert "gap(s) longer than 0.5 s" in text and "not interpolated across" in text
    assert 15.0 < v.metrics["duration_s"] < 20.0  # the first chunk's stretch, not 58 s
    assert all(math.isfinite(v.metrics[k]) for k in ("E", "E_p", "E_psi_deg"))


def test_diagnose_repeats_the_readers_truncation_note(tmp_path, capsys):
    from fuzzbags import moving_bag

    from polibot_sim.cli import main
    bag = moving_bag(tmp_path / "run", T=3.0, compress=False)
    f = next(bag.glob("*.mcap"))
    f.write_bytes(f.read_bytes()[:int(f.stat().st_size * 0.9)])
    assert main(["diagnose", str(bag), "--effect", "imu_heading_bias", "--workers", "1"]) == 0
    out = capsys.readouterr().out
    assert any(line.startswith("  bag run: truncated:") and "cut short" in line for line in out.splitlines()), out
