"""The package builds and installs with colcon as an ament_python package, and
the installed ``simulator`` executable (what ``ros2 run polibot_sim simulator``
starts) publishes ``/clock``.

The repository is copied to a temporary workspace so the build never writes
into the source tree; the build runs with PYTHONPATH / AMENT_PREFIX_PATH
stripped so nothing of the repository or of another workspace leaks in.
"""
import importlib.util
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from ros_client import ros_domain

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("ros")]

REPO = Path(__file__).resolve().parents[1]
PKG = "polibot_sim"
# Never copied into the temporary workspace.
SKIP_DIRS = {".git", ".venv", "venv", "build", "install", "log", "out", "__pycache__",
             ".pytest_cache", f"{PKG}.egg-info"}
# Environment variables that would let the repository or another workspace leak in.
LEAKY_ENV = ("PYTHONPATH", "PYTHONHOME", "AMENT_PREFIX_PATH", "COLCON_PREFIX_PATH",
             "CMAKE_PREFIX_PATH", "COLCON_HOME", "COLCON_DEFAULTS_FILE")

HAVE_COLCON = importlib.util.find_spec("colcon_core") is not None
needs_colcon = pytest.mark.skipif(
    not HAVE_COLCON,
    reason=f"colcon is not installed in this interpreter ({sys.executable}); "
           "run scripts/setup_venv.sh (pip install colcon-common-extensions)")


def _colcon(*args):
    return [sys.executable, "-m", "colcon", *args]


def _clean_env(**extra):
    env = {k: v for k, v in os.environ.items() if k not in LEAKY_ENV}
    env.update({k: str(v) for k, v in extra.items()})
    return env


def _run(cmd, *, env, cwd, timeout=600):
    r = subprocess.run(cmd, env=env, cwd=cwd, capture_output=True, text=True, timeout=timeout)
    assert r.returncode == 0, (
        f"{' '.join(map(str, cmd))} failed (rc {r.returncode})\n"
        f"--- stdout ---\n{r.stdout[-6000:]}\n--- stderr ---\n{r.stderr[-6000:]}")
    return r


def _source_files():
    """Tracked and untracked-but-not-ignored files, relative to REPO."""
    try:
        out = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
                             cwd=REPO, capture_output=True, check=True).stdout
        files = [Path(p) for p in out.decode().split("\0") if p]
    except (OSError, subprocess.CalledProcessError):
        files = [p.relative_to(REPO) for p in REPO.rglob("*") if p.is_file()]
    return [f for f in files
            if not (set(f.parts) & SKIP_DIRS) and (REPO / f).is_file()]


def _copy_repo(dest: Path):
    for rel in _source_files():
        target = dest / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(REPO / rel, target)


@pytest.fixture(scope="module")
def colcon_ws(tmp_path_factory):
    """Build the package with colcon into a fresh workspace; return its paths."""
    if not HAVE_COLCON:
        pytest.skip("colcon is not installed in this interpreter")
    ws = tmp_path_factory.mktemp("colcon_ws")
    src = ws / "src" / PKG
    _copy_repo(src)
    build, install, log = ws / "build", ws / "install", ws / "log"
    env = _clean_env()

    listed = _run(_colcon("--log-base", log, "list", "--base-paths", ws / "src"), env=env, cwd=ws)
    _run(_colcon("--log-base", log, "build", "--merge-install",
                 "--base-paths", ws / "src", "--build-base", build, "--install-base", install,
                 "--event-handlers", "console_cohesion+"), env=env, cwd=ws)
    site = sorted(install.glob("lib/python*/site-packages"))
    assert site, f"no site-packages under {install}/lib"
    return {"ws": ws, "install": install, "site": site[0], "list": listed.stdout}


@needs_colcon
def test_colcon_build_installs_ament_python_layout(colcon_ws):
    assert PKG in colcon_ws["list"] and "(ros.ament_python)" in colcon_ws["list"], (
        "colcon does not see an ament_python package (package.xml must pass catkin_pkg "
        f"validation):\n{colcon_ws['list']}")

    install = colcon_ws["install"]
    env = _clean_env(AMENT_PREFIX_PATH=install)
    r = _run([sys.executable, "-c",
              "from ament_index_python.packages import get_package_prefix;"
              f"print(get_package_prefix('{PKG}'))"], env=env, cwd=colcon_ws["ws"])
    prefix = Path(r.stdout.strip().splitlines()[-1])
    assert prefix.resolve() == install.resolve()

    exe = prefix / "lib" / PKG / "simulator"
    assert exe.is_file(), f"{exe} missing: setup.cfg must put scripts in $base/lib/{PKG}"
    assert os.access(exe, os.X_OK), f"{exe} is not executable"
    share = prefix / "share" / PKG
    for rel in ("package.xml", "config/polibot.yaml", "config/polibot.rviz", "config/foxglove_layout.json",
                "config/worlds/vineyard.yaml", "launch/simulator.launch.py", "launch/live_validation.launch.py",
                "bags/asphalt_turns/metadata.yaml", "bags/asphalt_turns/asphalt_turns.mcap"):
        assert (share / rel).is_file(), f"{share / rel} not installed"
    assert (prefix / "share/ament_index/resource_index/packages" / PKG).is_file()
    # bag:=NAME from the install alone (not the source tree: its copy is the workspace's): the share folder's bag
    env = _clean_env(AMENT_PREFIX_PATH=install, PYTHONPATH=colcon_ws["site"])
    r = _run([sys.executable, "-c", "from polibot_sim.bags.installed import resolve_bag; "
              "print(resolve_bag('asphalt_turns'))"], env=env, cwd=colcon_ws["ws"])
    assert Path(r.stdout.strip().splitlines()[-1]) == (share / "bags" / "asphalt_turns").resolve()


@needs_colcon
def test_colcon_installed_simulator_publishes_clock(colcon_ws, monkeypatch, ros_client):
    install = colcon_ws["install"]
    exe = install / "lib" / PKG / "simulator"
    assert exe.is_file(), f"{exe} missing"
    domain = ros_domain(140)
    ros_env = {"ROS_DOMAIN_ID": str(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    env = _clean_env(AMENT_PREFIX_PATH=install, PYTHONPATH=colcon_ws["site"],
                     PYTHONUNBUFFERED=1, **ros_env)
    for k in ("ROS_LOCALHOST_ONLY", "ROS_STATIC_PEERS"):
        env.pop(k, None)
        monkeypatch.delenv(k, raising=False)
    for k, v in ros_env.items():
        monkeypatch.setenv(k, v)

    from rclpy.qos import qos_profile_sensor_data

    log_path = colcon_ws["ws"] / "simulator.log"
    with open(log_path, "w") as log:
        proc = subprocess.Popen([str(exe), "--ros-args", "-p", "real_time_factor:=0.0"],
                                env=env, cwd=colcon_ws["ws"], stdout=log, stderr=subprocess.STDOUT)
    try:
        client = ros_client(domain, "polibot_install_test")
        client.track_clock(qos_profile_sensor_data, keep="count")  # best effort + volatile matches any publisher QoS
        client.wait_for(lambda: client.counts["/clock"] or proc.poll() is not None, 20.0, fail=False)
        got = client.counts["/clock"]
    finally:
        rc = proc.poll()
        if rc is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
    output = log_path.read_text(errors="replace")[-6000:]
    assert got, (f"no /clock message within 20 s from {exe} on ROS_DOMAIN_ID={domain} "
                 f"(process {'exited with ' + str(rc) if rc is not None else 'still running'})\n"
                 f"--- simulator output ---\n{output}")
