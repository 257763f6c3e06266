"""Where the package's shared files (config/, urdf/, launch/) live, on every install path.

A colcon or pip install puts them under ``<prefix>/share/coupled_ds_ros`` (found through the ament
index); a source checkout used in place has them next to the package directory.
"""

from __future__ import annotations

from pathlib import Path

PACKAGE = "coupled_ds_ros"


def share_dir() -> Path:
    """The package share directory; the source tree when the ament index does not know the package."""
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

        try:
            return Path(get_package_share_directory(PACKAGE))
        except (PackageNotFoundError, OSError, ValueError, LookupError):
            pass
    except ImportError:
        pass
    return Path(__file__).resolve().parent.parent


def config_file(name: str) -> Path:
    """``share/coupled_ds_ros/config/<name>``."""
    return share_dir() / "config" / name


def urdf_file(name: str = "ur5e.urdf") -> Path:
    """``share/coupled_ds_ros/urdf/<name>``."""
    return share_dir() / "urdf" / name
