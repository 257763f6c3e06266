"""Save and load a fitted :class:`~coupled_ds_ros.core.coupled_ds.CoupledDS` as ``.npz`` (no pickle).

The file holds plain arrays: both step tables, P, timing, the resampled grasp-frame demonstration
and its anchor pose, the settings as JSON, and ``format_version``. Anything missing, malformed or
non-finite gives a :class:`ModelFileError` naming the file and the problem.
"""

from __future__ import annotations

import dataclasses
import json
import zipfile
from pathlib import Path

import numpy as np

from coupled_ds_ros.core.coupled_ds import CoupledDS, DSSettings
from coupled_ds_ros.core.demonstration import GraspFrameDemonstration, is_zip_file
from coupled_ds_ros.core.diffeomorphism import FitReport, FitSettings, PoseDiffeomorphism

FORMAT_VERSION = 1
#: settings keys of files written before the renames (old name → new name), still read
_RENAMED_DS_KEYS = {"beta": "orientation_gain_per_s"}
_RENAMED_FIT_KEYS = {"beta": "position_step_fraction", "beta_q": "orientation_step_fraction"}
_PHI_FIELDS = ("kind", "center", "vector", "width")
_ARRAYS = (
    *(f"phi1_{f}" for f in _PHI_FIELDS),
    *(f"phi2_{f}" for f in _PHI_FIELDS),
    "P", "v_lat", "r0_m", "demo_t", "demo_x", "demo_q", "anchor_x", "anchor_q", "settings_json",
    "reports_json", "format_version",
)  # fmt: skip


class ModelFileError(ValueError):
    """A model file that cannot be used, with the file name and the reason."""


def save_model(path: str | Path, ds: CoupledDS) -> Path:
    """Write ``ds`` to ``path`` (``.npz`` is appended if missing); returns the path written."""
    path = Path(path)
    if path.suffix != ".npz":
        path = path.with_name(path.name + ".npz")
    arrays: dict[str, np.ndarray] = {}
    for name, phi in (("phi1", ds.phi1), ("phi2", ds.phi2)):
        for f in _PHI_FIELDS:
            arrays[f"{name}_{f}"] = np.asarray(getattr(phi, f))
    reports = {k: {f.name: getattr(r, f.name) for f in dataclasses.fields(r) if f.name != "history"}
               for k, r in ds.fit_reports.items()}  # fmt: skip
    arrays.update(
        P=ds.P,
        v_lat=np.float64(ds.v_lat),
        r0_m=np.float64(ds.r0_m),
        demo_t=ds.demo.t,
        demo_x=ds.demo.x,
        demo_q=ds.demo.q,
        anchor_x=ds.demo.anchor_x,
        anchor_q=ds.demo.anchor_q,
        settings_json=np.array(json.dumps(dataclasses.asdict(ds.settings))),
        reports_json=np.array(json.dumps(reports)),
        format_version=np.int64(FORMAT_VERSION),
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, **arrays)
    return path


def load_model(path: str | Path) -> CoupledDS:
    """Read a model written by :func:`save_model`.

    Raises:
        ModelFileError: missing file, not an npz, wrong version, missing/ill-shaped/non-finite arrays.
    """
    path = Path(path)
    if path.is_dir():
        raise ModelFileError(f"{path}: is a directory, not a model file")
    if not path.is_file():
        raise ModelFileError(f"{path}: no such model file")
    if not is_zip_file(path):
        raise ModelFileError(f"{path}: not a model file (an .npz file is a zip archive; this one is not)")
    try:
        with np.load(path, allow_pickle=False) as data:
            missing = [k for k in _ARRAYS if k not in data.files]
            if missing:
                raise ModelFileError(f"{path}: not a coupled_ds_ros model (missing {', '.join(missing)})")
            a = {k: data[k] for k in _ARRAYS}
    except ModelFileError:
        raise
    except (zipfile.BadZipFile, OSError, ValueError, EOFError, KeyError) as exc:
        raise ModelFileError(f"{path}: not a readable model file ({type(exc).__name__}: {exc})") from exc
    try:
        version = int(a["format_version"])
    except (TypeError, ValueError) as exc:
        raise ModelFileError(f"{path}: format_version is not an integer ({exc})") from exc
    if version != FORMAT_VERSION:
        raise ModelFileError(f"{path}: model format version {version}, this build reads {FORMAT_VERSION}")
    try:
        settings_dict = _renamed(json.loads(str(a["settings_json"])), _RENAMED_DS_KEYS)
        fit = FitSettings(**_renamed(settings_dict.pop("fit"), _RENAMED_FIT_KEYS))
        settings = DSSettings(**settings_dict, fit=fit)
        reports = {k: FitReport(**v) for k, v in json.loads(str(a["reports_json"])).items()}
        phis = [
            PoseDiffeomorphism(
                np.asarray(a[f"{n}_kind"], dtype=np.int64),
                *(np.asarray(a[f"{n}_{f}"], dtype=float) for f in _PHI_FIELDS[1:]),
            )
            for n in ("phi1", "phi2")
        ]
        demo = GraspFrameDemonstration(
            *(np.asarray(a[k], dtype=float) for k in ("demo_t", "demo_x", "demo_q", "anchor_x", "anchor_q"))
        )
        P = np.asarray(a["P"], dtype=float)
        v_lat, r0 = float(a["v_lat"]), float(a["r0_m"])
    except (ValueError, TypeError, KeyError, AttributeError) as exc:
        raise ModelFileError(f"{path}: malformed model ({exc})") from exc
    for name, arr in (("P", P), ("demo_x", demo.x), ("demo_q", demo.q), ("v_lat", v_lat), ("r0_m", r0)):
        if not np.all(np.isfinite(arr)):
            raise ModelFileError(f"{path}: non-finite values in {name}")
    if P.shape != (3, 3) or np.any(np.linalg.eigvalsh(0.5 * (P + P.T)) >= 0) or not np.allclose(P, P.T):
        raise ModelFileError(f"{path}: P must be a symmetric negative definite 3x3 matrix")
    if not (v_lat > 0 and r0 > 0):
        raise ModelFileError(f"{path}: v_lat and r0_m must be positive (got {v_lat}, {r0})")
    if demo.x.shape != (len(demo.t), 3) or demo.q.shape != (len(demo.t), 4):
        raise ModelFileError(f"{path}: demonstration arrays have inconsistent shapes")
    for n, phi in zip(("phi1", "phi2"), phis, strict=True):
        if phi.invertibility_margin() >= 1.0:
            raise ModelFileError(f"{path}: {n} violates the invertibility bound ρ‖v‖ < √(e/2)")
    return CoupledDS(phis[0], phis[1], P, v_lat, r0, demo, settings, reports)


def _renamed(settings: dict, renames: dict[str, str]) -> dict:
    """``settings`` with the keys of an older file under their current names (a current key wins)."""
    out = dict(settings)
    for old, new in renames.items():
        if old in out:
            value = out.pop(old)
            out.setdefault(new, value)
    return out
