"""Start the POLIBOT twin simulator node.

    ros2 launch polibot_sim simulator.launch.py terrain:=iso_f suspension:=locked

Needs a full ROS 2 install (the ``launch`` / ``launch_ros`` packages).
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue


def generate_launch_description():
    share = get_package_share_directory("polibot_sim")
    default_params = os.path.join(share, "config", "simulator.yaml")

    terrain = LaunchConfiguration("terrain")
    suspension = LaunchConfiguration("suspension")
    real_time_factor = LaunchConfiguration("real_time_factor")
    params_file = LaunchConfiguration("params_file")

    return LaunchDescription([
        DeclareLaunchArgument("terrain", default_value="flat",
                              description="terrain name (flat, iso_a .. iso_h, ...)"),
        DeclareLaunchArgument("suspension", default_value="unlocked",
                              description="suspension mode: unlocked or locked"),
        DeclareLaunchArgument("real_time_factor", default_value="1.0",
                              description="sim time / wall time; 0 = as fast as possible"),
        DeclareLaunchArgument("params_file", default_value=default_params,
                              description="YAML parameter file for the simulator node"),
        Node(
            package="polibot_sim",
            executable="simulator",
            output="screen",
            parameters=[
                params_file,
                {
                    "terrain": ParameterValue(terrain, value_type=str),
                    "suspension": ParameterValue(suspension, value_type=str),
                    "real_time_factor": ParameterValue(real_time_factor, value_type=float),
                },
            ],
        ),
    ])
