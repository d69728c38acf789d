"""The field bags shipped with the package, and what a ``bag:=`` argument names.

``setup.py`` installs the repository's ``bags/`` into ``<prefix>/share/polibot_sim/bags/`` (a bag a folder), so
``ros2 launch polibot_sim live_validation.launch.py bag:=asphalt_turns`` and ``replay --ros-args -p
bag:=asphalt_turns`` work from any directory.  :func:`resolve_bag` is the one rule, for the launch file and the
replay node alike:

1. a path that exists (absolute, or relative to the current directory) is that bag;
2. else a bare name (no directory part) of a bag in a share folder is the installed bag;
3. else one line naming the value, the folders looked in and the bags they hold.
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

from ..errors import UserError

PACKAGE = "polibot_sim"
SOURCE_BAGS = Path(__file__).resolve().parents[2] / "bags"  # the source tree's (an editable install's too)


def bag_folders(share: str | Path | None = None) -> list[Path]:
    """Where installed bags are looked for: ``share``/bags when a share folder is given (a launch file's
    ``get_package_share_directory``), else the source tree's bags/ and ``share/polibot_sim/bags`` under every
    AMENT_PREFIX_PATH entry (a sourced ROS workspace), then under sys.prefix (a pip install)."""
    if share is not None:
        return [Path(share) / "bags"]
    prefixes = [*os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep), sys.prefix]
    return [SOURCE_BAGS] + [Path(p) / "share" / PACKAGE / "bags" for p in prefixes if p]


def installed_bags(share: str | Path | None = None) -> dict[str, Path]:
    """name -> folder of every bag (a folder holding a metadata.yaml) in :func:`bag_folders`, the first of a name."""
    out: dict[str, Path] = {}
    for folder in bag_folders(share):
        if folder.is_dir():
            for meta in sorted(folder.glob("*/metadata.yaml")):
                out.setdefault(meta.parent.name, meta.parent)
    return out


def resolve_bag(value: str, share: str | Path | None = None) -> Path:
    """The bag *value* names (see the module docstring), as an absolute path."""
    value = str(value).strip()
    if not value:
        raise UserError("bag = ''; expected a bag: a path, or the name of an installed bag "
                        f"({', '.join(installed_bags(share)) or 'none installed'})")
    p = Path(value).expanduser()
    if p.exists():
        return p.resolve()
    bags = installed_bags(share)
    if p.name == value and value in bags:
        return bags[value].resolve()
    where = ", ".join(str(f) for f in bag_folders(share))
    raise UserError(f"bag = {value!r}: no such file or folder, nor an installed bag (in {where}: "
                    f"{', '.join(bags) or 'none'})")
