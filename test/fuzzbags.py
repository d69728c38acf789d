"""Short synthetic field bags for the hostile-input tests: a straight run the twin can follow, a few
seconds long, so that one validation takes well under a second."""
import math

from polibot_sim.bags import FieldBagWriter

JOINTS = ["left_sprocket_joint", "right_sprocket_joint"]
LAT0, LON0, ALT0 = 44.956833, 7.557210, 240.0
OMEGA = 10.0  # rad/s at both sprockets: 0.84 m/s straight ahead (east) with the 83.8 mm sprocket
SPEED = OMEGA * 0.0838


def moving_bag(path, T: float = 3.0, storage: str = "mcap", compress: bool = True, rates=None):
    """IMU 100 Hz, joint states 50 Hz, fixes and battery 10 Hz, 0.84 m/s east; returns the path."""
    r = {"imu": 100, "joints": 50, "gps": 10, "battery": 10, **(rates or {})}
    events = sorted((k / hz, i, s) for i, (s, hz) in enumerate(r.items()) for k in range(int(T * hz)))
    m_per_deg_lon = 111_320.0 * math.cos(math.radians(LAT0))
    with FieldBagWriter(path, storage=storage, compress=compress) as w:
        for t, _, s in events:
            if s == "imu":
                w.imu(t, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 9.81), cov=(1e-4, 1e-5, 1e-3))
            elif s == "joints":
                a = OMEGA * max(t - 0.3, 0.0)  # standing for 0.3 s, then driving
                w.joint_state(t, JOINTS, [a, a], [OMEGA if t > 0.3 else 0.0] * 2, [1.0, 1.0])
            elif s == "gps":
                x = SPEED * max(t - 0.3, 0.0)
                w.fix("/gps/fix", t, LAT0, LON0 + x / m_per_deg_lon, ALT0, cov=(1e-4, 1e-4, 1e-3))
            elif s == "battery":
                w.battery(t, 25.0, 2.0 if t < 0.3 else 6.0)
    return path
