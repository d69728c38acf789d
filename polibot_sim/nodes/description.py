"""The simulator's robot description and transforms, as ``robot_state_publisher`` gives them.

* ``/robot_description`` (``std_msgs/String``, reliable, transient local, depth 1): the URDF of the running
  twin (:mod:`polibot_sim.model.urdf`), published once; late subscribers get it from the durable queue.
* ``/tf_static`` (transient local): ``base_link`` -> ``imu_link``, ``gps_link``, ``gps_aux_link`` and the
  road-wheel axles (fixed joints of the URDF).
* ``/tf``: ``odom -> base_link`` with every ground-truth sample (the pose of ``/ground_truth/odom``, same stamp)
  and the joint frames from every joint state (sprockets and suspension, same stamp as ``/joint_states``).

TF needs ``tf2_msgs``, which every ROS 2 install has but the pip-only venv lacks (no wheel on PyPI): there
the node says once that it skips TF and publishes the description alone.
"""
from __future__ import annotations

from geometry_msgs.msg import TransformStamped
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

from ..model.urdf import joint_transforms, robot_tree, static_transforms, to_urdf

LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
TF_QOS = QoSProfile(depth=100)


def transform(stamp, parent: str, child: str, xyz, quat_wxyz) -> TransformStamped:
    t = TransformStamped()
    t.header.stamp = stamp
    t.header.frame_id, t.child_frame_id = parent, child
    t.transform.translation.x, t.transform.translation.y, t.transform.translation.z = (float(v) for v in xyz)
    r = t.transform.rotation
    r.w, r.x, r.y, r.z = (float(v) for v in quat_wxyz)
    return t


def tf_message_type():
    """``tf2_msgs/msg/TFMessage``, or None where ``tf2_msgs`` is not installed."""
    try:
        from tf2_msgs.msg import TFMessage
    except ImportError:
        return None
    return TFMessage


class DescriptionPublisher:
    """Publishes the URDF and, where tf2_msgs exists, TF for a simulator node (call :meth:`odom` and
    :meth:`joints` when the node publishes ground truth and joint states)."""

    def __init__(self, node, model, joint_names, odom_frame: str = "odom"):
        self.node = node
        self.tree = robot_tree(model, list(joint_names))
        self.odom_frame = odom_frame
        self.pub_desc = node.create_publisher(String, "/robot_description", LATCHED)
        self.pub_desc.publish(String(data=to_urdf(self.tree)))
        self.tf_type = tf_message_type()
        if self.tf_type is None:
            node.get_logger().info("tf2_msgs is not installed (pip-only environment): /tf and /tf_static are not "
                                   "published; /robot_description is")
            return
        self.pub_tf = node.create_publisher(self.tf_type, "/tf", TF_QOS)
        self.pub_static = node.create_publisher(self.tf_type, "/tf_static", LATCHED)
        stamp = node.get_clock().now().to_msg()
        self.pub_static.publish(self.tf_type(transforms=[transform(stamp, *t) for t in static_transforms(self.tree)]))

    def odom(self, stamp, position, orientation_wxyz) -> None:
        """``odom -> base_link`` at *stamp* (the ground truth's pose)."""
        if self.tf_type is not None:
            self.pub_tf.publish(self.tf_type(transforms=[transform(stamp, self.odom_frame, "base_link", position,
                                                                   orientation_wxyz)]))

    def joints(self, stamp, names, positions) -> None:
        """The joint frames at *stamp* from a joint state."""
        if self.tf_type is not None:
            ts = [transform(stamp, *t) for t in joint_transforms(self.tree, names, positions)]
            if ts:
                self.pub_tf.publish(self.tf_type(transforms=ts))
