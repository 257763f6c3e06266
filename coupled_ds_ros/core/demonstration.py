"""Demonstrations: load, validate, and preprocess into the grasp frame (docs/design.md §2.1).

A demonstration is a sequence of timed end-effector poses ``(t_i, x_i, q_i)`` in any frame; its last
pose is the grasp (the attractor). Files:

- CSV with header ``t,x,y,z,qw,qx,qy,qz`` (s, m, scalar-first quaternion), extra columns ignored,
  a UTF-8 byte-order mark and ``#`` comment lines allowed;
- ``.npz`` with arrays ``t`` (N,), ``x`` (N, 3), ``q`` (N, 4, scalar-first); never pickled.

Files in other units or quaternion order load with ``time_scale`` (e.g. 1e-9 for ns stamps),
``position_scale`` (1e-3 for mm) and ``quaternion_order="xyzw"`` (the four quaternion columns, or
``q``'s four entries, hold x, y, z, w). What cannot be a hand demonstration is refused with the
likely cause: a duration over :data:`MAX_DURATION_S` or positions more than :data:`MAX_EXTENT_M`
from the final one.

Preprocessing resamples uniformly in time, makes quaternions sign-continuous and expresses every
pose relative to the last one: ``x′_i = R_Nᵀ(x_i − x_N)``, ``q′_i = q̄_N ⊗ q_i``.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from coupled_ds_ros.core import quaternion as quat

COLUMNS = ("t", "x", "y", "z", "qw", "qx", "qy", "qz")
MIN_SAMPLES = 10
#: quaternions within this of unit norm are normalised silently; others are refused.
UNIT_TOLERANCE = 1e-2
#: a demonstration whose start is closer than this to its end (m) gives the DS no direction.
MIN_DISPLACEMENT_M = 1e-3
#: a hand demonstration lasts less than this (s); longer ones are almost always ns/µs/ms stamps.
MAX_DURATION_S = 3600.0
#: a hand demonstration stays within this distance of its final pose (m); further is mm or cm.
MAX_EXTENT_M = 5.0
QUATERNION_ORDERS = ("wxyz", "xyzw")


class DemonstrationError(ValueError):
    """A demonstration file or array that cannot be used, with the reason (and the file)."""


@dataclass(frozen=True)
class Demonstration:
    """Timed poses: ``t`` (N,) s, ``x`` (N, 3) m, ``q`` (N, 4) unit, scalar-first, sign-continuous."""

    t: np.ndarray
    x: np.ndarray
    q: np.ndarray

    @property
    def duration_s(self) -> float:
        return float(self.t[-1] - self.t[0])


@dataclass(frozen=True)
class GraspFrameDemonstration:
    """A resampled demonstration in its grasp frame G (ends exactly at ``(0, q_I)``).

    ``anchor_x``, ``anchor_q`` are the pose of G in the original frame (the last demonstrated pose),
    so original-frame poses are ``x = anchor_x + R(anchor_q) x′``, ``q = anchor_q ⊗ q′``.
    """

    t: np.ndarray
    x: np.ndarray
    q: np.ndarray
    anchor_x: np.ndarray
    anchor_q: np.ndarray

    @property
    def duration_s(self) -> float:
        return float(self.t[-1] - self.t[0])

    def to_original_frame(self, x: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Grasp-frame poses (…, 3), (…, 4) → the demonstration's own frame."""
        return self.anchor_x + quat.rotate(self.anchor_q, x), quat.mul(self.anchor_q, q)

    def from_original_frame(self, x: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Poses in the demonstration's own frame → grasp frame G."""
        qa = quat.conj(self.anchor_q)
        return quat.rotate(qa, np.asarray(x, dtype=float) - self.anchor_x), quat.mul(qa, q)


def validate(t: np.ndarray, x: np.ndarray, q: np.ndarray, source: str = "demonstration") -> Demonstration:
    """Check shapes, finiteness, time order, quaternion norms and motion; return a clean copy.

    Raises:
        DemonstrationError: naming ``source`` and the first problem found.
    """
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    q = np.asarray(q, dtype=float)

    def fail(message: str) -> DemonstrationError:
        return DemonstrationError(f"{source}: {message}")

    if t.ndim != 1 or x.shape != (len(t), 3) or q.shape != (len(t), 4):
        raise fail(f"expected t (N,), x (N, 3), q (N, 4); got {t.shape}, {x.shape}, {q.shape}")
    if len(t) < MIN_SAMPLES:
        raise fail(f"too short: {len(t)} samples, at least {MIN_SAMPLES} are needed")
    for name, arr in (("t", t), ("x", x), ("q", q)):
        bad = ~np.isfinite(arr).reshape(len(t), -1).all(axis=1)
        if np.any(bad):
            raise fail(f"non-finite value in {name} at sample {int(np.argmax(bad))}")
    dt = np.diff(t)
    if np.any(dt <= 0):
        i = int(np.argmax(dt <= 0)) + 1
        raise fail(f"time is not strictly increasing at sample {i} (t = {t[i - 1]:.6g}, then {t[i]:.6g})")
    duration = float(t[-1] - t[0])
    if duration > MAX_DURATION_S:
        scale = next((f for f in (1e-3, 1e-6, 1e-9) if duration * f <= 600.0), 1e-9)
        unit = {1e-3: "ms", 1e-6: "µs", 1e-9: "ns"}[scale]
        raise fail(
            f"lasts {duration:.4g} s, more than {MAX_DURATION_S / 3600:.0f} h: not a hand demonstration; "
            f"timestamps in {unit}? rescale them with --time-scale {scale:g}"
        )
    extent = float(np.max(np.linalg.norm(x - x[-1], axis=1)))
    if extent > MAX_EXTENT_M:
        raise fail(
            f"positions reach {extent:.4g} m from the final one, more than {MAX_EXTENT_M:g} m: not a hand "
            "demonstration; positions in mm (Vicon's unit)? rescale them with --position-scale 0.001 "
            "(0.01 for cm)"
        )
    norms = np.linalg.norm(q, axis=1)
    if np.any(norms < 1e-9):
        raise fail(f"zero quaternion at sample {int(np.argmax(norms < 1e-9))}")
    off = np.abs(norms - 1.0) > UNIT_TOLERANCE
    if np.any(off):
        i = int(np.argmax(off))
        raise fail(f"non-unit quaternion at sample {i} (norm {norms[i]:.4f}); expected scalar-first qw,qx,qy,qz")
    q = quat.make_continuous(q / norms[:, None])
    displacement = float(np.linalg.norm(x[0] - x[-1]))
    if displacement < MIN_DISPLACEMENT_M:
        raise fail(
            f"does not move: start and end positions are {displacement * 1e3:.3f} mm apart "
            f"(at least {MIN_DISPLACEMENT_M * 1e3:.0f} mm needed)"
        )
    return Demonstration(t - t[0], x.copy(), q)


def rotation_from_final(q: np.ndarray) -> np.ndarray:
    """Angle (rad, in [0, 2π]) of each pose's rotation relative to the last one, ``q̄_N ⊗ q_i``, with
    the sign followed continuously back from the identity at the end (so a demonstration that turns
    200° towards its final pose reads 200° at its start, not the canonical 160°)."""
    q = np.asarray(q, dtype=float)
    rel = quat.make_continuous(quat.mul(quat.conj(q[-1]), q)[::-1])[::-1]
    return 2.0 * np.arctan2(np.linalg.norm(rel[:, 1:], axis=1), rel[:, 0])


def check_rotation_range(demo: Demonstration, source: str = "demonstration") -> None:
    """Refuse a demonstration whose orientation is ever more than 180° from its final one.

    The latent orientation of A is ``(q′_1)^s`` with the canonical log (docs/design.md §2.2): it lives in the
    ball ‖log q‖ ≤ π/2 and turns at most 180°, the shortest way. A demonstration turning θ > 180°
    towards its grasp leaves A turning 360° − θ the other way, so g1 = q′_B ⊗ q̄_A would have to make
    a full turn along the path; the greedy fit, whose distances and corrections are sign-invariant
    (shortest way), cannot build it: such fits ended 170–179° off and spun at 20–120 rad/s.

    Raises:
        DemonstrationError: naming the last time (and sample) at which the relative rotation is over
            180°, and the two ways out (trim the demonstration after it, or re-choose the final pose).
    """
    theta = rotation_from_final(demo.q)
    over = np.flatnonzero(theta > np.pi)
    if len(over) == 0:
        return
    i = int(over[-1])
    raise DemonstrationError(
        f"{source}: the orientation is more than 180° from the final pose until t = {demo.t[i]:.3f} s "
        f"(sample {i}; {np.degrees(theta.max()):.1f}° at most), and the DS turns at most 180° towards the "
        f"grasp (the shortest way); trim the demonstration to start after t = {demo.t[i]:.3f} s, or choose "
        "a final pose less than 180° from every earlier one"
    )


def _reorder(q: np.ndarray, quaternion_order: str) -> np.ndarray:
    if quaternion_order not in QUATERNION_ORDERS:
        orders = ", ".join(QUATERNION_ORDERS)
        raise DemonstrationError(f"quaternion order must be one of {orders}, got {quaternion_order!r}")
    if quaternion_order == "xyzw" and q.ndim == 2 and q.shape[1] == 4:
        return quat.from_xyzw(q)
    return q  # wrong shapes are reported by validate


def _positive_scale(name: str, value: float) -> float:
    value = float(value)
    if not (np.isfinite(value) and value > 0.0):
        raise DemonstrationError(f"{name} must be a positive number, got {value:g}")
    return value


def load_demonstration(
    path: str | Path, time_scale: float = 1.0, position_scale: float = 1.0, quaternion_order: str = "wxyz"
) -> Demonstration:
    """Read a demonstration from CSV or ``.npz`` (see module docstring); clear errors name the file.

    Args:
        time_scale: seconds per unit of the file's time column (1e-9 for ns stamps).
        position_scale: metres per unit of the file's positions (1e-3 for mm).
        quaternion_order: ``"wxyz"`` (scalar-first, the default) or ``"xyzw"`` (the four quaternion
            values are x, y, z, w, whatever the header calls them).
    """
    path = Path(path)
    ts = _positive_scale("time scale", time_scale)
    ps = _positive_scale("position scale", position_scale)
    if path.is_dir():
        raise DemonstrationError(f"{path}: is a directory, not a demonstration file")
    if not path.is_file():
        raise DemonstrationError(f"{path}: no such demonstration file")
    t, x, q = _read_npz(path) if path.suffix == ".npz" else _read_csv(path)
    return validate(t * ts, x * ps, _reorder(q, quaternion_order), source=str(path))


def is_zip_file(path: Path) -> bool:
    """True when the file starts like a zip archive (every ``.npz`` does)."""
    try:
        with path.open("rb") as f:
            return f.read(4) == b"PK\x03\x04"
    except OSError:
        return False


def _read_npz(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    if not is_zip_file(path):
        raise DemonstrationError(f"{path}: not an .npz (zip) archive; a CSV file named .npz? rename it to .csv")
    try:
        with np.load(path, allow_pickle=False) as data:
            missing = [k for k in ("t", "x", "q") if k not in data.files]
            if missing:
                raise DemonstrationError(f"{path}: missing arrays {missing} (needs t, x, q)")
            t, x, q = (np.asarray(data[k], dtype=float) for k in ("t", "x", "q"))
    except DemonstrationError:
        raise
    except Exception as exc:  # zip, header or dtype problems: all say "not a readable npz"
        raise DemonstrationError(f"{path}: not a readable .npz demonstration ({exc})") from exc
    return t, x, q


def _read_csv(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    try:
        # utf-8-sig: Excel's "CSV UTF-8" starts with a byte-order mark.
        with path.open(newline="", encoding="utf-8-sig") as f:
            numbered = ((n, line) for n, line in enumerate(f, start=1) if not line.lstrip().startswith("#"))
            first = next(((n, line) for n, line in numbered if line.strip()), None)
            if first is None:
                raise DemonstrationError(f"{path}: empty file (expected a header {','.join(COLUMNS)} and rows)")
            header_no, header_line = first
            header = [h.strip() for h in next(csv.reader([header_line]))]
            missing = [c for c in COLUMNS if c not in header]
            if missing:
                raise DemonstrationError(
                    f"{path}: missing columns {missing}; the header must contain {','.join(COLUMNS)}"
                )
            idx = [header.index(c) for c in COLUMNS]
            rows = []
            for line_no, line in numbered:
                row = next(csv.reader([line]), [])
                if not row or all(not cell.strip() for cell in row):
                    continue
                try:
                    rows.append([float(row[i]) for i in idx])
                except (ValueError, IndexError) as exc:
                    raise DemonstrationError(f"{path}:{line_no}: not a row of numbers ({exc})") from exc
    except UnicodeDecodeError as exc:
        raise DemonstrationError(f"{path}: not a text CSV file ({exc})") from exc
    if not rows:
        raise DemonstrationError(f"{path}: no data rows after the header (line {header_no})")
    data = np.asarray(rows, dtype=float).reshape(-1, len(COLUMNS))
    return data[:, 0], data[:, 1:4], data[:, 4:8]


def save_demonstration_csv(path: str | Path, t: np.ndarray, x: np.ndarray, q: np.ndarray) -> None:
    """Write ``t,x,y,z,qw,qx,qy,qz`` rows (full float precision)."""
    data = np.column_stack([t, x, q])
    np.savetxt(path, data, delimiter=",", header=",".join(COLUMNS), comments="", fmt="%.9g")


def to_grasp_frame(demo: Demonstration, n_samples: int = 200) -> GraspFrameDemonstration:
    """Resample uniformly in time (positions linearly, orientations by slerp) and express every pose
    in the frame of the last one, so the series ends exactly at ``(0, q_I)``."""
    if not 10 <= n_samples <= 5000:
        raise DemonstrationError(f"n_samples must be in [10, 5000], got {n_samples}")
    t_new = np.linspace(demo.t[0], demo.t[-1], n_samples)
    x_new = np.column_stack([np.interp(t_new, demo.t, demo.x[:, k]) for k in range(3)])
    slerp = Slerp(demo.t, Rotation.from_quat(quat.to_xyzw(demo.q)))
    q_new = quat.make_continuous(quat.from_xyzw(slerp(t_new).as_quat()))
    if np.dot(q_new[0], demo.q[0]) < 0:
        q_new = -q_new
    anchor_x = x_new[-1].copy()
    anchor_q = q_new[-1].copy()
    qa = quat.conj(anchor_q)
    x_g = quat.rotate(qa, x_new - anchor_x)
    q_g = quat.mul(qa, q_new)
    x_g[-1] = 0.0
    q_g[-1] = quat.IDENTITY
    # Continuity runs backwards from the exact identity at the end.
    q_g = quat.make_continuous(q_g[::-1])[::-1]
    return GraspFrameDemonstration(t_new - t_new[0], x_g, q_g, anchor_x, anchor_q)
