"""Field bags: rosbag2 recordings (MCAP or SQLite3) of POLIBOT's topics (shared/reference/interface.md).

* :func:`read_field_bag` turns a bag into numpy streams (:class:`FieldData`), using what is usable and
  saying what it skipped; :class:`BagError` (a :class:`~polibot_sim.errors.UserError`) when the bag is
  unusable, with one line naming the file.
* :class:`FieldBagWriter` writes real rosbag2 bags of the same topics, atomically.
* :class:`BagSource` is the low-level, truncation-tolerant message iterator the two above and the
  ``replay`` node share.
"""
from .reader import (
    STREAM_TOPICS,
    BagError,
    BagSource,
    BatteryData,
    CmdVelData,
    FieldData,
    FixData,
    ImuData,
    JointData,
    PairData,
    bag_duration,
    read_field_bag,
)
from .writer import EPOCH_OFFSET_NS, FieldBagWriter

__all__ = [
    "STREAM_TOPICS", "BagError", "BagSource", "BatteryData", "CmdVelData", "FieldData", "FixData", "ImuData",
    "JointData", "PairData", "bag_duration", "read_field_bag", "EPOCH_OFFSET_NS", "FieldBagWriter",
]
