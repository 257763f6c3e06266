#!/usr/bin/env python3
"""Register an editable (pip -e) checkout in an ament prefix, the way colcon lays out an install.

pip's editable installs skip ``data_files`` and put console scripts in ``bin/``; ROS tools expect
``share/ament_index/resource_index/packages/<pkg>``, ``share/<pkg>/...`` and ``lib/<pkg>/<exe>``.
This links those paths in PREFIX to the checkout and to ``PREFIX/bin``, so ``ament_index_python``,
``ros2 run`` and ``ros2 launch`` find the package while the code stays editable.

Directories (``config``, ``launch``, ``urdf``) become real directories of per-file links: ros2launch
finds ``ros2 launch <pkg> <file>`` with ``os.walk`` over the share directory, which does not follow a
directory symlink. A file added to one of them later needs this script to run again (``make setup``).

Usage: ament_dev_install.py PREFIX
"""

import os
import sys
from pathlib import Path

PACKAGE = "coupled_ds_ros"
EXECUTABLES = ("target_node", "ds_node", "ik_node", "grasp_controller", "lifecycle_manager", "fake_vicon", "ur5e_sim",
               "ur5e_mujoco", "grasp_sim", "coupled-ds")
SHARED = ("package.xml", "config", "launch", "urdf")


def _link(target: Path, link: Path) -> None:
    link.parent.mkdir(parents=True, exist_ok=True)
    if link.is_symlink() or link.exists():
        link.unlink()
    link.symlink_to(target)


def _link_tree(source: Path, dest: Path) -> None:
    """Mirror ``source`` in ``dest`` as real directories holding one symlink per file."""
    if dest.is_symlink() or dest.is_file():
        dest.unlink()  # an older layout linked the whole directory
    dest.mkdir(parents=True, exist_ok=True)
    for entry in dest.iterdir():  # links to files that no longer exist in the checkout
        if entry.is_symlink() and not (source / entry.name).exists():
            entry.unlink()
    for item in sorted(source.iterdir()):
        if item.name == "__pycache__":
            continue
        if item.is_dir():
            _link_tree(item, dest / item.name)
        else:
            _link(item, dest / item.name)


def main() -> int:
    if len(sys.argv) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    prefix = Path(sys.argv[1]).resolve()
    checkout = Path(__file__).resolve().parent.parent
    marker = prefix / "share/ament_index/resource_index/packages" / PACKAGE
    marker.parent.mkdir(parents=True, exist_ok=True)
    marker.write_text("")
    for name in SHARED:
        source, dest = checkout / name, prefix / "share" / PACKAGE / name
        if source.is_dir():
            _link_tree(source, dest)
        else:
            _link(source, dest)
    for exe in EXECUTABLES:
        script = prefix / "bin" / exe
        if not script.exists():
            print(f"error: {script} is missing; run 'pip install -e .' first", file=sys.stderr)
            return 1
        _link(script, prefix / "lib" / PACKAGE / exe)
    print(f"registered {PACKAGE} in the ament index at {prefix} ({os.path.relpath(checkout)})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
