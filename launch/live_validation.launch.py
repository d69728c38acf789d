"""The live validation chain: replay + simulator + validator in one ROS graph.

    ros2 launch polibot_sim live_validation.launch.py bag:=asphalt_turns
    ros2 launch polibot_sim live_validation.launch.py bag:=/abs/path/to/bag rate:=2.0 output:=/tmp/live.json

``bag`` is an absolute (or existing relative) path, or the name of a bag installed in the package's share folder
(``share/polibot_sim/bags``); an unknown one is one line naming it and the installed bags.  The replay starts once
the simulator and the validator have matched its topics; the launch ends when the validator has written its
final line (and ``output``).  What each node gets: polibot_sim/nodes/live_chain.py.  Needs a ROS 2 install (the
``launch`` / ``launch_ros`` packages).
"""
from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, OpaqueFunction, RegisterEventHandler
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch_ros.actions import Node

from polibot_sim.nodes.live_chain import ARGUMENTS, chain_nodes


def _nodes(context):
    args = {name: context.launch_configurations[name] for name in ARGUMENTS}
    nodes = [Node(package="polibot_sim", executable=spec.executable, name=spec.executable, output="screen",
                  parameters=[spec.parameters])
             for spec in chain_nodes(args, get_package_share_directory("polibot_sim"))]
    validator = nodes[0]
    done = RegisterEventHandler(OnProcessExit(target_action=validator, on_exit=[
        EmitEvent(event=Shutdown(reason="the validator has finished"))]))
    return [*nodes, done]


def generate_launch_description():
    return LaunchDescription([
        *(DeclareLaunchArgument(name, default_value=default, description=text)
          for name, (default, text) in ARGUMENTS.items()),
        OpaqueFunction(function=_nodes),
    ])
