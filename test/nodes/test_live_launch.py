"""launch/live_validation.launch.py's bag:= and nodes, without a ROS install: the bag resolution
(polibot_sim.bags.installed) on a share folder laid out as setup.py installs it, and the three nodes the launch
file maps to launch_ros Nodes (polibot_sim.nodes.live_chain).  Where launch_ros is importable (a ROS 2 install) the
launch file itself is loaded and its description visited, against an ament index made here."""
import ast
import importlib.util
import shutil
from pathlib import Path

import pytest

from polibot_sim.bags.installed import installed_bags, resolve_bag
from polibot_sim.errors import UserError
from polibot_sim.nodes.live_chain import ARGUMENTS, WAIT_FOR, chain_nodes

ROOT = Path(__file__).resolve().parents[2]
LAUNCH = ROOT / "launch" / "live_validation.launch.py"
BAG = "asphalt_turns"


@pytest.fixture
def prefix(tmp_path):
    """An install prefix as colcon/setup.py make it: the package in the ament index, one bag in its share folder."""
    (tmp_path / "share/ament_index/resource_index/packages").mkdir(parents=True)
    (tmp_path / "share/ament_index/resource_index/packages/polibot_sim").write_text("")
    shutil.copytree(ROOT / "bags" / BAG, tmp_path / "share/polibot_sim/bags" / BAG)
    return tmp_path


def test_a_share_folder_name_an_absolute_path_and_an_unknown_bag(prefix, tmp_path, monkeypatch):
    share = prefix / "share/polibot_sim"
    monkeypatch.chdir(tmp_path)  # no bag of that name here: the share folder's
    assert resolve_bag(BAG, share) == (share / "bags" / BAG).resolve()
    assert list(installed_bags(share)) == [BAG]
    other = ROOT / "bags" / "circle_r30"  # absolute: itself, installed or not
    assert resolve_bag(str(other), share) == other
    with pytest.raises(UserError) as err:
        resolve_bag("no_such_bag", share)
    assert str(err.value).count("\n") == 0 and "'no_such_bag'" in str(err.value) and BAG in str(err.value)
    with pytest.raises(UserError):
        resolve_bag(f"somewhere/{BAG}", share)  # a relative path that is not there is not a name


def test_without_a_share_folder_the_ament_prefixes_are_searched(prefix, tmp_path, monkeypatch):
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(prefix))
    monkeypatch.setattr("polibot_sim.bags.installed.SOURCE_BAGS", tmp_path / "no_source_tree")
    monkeypatch.chdir(tmp_path)
    assert resolve_bag(BAG) == (prefix / "share/polibot_sim/bags" / BAG).resolve()


def test_the_chain_nodes_get_the_resolved_bag_and_the_handshake(prefix, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    share = prefix / "share/polibot_sim"
    validator, simulator, replay = chain_nodes({"bag": BAG, "rate": "2.5", "output": "out/live.json"}, share)
    assert (validator.executable, simulator.executable, replay.executable) == ("validator", "simulator", "replay")
    assert replay.parameters["bag"] == str((share / "bags" / BAG).resolve())
    assert replay.parameters["rate"] == 2.5 and replay.parameters["wait_for"] == WAIT_FOR
    assert simulator.parameters["drive_source"] == "joint_states" and simulator.parameters["noise"] is False
    assert validator.parameters["output"] == str(tmp_path / "out" / "live.json")  # where the user stands
    # the handshake names what the simulator and the validator subscribe (the replay's topics under its prefix)
    assert {t.split("=")[0] for t in WAIT_FOR.split(",")} == {f"{replay.parameters['prefix']}/{t}"
                                                              for t in ("gps/fix", "imu/data", "joint_states")} | {
        "/clock"}
    for bad in ({"rate": "fast"}, {"rate": "-1"}, {"end_timeout": "0"}):
        with pytest.raises(UserError):
            chain_nodes({"bag": BAG, **bad}, share)


def test_the_launch_file_declares_the_chains_arguments_and_uses_its_nodes():
    """Read as Python (no launch import): one DeclareLaunchArgument per ARGUMENTS entry, through chain_nodes."""
    tree = ast.parse(LAUNCH.read_text())
    imported = {a.name for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module ==
                "polibot_sim.nodes.live_chain" for a in n.names}
    assert imported == {"ARGUMENTS", "chain_nodes"}
    assert set(ARGUMENTS) >= {"bag", "rate", "output"}


def test_the_launch_description_resolves_the_bag(prefix, monkeypatch):
    pytest.importorskip("launch_ros")
    from launch import LaunchContext
    from launch_ros.actions import Node
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(prefix))
    spec = importlib.util.spec_from_file_location("live_validation_launch", LAUNCH)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)

    def visit(bag):
        ctx = LaunchContext()
        out = []
        for entity in mod.generate_launch_description().entities:
            if type(entity).__name__ == "DeclareLaunchArgument" and entity.name == "bag":
                ctx.launch_configurations["bag"] = bag
                continue
            out += entity.visit(ctx) or []
        return out
    nodes = [e for e in visit(BAG) if isinstance(e, Node)]
    assert sorted(n.node_executable for n in nodes) == ["replay", "simulator", "validator"]
    with pytest.raises(UserError):
        visit("no_such_bag")
