"""How good is a fitted DS: reproduction, convergence from random starts, per-tick time.

Metrics (docs/design.md §6.3): position errors in m (time-aligned and DTW), orientation errors as the full
rotation angle θ in rad, convergence rate from random starts, wall times in s or µs. All poses are
in the grasp frame G of the demonstration (space B).
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass

import numpy as np

from coupled_ds_ros.core import quaternion as quat
from coupled_ds_ros.core._kernels import jit
from coupled_ds_ros.core.coupled_ds import CoupledDS, Rollout

#: convergence tolerances used throughout: 1 mm and 0.01 rad.
TOL_POSITION_M = 1e-3
TOL_ORIENTATION_RAD = 1e-2


@dataclass
class Reproduction:
    """Rollout from the demonstration's first pose compared with the demonstration."""

    position_rmse_m: float
    position_max_m: float
    dtw_position_m: float  # DTW sum / N, rollout sampled at the demonstration's times
    orientation_mean_rad: float
    orientation_max_rad: float
    time_to_1cm_s: float
    demo_time_to_1cm_s: float
    duration_s: float
    rollout: Rollout


@dataclass
class Convergence:
    """Rollouts from random starts: how many reached the attractor, how fast, V monotone."""

    n_starts: int
    n_converged: int
    max_time_s: float
    median_time_s: float
    lyapunov_increase_max: float
    rollout: Rollout

    @property
    def rate(self) -> float:
        return self.n_converged / self.n_starts


def reproduce(ds: CoupledDS, dt_s: float = 0.002, duration_factor: float = 1.5) -> Reproduction:
    """Roll out from the demonstration's start and compare at the demonstration's sample times."""
    demo = ds.demo
    r = ds.rollout(demo.x[:1], demo.q[:1], duration_s=duration_factor * demo.duration_s, dt_s=dt_s)
    x_at, q_at = sample_at(r, demo.t)
    pos_err = np.linalg.norm(x_at - demo.x, axis=1)
    rot_err = quat.distance(q_at, demo.q)
    return Reproduction(
        position_rmse_m=float(np.sqrt(np.mean(pos_err**2))),
        position_max_m=float(pos_err.max()),
        dtw_position_m=float(dtw_distance(x_at, demo.x) / len(demo.x)),
        orientation_mean_rad=float(rot_err.mean()),
        orientation_max_rad=float(rot_err.max()),
        time_to_1cm_s=first_time_within(r.t, r.x[0], 0.01),
        demo_time_to_1cm_s=first_time_within(demo.t, demo.x, 0.01),
        duration_s=demo.duration_s,
        rollout=r,
    )


def sample_at(r: Rollout, t: np.ndarray, index: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """States of rollout ``index`` at times ``t`` (nearest integration step)."""
    dt = r.t[1] - r.t[0]
    i = np.clip(np.round(np.asarray(t) / dt).astype(int), 0, len(r.t) - 1)
    return r.x[index, i], r.q[index, i]


def first_time_within(t: np.ndarray, x: np.ndarray, radius_m: float) -> float:
    """First time at which ‖x‖ ≤ radius (NaN if never)."""
    inside = np.linalg.norm(x, axis=1) <= radius_m
    return float(t[np.argmax(inside)]) if inside.any() else math.nan


def random_starts(
    ds: CoupledDS, n: int, rng: np.random.Generator, extent_factor: float = 3.0
) -> tuple[np.ndarray, np.ndarray]:
    """``n`` start poses of B: positions uniform in a ball of ``extent_factor`` × ‖x′_1‖; a third
    of the orientations uniform on SO(3), a third at ~180° from the attractor, a third the negated
    quaternions of the first third (the field must not care about the sign)."""
    radius = extent_factor * float(np.linalg.norm(ds.demo.x[0]))
    direction = rng.normal(size=(n, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    x = direction * (radius * rng.random(n) ** (1.0 / 3.0))[:, None]
    q = quat.random_uniform(n, rng)
    k = n // 3
    axis = rng.normal(size=(k, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    half_angle = 0.5 * (np.pi - rng.uniform(0.0, 0.05, size=k))
    q[k : 2 * k] = quat.exp(half_angle[:, None] * axis)
    q[2 * k : 3 * k] = -q[:k]
    return x, q


def converge_from(
    ds: CoupledDS, x0: np.ndarray, q0: np.ndarray, duration_s: float | None = None, dt_s: float = 0.002
) -> Convergence:
    """Roll out from each start until within 1 mm / 0.01 rad; check V = ‖Φ1⁻¹(x′)‖² never rises."""
    if duration_s is None:
        # Far starts move at about the latent speed, then the orientation settles.
        far = float(np.max(np.linalg.norm(x0, axis=1)))
        duration_s = 3.0 * far / ds.v_lat + 4.0 * ds.demo.duration_s + 10.0
    r = ds.rollout(x0, q0, duration_s, dt_s, TOL_POSITION_M, TOL_ORIENTATION_RAD)
    rise = np.diff(r.V, axis=1) / np.maximum(r.V[:, :-1], 1e-12)
    times = r.time_to_converge_s
    return Convergence(
        n_starts=len(x0),
        n_converged=int(r.converged.sum()),
        max_time_s=float(np.nanmax(times)) if r.converged.any() else math.nan,
        median_time_s=float(np.nanmedian(times)) if r.converged.any() else math.nan,
        lyapunov_increase_max=float(rise.max()),
        rollout=r,
    )


def tick_times_us(ds: CoupledDS, n: int = 5000, seed: int = 0) -> np.ndarray:
    """Wall time of ``n`` single-pose evaluations (µs each) at random poses near the demonstration."""
    ev = ds.evaluator()
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(ds.demo.x), n)
    x = ds.demo.x[idx] + rng.normal(scale=0.02, size=(n, 3))
    q = quat.mul(quat.exp(rng.normal(scale=0.1, size=(n, 3))), ds.demo.q[idx])
    out = np.empty(n)
    clock = time.perf_counter
    for i in range(n):
        t0 = clock()
        ev(x[i], q[i])
        out[i] = clock() - t0
    return out * 1e6


def summary(ds: CoupledDS, n_starts: int = 100, seed: int = 0) -> dict:
    """Everything ``coupled-ds evaluate`` prints, as plain numbers."""
    rep = reproduce(ds)
    x0, q0 = random_starts(ds, n_starts, np.random.default_rng(seed))
    conv = converge_from(ds, x0, q0)
    ticks = tick_times_us(ds)
    f1, f2 = ds.fit_reports.get("phi1"), ds.fit_reports.get("phi2")
    return {
        "fit": {
            "phi1_max_position_error_m": f1.max_position_error_m if f1 else None,
            "phi1_max_orientation_error_rad": f1.max_orientation_error_rad if f1 else None,
            "phi2_max_orientation_error_rad": f2.max_orientation_error_rad if f2 else None,
            "steps_phi1": ds.phi1.n_steps,
            "steps_phi2": ds.phi2.n_steps,
            "fit_time_s": (f1.fit_time_s + f2.fit_time_s) if f1 and f2 else None,
        },
        "reproduction": {k: v for k, v in asdict(rep).items() if k != "rollout"},
        "convergence": {
            "n_starts": conv.n_starts,
            "rate": conv.rate,
            "max_time_s": conv.max_time_s,
            "median_time_s": conv.median_time_s,
            "lyapunov_increase_max": conv.lyapunov_increase_max,
            "tolerance_m": TOL_POSITION_M,
            "tolerance_rad": TOL_ORIENTATION_RAD,
        },
        "tick_us": {
            "median": float(np.median(ticks)),
            "p99": float(np.percentile(ticks, 99)),
            "max": float(ticks.max()),
        },
    }


@jit
def _dtw(a, b):
    n, m = a.shape[0], b.shape[0]
    prev = np.full(m + 1, np.inf)
    cur = np.full(m + 1, np.inf)
    prev[0] = 0.0
    for i in range(1, n + 1):
        cur[0] = np.inf
        for j in range(1, m + 1):
            d = math.sqrt((a[i - 1, 0] - b[j - 1, 0]) ** 2 + (a[i - 1, 1] - b[j - 1, 1]) ** 2
                          + (a[i - 1, 2] - b[j - 1, 2]) ** 2)  # fmt: skip
            cur[j] = d + min(prev[j], prev[j - 1], cur[j - 1])
        prev, cur = cur, prev
    return prev[m]


def dtw_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Dynamic-time-warping distance (sum of matched Euclidean distances, m) between (N, 3) and (M, 3)."""
    return float(_dtw(np.ascontiguousarray(a, dtype=float), np.ascontiguousarray(b, dtype=float)))
