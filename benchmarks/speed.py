"""Speed: fit time, per-tick twist time, batch throughput, against the plain-numpy reference.

All on one demonstration (the default grasp demo: N = 200 samples, K = 150 step pairs), in the same
process, one after the other (nothing else of the benchmark runs meanwhile). Wall times by
``time.perf_counter``; the tick is timed call by call like a control loop would see it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from benchmarks.reference_ds import ReferenceDS, fit_reference
from coupled_ds_ros.core import quaternion as quat
from coupled_ds_ros.core.coupled_ds import CoupledDS, DSSettings
from coupled_ds_ros.core.demonstration import Demonstration


@dataclass
class SpeedResult:
    """Scalar results (``row``; s, µs, points/s) and the raw tick samples (µs) for the figure."""

    row: dict[str, float] = field(default_factory=dict)
    ticks_us: dict[str, np.ndarray] = field(default_factory=dict)


def sample_poses(ds: CoupledDS, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Poses where a controller evaluates the field: 3/4 near the demonstration (Gaussian scatter of
    5 % of ‖x′_1‖ and ~0.1 rad), 1/4 anywhere in a ball of 2 × ‖x′_1‖ with uniform orientations."""
    n_near = (3 * n) // 4
    idx = rng.integers(0, len(ds.demo.x), n_near)
    x_near = ds.demo.x[idx] + rng.normal(scale=0.05 * np.linalg.norm(ds.demo.x[0]), size=(n_near, 3))
    q_near = quat.mul(quat.exp(rng.normal(scale=0.05, size=(n_near, 3))), ds.demo.q[idx])
    n_far = n - n_near
    direction = rng.normal(size=(n_far, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    x_far = direction * (2.0 * np.linalg.norm(ds.demo.x[0]) * rng.random(n_far) ** (1 / 3))[:, None]
    return np.vstack([x_near, x_far]), np.vstack([q_near, quat.random_uniform(n_far, rng)])


def _time_calls(fn, xs: np.ndarray, qs: np.ndarray) -> np.ndarray:
    out = np.empty(len(xs))
    clock = time.perf_counter
    for i in range(len(xs)):
        t0 = clock()
        fn(xs[i], qs[i])
        out[i] = clock() - t0
    return out * 1e6


def run_speed(demo: Demonstration, settings: DSSettings, quick: bool = False, seed: int = 0) -> SpeedResult:
    """Every speed number of the report (see module doc)."""
    res = SpeedResult()
    row = res.row
    rng = np.random.default_rng(seed)
    n_fit = 1 if quick else 3
    n_ticks = 1000 if quick else 5000
    n_ref_ticks = 30 if quick else 200
    n_batch = 2000 if quick else 10000

    # Fit.
    fits, fits_cpu = [], []
    for _ in range(n_fit):
        cpu0 = time.process_time()
        ds = CoupledDS.fit(demo, settings)
        fits_cpu.append(time.process_time() - cpu0)
        fits.append(sum(r.fit_time_s for r in ds.fit_reports.values()))
    row["n_fit"] = n_fit
    row["fit_cpu_s_median"] = float(np.median(fits_cpu))
    row["fit_s_median"] = float(np.median(fits))
    row["fit_s_min"] = float(np.min(fits))
    row["phi1_steps"] = ds.phi1.n_steps
    row["phi2_steps"] = ds.phi2.n_steps
    row["n_samples"] = settings.n_samples
    row["iterations"] = settings.fit.iterations
    cpu0 = time.process_time()
    ref_fits = [fit_reference(demo, settings.n_samples, settings.fit) for _ in range(n_fit)]
    row["ref_fit_cpu_s_median"] = (time.process_time() - cpu0) / n_fit
    row["ref_fit_s_median"] = float(np.median([f.fit_time_s for f in ref_fits]))
    row["ref_fit_phi1_steps"] = ref_fits[0].ds.phi1.n_steps
    row["ref_fit_pos_err_m"] = ref_fits[0].phi1_position_error_m
    row["fit_pos_err_m"] = ds.fit_reports["phi1"].max_position_error_m

    ref = ReferenceDS.from_package(ds)
    ev = ds.evaluator()

    # Agreement: reference vs numpy path vs compiled tick (fresh error-sign state: canonical log).
    xs, qs = sample_poses(ds, 100 if quick else 400, rng)
    tw_ref = ref.twist_many(xs, qs)
    v_np, w_np = ds.twist(xs, qs)

    def fresh(x: np.ndarray, q: np.ndarray) -> np.ndarray:
        ev.reset()
        return ev(x, q).copy()

    tw_ev = np.array([fresh(x, q) for x, q in zip(xs, qs, strict=True)])
    scale_v = float(np.max(np.abs(tw_ref[:, :3])))
    scale_w = float(np.max(np.abs(tw_ref[:, 3:])))
    row["agree_n"] = len(xs)
    row["agree_v_numpy"] = float(np.max(np.abs(tw_ref[:, :3] - v_np)))
    row["agree_w_numpy"] = float(np.max(np.abs(tw_ref[:, 3:] - w_np)))
    row["agree_v_compiled"] = float(np.max(np.abs(tw_ref[:, :3] - tw_ev[:, :3])))
    row["agree_w_compiled"] = float(np.max(np.abs(tw_ref[:, 3:] - tw_ev[:, 3:])))
    row["agree_v_scale"] = scale_v
    row["agree_w_scale"] = scale_w

    # Per tick.
    xs, qs = sample_poses(ds, n_ticks, rng)
    ev.reset()
    _time_calls(ev, xs[:200], qs[:200])  # warm caches
    res.ticks_us["compiled"] = _time_calls(ev, xs, qs)
    res.ticks_us["numpy (package, 1 point)"] = _time_calls(lambda x, q: ds.twist(x, q), xs[:n_ref_ticks],
                                                           qs[:n_ref_ticks])  # fmt: skip
    res.ticks_us["reference (plain numpy)"] = _time_calls(ref.twist, xs[:n_ref_ticks], qs[:n_ref_ticks])
    for key, name in (("compiled", "tick"), ("numpy (package, 1 point)", "np1"), ("reference (plain numpy)", "ref")):
        t = res.ticks_us[key]
        row[f"{name}_median_us"] = float(np.median(t))
        row[f"{name}_p99_us"] = float(np.percentile(t, 99))
        row[f"{name}_max_us"] = float(np.max(t))
    row["tick_n"] = n_ticks
    row["ref_tick_n"] = n_ref_ticks
    row["ratio_ref_over_compiled"] = row["ref_median_us"] / row["tick_median_us"]

    # Batch throughput.
    xb, qb = sample_poses(ds, n_batch, rng)
    best = np.inf
    for _ in range(3):
        t0 = time.perf_counter()
        ds.twist(xb, qb)
        best = min(best, time.perf_counter() - t0)
    row["batch_n"] = n_batch
    row["batch_numpy_s"] = best
    t0 = time.perf_counter()
    for x, q in zip(xb, qb, strict=True):
        ev(x, q)
    row["batch_compiled_s"] = time.perf_counter() - t0
    n_ref = min(n_ref_ticks, n_batch)
    t0 = time.perf_counter()
    ref.twist_many(xb[:n_ref], qb[:n_ref])
    row["batch_ref_s_per_point"] = (time.perf_counter() - t0) / n_ref
    row["batch_ref_s_extrapolated"] = row["batch_ref_s_per_point"] * n_batch
    return res
