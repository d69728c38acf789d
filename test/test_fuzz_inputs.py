"""Hostile inputs, generated (issue 14): damaged bags, configs and command lines, seeded so every run checks
the same cases and a failure is reproduced by its test id.

The property, for every case: exit status 2 with one ``polibot-sim: error: ...`` line and no traceback;
or exit 0 with finite metrics (no NaN in the JSON), no numpy overflow warning, and every message of an
expected topic either used or counted as dropped; and in both cases nothing half-written (no ``*.tmp``
left, no JSON after an error).

Families and counts are in :data:`N` (bags: byte runs in chunks or pages, truncation points, stamps
shuffled, duplicated, zeroed or on another clock, NaN/inf/1e300 fields, wrong message types; configs; CLI
arguments).  The node family (hostile Twist and PWM, parameters, reset bursts) is not here: it needs a ROS
graph and lives with the node tests.  Bags are 2.5 s long so that a validation takes well under a second;
the cases run ``main()`` in this process (stderr captured), and a few run the real executable.
"""
import collections
import json
import math
import random
import re
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import pytest
import yaml
from fuzzbags import FIELDS, events, moving_bag, write_events

from polibot_sim.cli import main
from polibot_sim.config import DEFAULT_CONFIG, LIMITS

pytestmark = pytest.mark.fuzz
ROOT = Path(__file__).resolve().parents[1]
SEED = 20261215
N = {"bytes": 36, "truncate": 24, "stamps": 24, "values": 30, "types": 8, "config": 60, "cli": 50, "process": 4}
HOSTILE_FLOATS = [math.nan, math.inf, -math.inf, 1e300, -1e300, 2.9e215, 1e30, -0.0, 5e-324]


OUTCOMES: collections.Counter = collections.Counter()  # (family, 'ok' | 'error') -> cases


def _rng(family: str, i: int) -> random.Random:
    return random.Random(f"{SEED}-{family}-{i}")


def tally() -> str:
    """One line: exit 0 / exit 2 cases per family (conftest's terminal summary prints it)."""
    fams = sorted({f for f, _ in OUTCOMES})
    return "fuzz cases (exit 0 / exit 2): " + ", ".join(f"{f} {OUTCOMES[(f, 'ok')]}/{OUTCOMES[(f, 'error')]}"
                                                        for f in fams)


def _family(request) -> str:
    return request.node.originalname.removeprefix("test_")


# -- running a case and checking the property ----------------------------------------------------------------
def run_main(args, capsys):
    """main() in this process: (status, stdout, stderr, numpy RuntimeWarnings)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            rc = main([str(a) for a in args])
        except SystemExit as exc:  # argparse's own exits
            rc = exc.code
    out, err = capsys.readouterr()
    return rc, out, err, [w for w in caught if issubclass(w.category, RuntimeWarning)]


def _dropped_total(text: str) -> int:
    m = re.search(r"; dropped ([^;]+)", text)
    return sum(int(x.split()[0]) for x in m.group(1).split(", ")) if m else 0


def check(rc, out, err, rt_warnings, workdir: Path, json_path: Path | None = None, family: str = "") -> str:
    label = _check(rc, out, err, rt_warnings, workdir, json_path)
    OUTCOMES[(family, label)] += 1
    return label


def _check(rc, out, err, rt_warnings, workdir: Path, json_path: Path | None) -> str:
    assert "Traceback" not in err and "Traceback" not in out
    left = [p for p in workdir.rglob("*") if p.name.endswith(".tmp") or ".tmp" in p.name]
    assert left == [], left
    if rc == 2:
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("polibot-sim: error: "), err
        assert json_path is None or not json_path.exists()
        return "error"
    assert rc == 0, (rc, err)
    assert not rt_warnings, [str(w.message) for w in rt_warnings]
    if json_path is not None:
        m = json.loads(json_path.read_text())
        for k in ("E", "E_p", "E_psi_deg"):
            assert isinstance(m[k], float) and math.isfinite(m[k]), (k, m[k])
        assert all(v is not None for v in m.values()), {k for k, v in m.items() if v is None}  # None = NaN
    for line in out.splitlines():  # every message of an expected topic: used or counted as dropped
        if (u := re.match(r"\s+bag:\s+(/\S+): (\d+) of (\d+) used(.*)$", line)):
            assert int(u.group(2)) + _dropped_total(u.group(4)) == int(u.group(3)), line
    return "ok"


def validate_case(bag: Path, workdir: Path, capsys, family: str) -> str:
    js = workdir / "out.json"
    return check(*run_main(["validate", bag, "--json", js], capsys), workdir, js, family)


# -- the damaged-bag family ----------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def base_bags(tmp_path_factory):
    d = tmp_path_factory.mktemp("base")
    return {"mcap_zstd": moving_bag(d / "zstd"), "mcap_raw": moving_bag(d / "raw", compress=False),
            "sqlite3": moving_bag(d / "sq", storage="sqlite3")}


def _storage_file(bag: Path) -> Path:
    return next(p for p in bag.iterdir() if p.suffix in (".mcap", ".db3"))


def _chunks(f: Path) -> list[tuple[int, int]]:
    from mcap.reader import make_reader
    with f.open("rb") as fh:
        return [(c.chunk_start_offset, c.chunk_length) for c in make_reader(fh).get_summary().chunk_indexes]


def _copy(base: Path, workdir: Path) -> Path:
    bag = workdir / base.name
    shutil.copytree(base, bag)
    return bag


@pytest.mark.parametrize("i", range(N["bytes"]))
def test_random_byte_runs_in_chunks_or_pages(request, tmp_path, capsys, base_bags, i):
    r = _rng("bytes", i)
    kind = ["mcap_zstd", "mcap_raw", "sqlite3"][i % 3]
    bag = _copy(base_bags[kind], tmp_path)
    f = _storage_file(bag)
    data = bytearray(f.read_bytes())
    spans = _chunks(f) if kind.startswith("mcap") and r.random() < 0.8 else [(0, len(data))]
    for _ in range(r.randint(1, 3)):
        start, length = r.choice(spans)
        n = r.randint(1, 128)
        at = r.randrange(start, max(start + 1, start + length - n))
        data[at:at + n] = r.randbytes(n)
    f.write_bytes(bytes(data))
    validate_case(bag, tmp_path, capsys, _family(request))


@pytest.mark.parametrize("i", range(N["truncate"]))
def test_truncation_points(request, tmp_path, capsys, base_bags, i):
    r = _rng("truncate", i)
    kind = ["mcap_zstd", "mcap_raw", "sqlite3"][i % 3]
    bag = _copy(base_bags[kind], tmp_path)
    f = _storage_file(bag)
    data = f.read_bytes()
    f.write_bytes(data[:int(len(data) * r.uniform(0.02, 0.995))])
    if r.random() < 0.3:
        (bag / "metadata.yaml").unlink()  # the recorder was killed: no metadata either
    validate_case(bag, tmp_path, capsys, _family(request))


def _stamp_damage(r: random.Random, evs):
    stream = r.choice(list(FIELDS))
    idx = [k for k, e in enumerate(evs) if e.stream == stream]
    how = r.choice(["shuffle", "duplicate", "zero", "other_clock", "drifting_clock", "recorded_shuffled"])
    pick = r.sample(idx, min(len(idx), r.randint(2, 20)))
    if how == "shuffle":
        ts = [evs[k].t for k in pick]
        r.shuffle(ts)
        for k, t in zip(pick, ts):
            evs[k].t_record, evs[k].t = evs[k].t, t
    elif how == "duplicate":
        for k in pick:
            j = idx[max(idx.index(k) - 1, 0)]
            evs[k].t_record, evs[k].t = evs[k].t, evs[j].t
    elif how == "zero":
        for k in pick:
            evs[k].t_record, evs[k].t = evs[k].t, 0.0
    elif how == "recorded_shuffled":  # stamps right, recorded out of order (jitter in the recorder)
        for k in idx:
            evs[k].t_record = evs[k].t + r.uniform(0.0, 0.05)
    else:
        shift = r.choice([1.7e9, 5000.0, 1.7e9 + 0.5])
        for k in idx:
            e = evs[k]
            e.t_record = e.t * (3.0 if how == "drifting_clock" else 1.0)
            e.t = e.t + shift
    return f"{how} {stream}"


@pytest.mark.parametrize("i", range(N["stamps"]))
def test_stamps_shuffled_duplicated_or_on_another_clock(request, tmp_path, capsys, i):
    r = _rng("stamps", i)
    evs = events()
    _stamp_damage(r, evs)
    bag = write_events(tmp_path / "bag", evs, storage=r.choice(["mcap", "sqlite3"]))
    validate_case(bag, tmp_path, capsys, _family(request))


@pytest.mark.parametrize("i", range(N["values"]))
def test_nan_inf_and_huge_fields(request, tmp_path, capsys, i):
    r = _rng("values", i)
    evs = events()
    for _ in range(r.randint(1, 6)):
        e = r.choice(evs)
        name = r.choice(FIELDS[e.stream])
        x = r.choice(HOSTILE_FLOATS)
        if e.stream == "battery" and abs(x) > 3e38:  # BatteryState's fields are float32: that is inf there
            x = math.copysign(math.inf, x)
        if isinstance(e.values[name], list):
            e.values[name][r.randrange(len(e.values[name]))] = x
        else:
            e.values[name] = x
    if i % 10 == 9:  # a whole stream broken the same way (every fix at one place, every angle huge)
        stream = r.choice(list(FIELDS))
        name = r.choice(FIELDS[stream])
        x = r.choice([0.0, 1e300 if stream != "battery" else math.inf, math.nan])
        for e in evs:
            if e.stream == stream:
                e.values[name] = [x] * len(e.values[name]) if isinstance(e.values[name], list) else x
    bag = write_events(tmp_path / "bag", evs, storage=r.choice(["mcap", "sqlite3"]))
    validate_case(bag, tmp_path, capsys, _family(request))


WRONG = {"imu": ["fix", "float_array", "joint_state"], "joints": ["fix", "imu", "float_array"],
         "gps": ["imu", "float_array", "joint_state"], "battery": ["fix", "float_array", "imu"]}


@pytest.mark.parametrize("i", range(N["types"]))
def test_wrong_message_types(request, tmp_path, capsys, i):
    r = _rng("types", i)
    stream = list(WRONG)[i % 4]
    bag = write_events(tmp_path / "bag", events(), as_type={stream: r.choice(WRONG[stream])})
    assert validate_case(bag, tmp_path, capsys, _family(request)) == ("ok" if stream == "battery" else "error")


# -- the config family ---------------------------------------------------------------------------------------
def _leaves(doc, prefix=""):
    for k, v in doc.items():
        if isinstance(v, dict) and "value" in v:
            yield f"{prefix}{k}", v
        elif isinstance(v, dict):
            yield from _leaves(v, f"{prefix}{k}.")


HOSTILE_VALUES = ["abc", None, True, [], [1.0, 2.0], {"a": 1}, 1e308, -1e308, math.nan, math.inf, -5.0, 0, 10 ** 40,
                  "1e3", [math.nan, 0.0, 0.0]]


def _config_text(r: random.Random, i: int) -> str | bytes:
    text = DEFAULT_CONFIG.read_text()
    doc = yaml.safe_load(text)
    leaves = list(_leaves(doc))
    key, leaf = r.choice(leaves)
    how = ["hostile_value", "in_range", "unknown_key", "unknown_field", "duplicate", "missing", "section_shape",
           "tag", "byte_flips", "cut", "binary", "effects"][i % 12]
    if how == "hostile_value":
        leaf["value"] = r.choice(HOSTILE_VALUES)
    elif how == "in_range":  # a legal value: must build or be refused by a consistency check
        lo, hi = LIMITS.get(key, (None, None))
        v = leaf["value"]
        scale = (lambda x: r.uniform(lo, hi)) if lo is not None else (lambda x: x * r.uniform(0.5, 2.0))
        leaf["value"] = [scale(x) for x in v] if isinstance(v, list) else scale(v)
    elif how == "unknown_key":
        section = r.choice([k for k in doc if isinstance(doc[k], dict)])
        doc[section][r.choice(["mas", "colour", "mass2", "x"])] = {"value": 1.0, "unit": "-", "source": "assumed"}
    elif how == "unknown_field":
        leaf[r.choice(["note", "min", "Value"])] = 1.0
    elif how == "missing":
        section, name = key.rsplit(".", 1) if "." in key else ("", key)
        node = doc
        for p in section.split(".") if section else []:
            node = node[p]
        del node[name]
    elif how == "section_shape":
        doc[r.choice(list(doc))] = r.choice([42, [1, 2, 3], "text", None])
    elif how == "effects":
        doc["effects"] = r.choice([42, "x", [{"name": "warp_drive"}], [{"name": "rolling_resistance",
                                   "params": {"c_rr": "lots"}}], [{"name": "rolling_resistance", "params": {"k": 1}}],
                                   [{"name": "rolling_resistance", "params": {"c_rr": 1e308}}], [None]])
    text = yaml.safe_dump(doc, sort_keys=False)
    if how == "duplicate":
        lines = text.splitlines()
        k = r.randrange(len(lines))
        lines.insert(k + 1, lines[k])
        text = "\n".join(lines) + "\n"
    elif how == "tag":
        text += r.choice(["\nx: !!python/object/apply:os.system ['true']\n", "\ny: !!binary aGVsbG8=\n",
                          "\nz: !custom 3\n"])
    elif how == "byte_flips":
        b = bytearray(text.encode())
        for _ in range(r.randint(1, 5)):
            b[r.randrange(len(b))] = r.randrange(256)
        return bytes(b)
    elif how == "cut":
        text = text[:r.randrange(len(text))]
    elif how == "binary":
        return r.randbytes(r.randint(1, 4096))
    return text


@pytest.mark.parametrize("i", range(N["config"]))
def test_hostile_configs(request, tmp_path, capsys, i):
    r = _rng("config", i)
    content = _config_text(r, i)
    p = tmp_path / "robot.yaml"
    p.write_bytes(content if isinstance(content, bytes) else content.encode())
    check(*run_main(["--config", p, "model"], capsys), tmp_path, family=_family(request))


# -- the CLI family ------------------------------------------------------------------------------------------
BAD = ["nan", "inf", "-inf", "-1", "-3", "0", "", "abc", "x" * 300, "\u00e9\u2202", "1e-320", "--"]


def _argv(r: random.Random, tmp: Path) -> list[str]:
    """A command line with at least one hostile element (so nothing long runs)."""
    (tmp / "notes.txt").write_text("hello")
    (tmp / "dir").mkdir()
    bags = [str(tmp / "missing"), str(tmp / "dir"), str(tmp / "notes.txt"), str(tmp)]
    cmd = r.choice(["terrain", "scenario", "validate", "diagnose", "fit", "static", "model"])
    if cmd == "terrain":
        args = ["terrain", r.choice(["iso", "flat", "bump", "lava", "", "strips"])]
        for opt, good in (("--seed", ["0", "7"]), ("--length", ["5", "10"]), ("--iso-class", ["A", "F"])):
            if r.random() < 0.6:
                args += [opt, r.choice(BAD + good)]
        if not any(a in BAD or a in ("lava", "") for a in args):
            args += ["--seed", r.choice(["-1", "nan", "abc"])]
    elif cmd == "scenario":
        args = ["scenario", r.choice(["bump", "flat", "moon", "", "iso"]), "--quiet",
                r.choice(["--cutoff", "--speed", "--suspension"]), r.choice(BAD)]
    elif cmd == "validate":
        args = ["validate", r.choice(bags)] + r.choice([[], ["--json", str(tmp / "dir")], ["--report",
                                                             str(tmp / "notes.txt")], ["--terrain", r.choice(BAD)]])
    elif cmd == "diagnose":
        args = ["diagnose", r.choice(bags), *r.choice([["--workers", r.choice(BAD)], ["--effect", "warp_drive"],
                                                      ["--effect", "track_slip", "--effect", "track_slip"], []])]
    elif cmd == "fit":
        args = ["fit", r.choice(bags), "--save", r.choice([str(tmp / "f.yaml"), str(tmp / "dir"), "/proc/f.yaml"])]
        args += r.choice([["--effect", r.choice(["warp_drive", "", "track_slip"])], []])
        args += r.choice([["--check", str(tmp / "missing")], []])
    elif cmd == "static":
        args = ["static", "--alpha", r.choice(BAD[:3] + ["abc", ""])]
    else:
        args = ["model", "--suspension", r.choice(["loose", "", "both"])]
    if r.random() < 0.2:
        args.insert(r.randrange(len(args) + 1), r.choice(["--bogus", "-x", "--config"]))
    return args


@pytest.mark.parametrize("i", range(N["cli"]))
def test_hostile_command_lines(request, tmp_path, capsys, i):
    args = _argv(_rng("cli", i), tmp_path)
    check(*run_main(args, capsys), tmp_path, family=_family(request))


@pytest.mark.parametrize("i", range(N["process"]))
def test_hostile_cases_through_the_real_executable(request, tmp_path, base_bags, i):
    """A few cases through ``python -m polibot_sim``: what an interpreter prints on its way out counts too."""
    r = _rng("process", i)
    if i == 0:
        bag = _copy(base_bags["mcap_zstd"], tmp_path)
        f = _storage_file(bag)
        f.write_bytes(f.read_bytes()[:int(f.stat().st_size * r.uniform(0.3, 0.9))])
        args = ["validate", str(bag), "--json", str(tmp_path / "out.json")]
    elif i == 1:
        p = tmp_path / "robot.yaml"
        p.write_bytes(_config_text(r, 0).encode())
        args = ["--config", str(p), "model"]
    else:
        args = _argv(r, tmp_path)
    res = subprocess.run([sys.executable, "-m", "polibot_sim", *args], capture_output=True, text=True, cwd=ROOT,
                         timeout=300)
    js = tmp_path / "out.json" if "--json" in args else None
    check(res.returncode, res.stdout, res.stderr, [], tmp_path, js, _family(request))
