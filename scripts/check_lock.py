"""Compare the installed distributions with requirements.lock; print the key versions (exit 1 on a mismatch)."""
import re
import sys
from importlib import metadata

KEY = ("mujoco", "numpy", "scipy", "rosbags", "mcap", "ros-jazzy-rclpy", "pytest")


def canon(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def main(lock_path: str) -> int:
    pins = dict(re.findall(r"^([A-Za-z0-9_.\-]+)==(\S+)", open(lock_path).read(), re.M))
    pins = {canon(k): v for k, v in pins.items()}
    have = {canon(d.metadata["Name"]): d.version for d in metadata.distributions() if d.metadata["Name"]}
    bad = [f"{n} {have.get(n, 'missing')} (lock {v})" for n, v in sorted(pins.items()) if have.get(n) != v]
    if bad:
        print("setup_venv.sh: installed versions differ from requirements.lock: " + ", ".join(bad), file=sys.stderr)
        return 1
    keys = " ".join(f"{k}=={pins[k]}" for k in KEY if k in pins)
    print(f"setup_venv.sh: {len(pins)} packages as in requirements.lock: {keys}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
