"""polibot_sim: MuJoCo digital twin of the POLIBOT tracked robot (ament_python package).

The ROS 2 Python wheels (ros-jazzy-*) are not listed in install_requires: on a
full ROS 2 install they come from the distribution, in a venv
scripts/setup_venv.sh installs them.
"""
from glob import glob
from pathlib import Path

from setuptools import find_packages, setup

PACKAGE = "polibot_sim"


def _bags():
    """share/polibot_sim/bags/<bag>/: every bundled field bag, for bag:=NAME (polibot_sim/bags/installed.py)."""
    folders = sorted({str(Path(m).parent) for m in glob("bags/*/metadata.yaml")})
    return [(f"share/{PACKAGE}/bags/{Path(f).name}", sorted(p for p in glob(f"{f}/*") if Path(p).is_file()))
            for f in folders]


setup(
    name=PACKAGE,
    version="0.1.0",
    description="MuJoCo digital twin of the POLIBOT tracked robot, with ROS 2 Jazzy nodes",
    maintainer="POLIBOT twin maintainers",
    maintainer_email="polibot-sim@poliba.it",
    license="Apache-2.0",
    python_requires=">=3.10",
    packages=find_packages(exclude=["test", "test.*"]),
    package_data={"polibot_sim.physics": ["_shear.c", "_shear.h", "_soil.c"]},  # the C sources, built on first use
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", sorted(glob("config/*.yaml") + glob("config/*.json") + glob("config/*.rviz"))),
        (f"share/{PACKAGE}/config/worlds", sorted(glob("config/worlds/*.yaml"))),  # terrain:=vineyard
        (f"share/{PACKAGE}/launch", sorted(glob("launch/*.py"))),
        *_bags(),
    ],
    install_requires=[
        "mujoco>=3.3",
        "numpy",
        "scipy",
        "matplotlib",
        "pyyaml",
        "pymap3d",
        "tqdm",
        "rosbags",
        "mcap",
        "pillow",  # PNG heightmaps (polibot_sim/terrain/heightmap.py)
        "rasterio>=1.4",  # GeoTIFF DEMs: GDAL and PROJ in its wheels (any CRS to WGS84)
    ],
    extras_require={"test": ["pytest", "pytest-xdist", "hypothesis", "ruff"],
                    "cluster": ["ray"]},  # validate --engine ray (polibot_sim/validation/batch.py)
    zip_safe=True,
    entry_points={
        "console_scripts": [
            "polibot-sim = polibot_sim.cli:main",
            "simulator = polibot_sim.nodes.simulator:main",
            "replay = polibot_sim.nodes.replay:main",
            "validator = polibot_sim.nodes.validator:main",
        ],
    },
)
