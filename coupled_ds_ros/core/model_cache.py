"""A fitted model cached on disk, so a node that fits its demonstration at start-up fits it once.

The key is a SHA-256 of what determines the fit: the demonstration file's bytes, the settings
(``DSSettings`` with its ``FitSettings``, as their repr) and the source of the modules that compute the fit
(a change to the fitting code refits). The model is stored with :func:`~coupled_ds_ros.core.model_io.save_model`
as ``<key>.npz`` in :func:`default_cache_dir` (``$ROS_HOME/coupled_ds_ros/models``, ``~/.ros/...`` when
``ROS_HOME`` is unset: where ROS keeps per-user data), written to a temporary file and renamed, so a reader
never sees half a file. A cached file that cannot be read is fitted again and replaced, with a warning; a
cache directory that cannot be written is a warning, not an error (the fit is used all the same).
"""

from __future__ import annotations

import hashlib
import os
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from coupled_ds_ros.core.coupled_ds import CoupledDS, DSSettings
from coupled_ds_ros.core.demonstration import load_demonstration
from coupled_ds_ros.core.model_io import ModelFileError, load_model, save_model

__all__ = ["cache_key", "default_cache_dir", "fit_cached"]

#: the modules whose code decides the fitted model (their source is part of the key)
_FIT_MODULES = ("coupled_ds.py", "diffeomorphism.py", "_kernels.py", "greedy_fit_kernel.py", "demonstration.py",
                "quaternion.py", "model_io.py")


def default_cache_dir() -> Path:
    """``$ROS_HOME/coupled_ds_ros/models`` (``~/.ros`` when ``ROS_HOME`` is unset)."""
    ros_home = os.environ.get("ROS_HOME") or str(Path.home() / ".ros")
    return Path(ros_home) / "coupled_ds_ros" / "models"


def cache_key(demonstration: bytes, settings: DSSettings) -> str:
    """The hex SHA-256 of the demonstration's bytes, the settings and the fitting code."""
    h = hashlib.sha256()
    h.update(demonstration)
    h.update(repr(settings).encode())
    here = Path(__file__).resolve().parent
    for name in _FIT_MODULES:
        h.update((here / name).read_bytes())
    return h.hexdigest()


def fit_cached(demonstration_path: str | Path, settings: DSSettings, cache_dir: Path | None = None,
               warn: Callable[[str], None] = print) -> tuple[CoupledDS, str]:
    """The model of ``demonstration_path`` fitted with ``settings``: loaded from the cache, or fitted and
    stored there. Returns (model, where it came from, for the log). Errors of the demonstration itself
    (:class:`~coupled_ds_ros.core.demonstration.DemonstrationError`) and of the fit propagate."""
    demo_path = Path(demonstration_path)
    cache_dir = default_cache_dir() if cache_dir is None else Path(cache_dir)
    path = cache_dir / f"{cache_key(demo_path.read_bytes(), settings)}.npz"
    if path.is_file():
        try:
            return load_model(path), f"fitted to {demo_path}, loaded from the cache {path}"
        except (ModelFileError, OSError) as exc:
            warn(f"the cached model {path} cannot be used ({exc}): fitting {demo_path} again")
    t0 = time.perf_counter()
    ds = CoupledDS.fit(load_demonstration(demo_path), settings)
    source = f"fitted to {demo_path} in {time.perf_counter() - t0:.2f} s"
    try:
        cache_dir.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=cache_dir, suffix=".npz", delete=False) as tmp:
            tmp_path = Path(tmp.name)
        save_model(tmp_path, ds)
        os.replace(tmp_path, path)
        source += f", cached as {path}"
    except OSError as exc:
        if "tmp_path" in locals():
            tmp_path.unlink(missing_ok=True)
        warn(f"could not cache the fitted model in {cache_dir} ({exc}): the next start fits again")
    return ds, source
