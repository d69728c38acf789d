"""Hostile inputs, generated (issue 14): damaged bags, configs and command lines, seeded so every run checks
the same cases and a failure is reproduced by its test id.

The property, for every case: exit status 2 with one ``polibot-sim: error: ...`` line and no traceback;
or exit 0 with finite metrics (no NaN in the JSON), no numpy overflow warning, and every message of an
expected topic either used or counted as dropped; and in both cases nothing half-written (no ``*.tmp``
left, no JSON after an error).

Families and counts are in :data:`N` (bags: byte runs in chunks or pages, truncation points, stamps
shuffled, duplicated, zeroed or on another clock, NaN/inf/1e300 fields, wrong message types; configs; CLI
arguments; the node family: hostile Twist and PWM, parameters at start and at run time, reset bursts, against
the real simulator process over DDS, its own property at its section below).  Bags are 2.5 s long so that a
validation takes well under a second;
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
import time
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
N = {"bytes": 36, "truncate": 24, "stamps": 24, "values": 30, "types": 8, "config": 60, "cli": 50, "process": 4,
     "node_twist": 40, "node_pwm": 40, "node_params": 40, "node_reset": 6, "node_start": 40}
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


# -- the node family -----------------------------------------------------------------------------------------
# One real simulator process over real DDS serves the Twist, PWM, run-time parameter and reset-burst cases; the
# start-up parameter sets run through the node's own constructor in this process (rcl parses the --ros-args as it
# does a launch file's), a few through the real executable.  Property: the node stays alive and publishes at its
# rates, counts every rejected message (the counts in /diagnostics equal what the cases sent), refuses a bad
# parameter with a reason naming the value (and the range), never publishes a non-finite value, never a traceback.
NODE_DOMAIN, NODE_START_DOMAIN = 210, 220  # bases for conftest.ros_domain
NODE_RATES = {"/imu/data": 100.0, "/gps/fix": 10.0, "/joint_states": 50.0, "/motors/current": 50.0,
              "/battery": 10.0, "/ground_truth/odom": 50.0}
NODE_PARAMS = {"diagnostics_period": 0.5, "noise": True, "seed": 3, "cmd_timeout": 0.3}
HUGE = [math.nan, math.inf, -math.inf, 1e300, -1e300, 3.4e38, -3.4e38, 1e9, -1e9, 5e-324]
BATTERY_NAN = {"temperature", "charge", "capacity", "design_capacity", "percentage"}  # NaN = unknown, by the spec
EXPECTED_NODE = collections.Counter()  # what the cases sent: cmd_vel_rejected, pwm_rejected, pwm_clamped


def _non_finite(msg, skip=()) -> list[str]:
    """The fields of a message (recursively) holding a NaN or an infinity."""
    bad = []
    for name in msg.get_fields_and_field_types():
        if name in skip:
            continue
        v = getattr(msg, name)
        if hasattr(v, "get_fields_and_field_types"):
            bad += [f"{name}.{b}" for b in _non_finite(v)]
        elif isinstance(v, float) and not math.isfinite(v):
            bad.append(name)
        elif hasattr(v, "__len__") and not isinstance(v, str) and len(v) and isinstance(v[0], float):
            if not all(math.isfinite(x) for x in v):
                bad.append(name)
    return bad


class NodeClient:
    """A client of the simulator in its own context: every sensor topic subscribed reliably (each message checked
    for non-finite values as it comes), /cmd_vel and /motors/pwm publishers, the parameter and reset services."""

    def __init__(self, domain: int):
        import threading

        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import Twist
        from nav_msgs.msg import Odometry
        from rcl_interfaces.srv import SetParameters
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import BatteryState, Imu, JointState, NavSatFix
        from std_msgs.msg import Float32MultiArray
        from std_srvs.srv import Trigger
        self.rclpy, self.ctx = rclpy, rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node("fuzz_node_client", context=self.ctx)
        self.lock = threading.Lock()
        self.stamps = collections.defaultdict(list)  # topic -> header stamps (s)
        self.non_finite: list[str] = []
        self.clock, self.diag = -1.0, None
        types = {"/imu/data": Imu, "/gps/fix": NavSatFix, "/joint_states": JointState,
                 "/motors/current": Float32MultiArray, "/battery": BatteryState, "/ground_truth/odom": Odometry}
        deep = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)
        for topic, typ in types.items():
            self.node.create_subscription(typ, topic, self._on(topic), deep)
        self.node.create_subscription(Clock, "/clock", self._on_clock, 10)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 10)
        self.pub_twist = self.node.create_publisher(Twist, "/cmd_vel", 100)
        self.pub_pwm = self.node.create_publisher(Float32MultiArray, "/motors/pwm", 100)
        self.param_cli = self.node.create_client(SetParameters, "/simulator/set_parameters")
        self.reset_cli = self.node.create_client(Trigger, "/simulator/reset", qos_profile=QoSProfile(depth=1000))
        self.Twist, self.Float32MultiArray, self.Trigger = Twist, Float32MultiArray, Trigger
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.running = True
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _on(self, topic):
        skip = BATTERY_NAN if topic == "/battery" else ()

        def cb(msg):
            bad = _non_finite(msg, skip)
            with self.lock:
                if bad:
                    self.non_finite.append(f"{topic}: {bad}")
                if hasattr(msg, "header"):
                    self.stamps[topic].append(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9)
                else:  # /motors/current has no header: the sim time of the newest /clock
                    self.stamps[topic].append(self.clock)
        return cb

    def _on_clock(self, msg):
        self.clock = msg.clock.sec + msg.clock.nanosec * 1e-9

    def _on_diag(self, msg):
        with self.lock:
            self.diag = {kv.key: kv.value for kv in msg.status[0].values}

    def _spin(self):
        while self.running and self.ctx.ok():
            self.executor.spin_once(timeout_sec=0.05)

    def wait_clock(self, t: float, timeout: float = 30.0) -> None:
        end = time.monotonic() + timeout
        while self.clock < t:
            assert time.monotonic() < end, f"simulation time stuck at {self.clock} s (waiting for {t} s)"
            time.sleep(0.01)

    def call(self, cli, request, timeout: float = 20.0):
        assert cli.wait_for_service(timeout_sec=10.0), "no service"
        fut = cli.call_async(request)
        end = time.monotonic() + timeout
        while not fut.done():
            assert time.monotonic() < end, "no answer"
            time.sleep(0.005)
        return fut.result()

    def close(self):
        self.running = False
        self.thread.join(timeout=2)
        self.node.destroy_node()
        self.rclpy.shutdown(context=self.ctx)


@pytest.fixture(scope="module")
def sim_node(tmp_path_factory):
    """The simulator as a subprocess (as fast as possible, so sim time runs well ahead of the cases), one client."""
    pytest.importorskip("rclpy")
    import os

    from conftest import ros_domain, stop_node
    domain = ros_domain(NODE_DOMAIN)
    log = tmp_path_factory.mktemp("node") / "simulator.log"
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               RCUTILS_LOGGING_BUFFERED_STREAM="0", PYTHONUNBUFFERED="1",
               PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    args = [a for k, v in NODE_PARAMS.items() for a in ("-p", f"{k}:={str(v).lower()}")]
    fh = open(log, "w")
    proc = subprocess.Popen([sys.executable, "-m", "polibot_sim.nodes.simulator", "--ros-args", *args], cwd=ROOT,
                            env=env, stdout=fh, stderr=subprocess.STDOUT)
    client = NodeClient(domain)
    client.proc, client.log = proc, log
    try:
        client.wait_clock(0.5, timeout=60.0)
        yield client
    finally:
        client.close()
        rc = stop_node(proc, fh, log)
    assert rc == 0, f"the simulator did not exit cleanly on SIGINT (rc {rc})"


def _alive(sim, i: int = 0) -> None:
    """The process runs; every 4th case, its clock too (the last test checks the rates after all of them)."""
    assert sim.proc.poll() is None, "the simulator died:\n" + sim.log.read_text()[-3000:]
    if i % 4 == 0:
        sim.wait_clock(sim.clock + 0.02)


def _hostile_twist(r: random.Random):
    vals = [r.choice([0.0, r.uniform(-2, 2)]) for _ in range(6)]
    for _ in range(r.randint(0, 3)):
        vals[r.randrange(6)] = r.choice(HUGE)
    return vals


@pytest.mark.parametrize("i", range(N["node_twist"]))
def test_node_hostile_twist(request, sim_node, i):
    r = _rng("node_twist", i)
    vals = _hostile_twist(r)
    m = sim_node.Twist()
    (m.linear.x, m.linear.y, m.linear.z, m.angular.x, m.angular.y, m.angular.z) = vals
    sim_node.pub_twist.publish(m)
    rejected = not all(math.isfinite(v) for v in vals)
    EXPECTED_NODE["cmd_vel_rejected"] += rejected
    OUTCOMES[(_family(request), "error" if rejected else "ok")] += 1
    _alive(sim_node, i)


def _hostile_pwm(r: random.Random) -> list[float]:
    n = r.choice([0, 1, 2, 2, 2, 3, 7, 10_000])
    vals = [r.uniform(-1.2, 1.2) for _ in range(n)]
    for _ in range(r.randint(0, 2) if n else 0):
        vals[r.randrange(n)] = r.choice(HUGE)
    return vals


@pytest.mark.parametrize("i", range(N["node_pwm"]))
def test_node_hostile_pwm(request, sim_node, i):
    """interface.md: /motors/pwm is [left, right] duty in [-1, 1]: another length or a non-finite value is rejected,
    a finite value beyond 1 clamped (float32 on the wire: 1e300 arrives as inf)."""
    import numpy as np
    r = _rng("node_pwm", i)
    vals = _hostile_pwm(r)
    sim_node.pub_pwm.publish(sim_node.Float32MultiArray(data=vals))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # the overflow to inf is the point
        wire = np.asarray(vals, dtype=np.float64).astype(np.float32).tolist()
    rejected = len(wire) != 2 or not all(math.isfinite(v) for v in wire)
    EXPECTED_NODE["pwm_rejected"] += rejected
    EXPECTED_NODE["pwm_clamped"] += (not rejected) and any(abs(v) > 1.0 for v in wire)
    OUTCOMES[(_family(request), "error" if rejected else "ok")] += 1
    _alive(sim_node, i)


def _param_value(r: random.Random):
    """A value of any parameter type: (ParameterValue, the Python value)."""
    from rcl_interfaces.msg import ParameterType, ParameterValue
    kind = r.choice(["double"] * 8 + ["integer", "string", "bool", "double_array", "not_set"])
    if kind == "double":  # half of them in every run-time parameter's range, [0.01, 1000]
        v = r.choice(HUGE + [-1.0, 0.0, -0.0, 0.009, 3600.0, 1e4]) if r.random() < 0.5 else r.uniform(0.01, 2.0)
        return ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=v), v
    if kind == "integer":
        v = r.choice([0, 1, -1, 5, 2**62, -(2**62)])
        return ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=v), v
    if kind == "string":
        v = r.choice(["", "fast", "nan", "1.0", "x" * 300])
        return ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=v), v
    if kind == "bool":
        v = r.choice([True, False])
        return ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=v), v
    if kind == "double_array":
        return ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=[1.0, 2.0]), [1.0, 2.0]
    return ParameterValue(type=ParameterType.PARAMETER_NOT_SET), None


@pytest.mark.parametrize("i", range(N["node_params"]))
def test_node_parameters_at_run_time(request, sim_node, i):
    """set_parameters with wrong types, out-of-range and non-finite values, on the run-time, read-only and
    undeclared parameters (one to three at once, all or nothing): refused with a reason naming the parameter (and,
    for a value of the right kind, the value and the range), or accepted exactly when every value is allowed."""
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    from polibot_sim.nodes.sim_params import BY_NAME, check
    r = _rng("node_params", i)
    names = r.sample(["real_time_factor", "cmd_timeout", "diagnostics_period"] * 3 + ["terrain", "seed",
                      "rates.imu", "no_such_parameter"], r.randint(1, 2))
    names = list(dict.fromkeys(names))
    prms, values = [], {}
    for n in names:
        pv, v = _param_value(r)
        prms.append(Parameter(name=n, value=pv))
        values[n] = v
    res = sim_node.call(sim_node.param_cli, SetParameters.Request(parameters=prms)).results
    runtime = all(n in BY_NAME and BY_NAME[n].runtime for n in names)
    allowed = runtime and all(values[n] is not None and check(n, values[n]) is None for n in names)
    # rclpy's SetParameters service sets one parameter at a time: one result per parameter
    assert len(res) == len(names)
    for n, one in zip(names, res):
        ok_one = n in BY_NAME and BY_NAME[n].runtime and values[n] is not None and check(n, values[n]) is None
        assert one.successful == ok_one, (n, values[n], one.reason)
        if not ok_one:
            # rclpy's word for an undeclared one does not name it ("undeclared parameter(s): []"): it is the only one
            assert one.reason and (n in one.reason or (n not in BY_NAME and "undeclared" in one.reason)), one.reason
            if n in BY_NAME and BY_NAME[n].runtime and isinstance(values[n], float):
                lo, hi = BY_NAME[n].range
                assert all(w in one.reason for w in (f"{values[n]}", f"{lo}", f"{hi}")), one.reason
    OUTCOMES[(_family(request), "ok" if allowed else "error")] += 1
    dbl = ParameterType.PARAMETER_DOUBLE  # back to the module's pace and diagnostics, for the next cases
    back = [Parameter(name=n, value=ParameterValue(type=dbl, double_value=v)) for n, v in
            (("real_time_factor", 1.0), ("diagnostics_period", NODE_PARAMS["diagnostics_period"]))]
    assert all(x.successful for x in sim_node.call(sim_node.param_cli, SetParameters.Request(parameters=back)).results)
    _alive(sim_node, i)


@pytest.mark.parametrize("i", range(N["node_reset"]))
def test_node_reset_bursts(request, sim_node, i):
    """A burst of asynchronous ~/reset calls, some while commands come: every one answered, successfully."""
    r = _rng("node_reset", i)
    n = r.choice([1, 5, 50, 200])
    assert sim_node.reset_cli.wait_for_service(timeout_sec=10.0)
    m = sim_node.Twist()
    m.linear.x = r.uniform(-0.5, 0.5)
    futs = []
    for k in range(n):
        futs.append(sim_node.reset_cli.call_async(sim_node.Trigger.Request()))
        if k % 10 == 0:
            sim_node.pub_twist.publish(m)
    end = time.monotonic() + 60
    while not all(f.done() for f in futs):
        assert time.monotonic() < end, f"{sum(f.done() for f in futs)} of {n} resets answered"
        time.sleep(0.01)
    assert all(f.result().success for f in futs), [f.result().message for f in futs if not f.result().success][:3]
    OUTCOMES[(_family(request), "ok")] += 1
    _alive(sim_node, i)


def test_node_after_the_cases_alive_at_its_rates_and_counted(sim_node):
    """After every case: the node publishes at its rates (reliable subscriptions, stamps of simulation time), has
    counted exactly the rejected and clamped messages the cases sent, logged no traceback and only short lines,
    and published no non-finite value in any message."""
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters
    dbl = ParameterType.PARAMETER_DOUBLE
    restore = [Parameter(name="diagnostics_period", value=ParameterValue(type=dbl, double_value=0.2)),
               Parameter(name="real_time_factor", value=ParameterValue(type=dbl, double_value=1.0))]
    assert all(x.successful for x in sim_node.call(sim_node.param_cli, SetParameters.Request(parameters=restore))
               .results)
    t0 = sim_node.clock
    sim_node.wait_clock(t0 + 2.5)
    time.sleep(1.0)  # two diagnostics periods: a message counting every case
    with sim_node.lock:
        stamps = {k: list(v) for k, v in sim_node.stamps.items()}
        diag, non_finite = dict(sim_node.diag or {}), list(sim_node.non_finite)
    for topic, rate in NODE_RATES.items():
        got = [t for t in stamps.get(topic, []) if t0 + 0.5 <= t <= t0 + 2.5]
        # Schedule is exact in simulation time (+-1 at the window's ends); /motors/current has no header and is
        # placed by the newest /clock this client handled, so a busy client can shift a few of them
        tol = 0.15 * 2.0 * rate if topic == "/motors/current" else 2
        assert len(got) == pytest.approx(2.0 * rate, abs=tol), (topic, len(got))
    assert non_finite == [], non_finite[:5]
    for key in ("cmd_vel_rejected", "pwm_rejected", "pwm_clamped"):
        assert int(diag[key]) == EXPECTED_NODE[key], (key, diag)
    assert diag["callback_errors"] == "0", diag
    text = sim_node.log.read_text()
    assert "Traceback" not in text
    assert max(len(ln) for ln in text.splitlines()) < 1000
    if EXPECTED_NODE["cmd_vel_rejected"]:
        assert "/cmd_vel rejected: non-finite value" in text
    if EXPECTED_NODE["pwm_rejected"]:
        assert "/motors/pwm rejected" in text


# start-up parameter sets: (parameter, good values, hostile values) as --ros-args strings (rcl's YAML typing)
def _start_values():
    from polibot_sim.nodes.sim_params import BY_NAME
    out = {}
    for p in BY_NAME.values():
        if p.kind is float and p.range:
            lo, hi = p.range
            good = [f"{lo + (hi - lo) * f:.4f}" for f in (0.25, 0.5, 0.9)]
            out[p.name] = (good, [".nan", ".inf", "-.inf", "1.0e300", "abc", "true", "[1.0, 2.0]", f"{lo - 1.0:.3f}",
                                  f"{hi * 2 + 1.0:.3f}"])
        elif p.kind is int:
            out[p.name] = (["0", "7", "123456"], ["-1", "abc", "1.5", "3000000000", "true"])
        elif p.kind is bool:
            out[p.name] = (["true", "false"], ["5", "abc", "1.5"])
        elif p.choices:
            out[p.name] = (list(p.choices), ["loose", "5", "1.5", "ALL"])
        elif p.topic:
            out[p.name] = (["/a/b", "c"], ["bad topic", "/a//b", "1abc", "/x/"])
    out["terrain"] = (["flat", "bump", "step"], ["lava", "iso_z", "5"])
    out["drive_source"] = (["commands"] * 3 + ["joint_states"], out["drive_source"][1])
    return out


@pytest.mark.parametrize("i", range(N["node_start"]))
def test_node_parameters_at_start(request, tmp_path, i):
    """A start-up parameter set through the node's constructor: exactly when a value is hostile, one UserError line
    naming it; else a node whose first control periods give a finite twin."""
    rclpy = pytest.importorskip("rclpy")
    from polibot_sim.errors import UserError
    from polibot_sim.nodes.simulator import Simulator
    r = _rng("node_start", i)
    table = _start_values()
    names = r.sample(sorted(table), r.randint(1, 4))
    bad = {n for n in names if r.random() < 0.5}
    args = {n: r.choice(table[n][1] if n in bad else table[n][0]) for n in names}
    if i % 8 == 7:  # the config file: missing, binary, a directory
        bad.add("config")
        args["config"] = r.choice([str(tmp_path / "missing.yaml"), str(tmp_path)])
    ctx = rclpy.Context()
    rclpy.init(args=["x", "--ros-args", *[a for k, v in args.items() for a in ("-p", f"{k}:={v}")]], context=ctx,
               domain_id=ros_start_domain())
    node = None
    try:
        node = Simulator(context=ctx)
        assert not bad, f"{args}: accepted, but {sorted(bad)} hostile"
        for _ in range(5):
            if hasattr(node.mode, "drive"):
                node.mode.step()
        assert node.twin.is_finite()
        OUTCOMES[(_family(request), "ok")] += 1
    except UserError as exc:
        msg = str(exc)
        assert bad, f"{args}: refused: {msg}"
        assert "\n" not in msg and any(f"parameter {n} = " in msg or args[n] in msg for n in bad), (args, msg)
        OUTCOMES[(_family(request), "error")] += 1
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.shutdown(context=ctx)


def ros_start_domain() -> int:
    from conftest import ros_domain
    return ros_domain(NODE_START_DOMAIN)


@pytest.mark.parametrize("args", [["-p", "cmd_timeout:="],
                                  ["-p", "drive_source:=joint_states", "-p", "drive_topic:=bad topic"]])
def test_node_parameters_at_start_through_the_real_executable(request, tmp_path, args):
    """What rcl refuses itself (a parameter without a value) and what the node refuses: exit 2, one line."""
    pytest.importorskip("rclpy")
    import os
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_start_domain()), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    res = subprocess.run([sys.executable, "-m", "polibot_sim.nodes.simulator", "--ros-args", *args], cwd=ROOT,
                         env=env, capture_output=True, text=True, timeout=120)
    out = res.stdout + res.stderr
    lines = [ln for ln in out.splitlines() if ln.startswith("simulator:")]
    assert res.returncode == 2 and len(lines) == 1 and "Traceback" not in out, out
    OUTCOMES[("node_parameters_at_start", "error")] += 1
