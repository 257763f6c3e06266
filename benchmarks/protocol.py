"""The evaluation protocol: one demonstration set → every metric, for the DS and its peers.

For a *case* (one shape of one LASA variant, or the default grasp demonstration):

1. Fit the coupled DS on the training demonstration (resampled to N = 200, grasp frame G of its
   last pose). Every reference is expressed in that frame and resampled the same way (uniform in
   time, N samples), so all methods are scored against the same N points.
2. **Reproduction** from the training demo's start, for 1.5 T, compared at the demonstration's
   sample times (``metrics``: RMSE/max, DTW, SEA, orientation mean/max, spatial synchronisation).
3. **Held-out** references (the other demonstrations of the shape): a rollout from each one's start,
   scored by DTW and SEA against that demonstration (time-aligned at its own times).
4. **Velocity** of the field at the demonstration's points vs its finite-difference velocity.
5. **Convergence** from random starts (``coupled_ds_ros.tools.evaluation.random_starts``: positions
   uniform in a ball of 3 × ‖x′_1‖ around the goal, a third of the orientations uniform on SO(3), a
   third within 0.05 rad of 180° from the goal, a third the negated quaternions of the first third),
   integrated at dt = 5 ms until within ``min(1 mm, 1 % of the extent)`` and 0.01 rad, for at most
   2 × (farthest start)/v_lat + 2 T + 5 s.
6. **Push** and **hold** tests (``perturbations``).
7. The same for the DMP peer, and the decoupled-orientation baseline (``peers``).
"""

from __future__ import annotations

import math
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from benchmarks import metrics, perturbations
from benchmarks.peers import DMPPeer, Trajectory, decoupled_orientation, have_dmp
from coupled_ds_ros.core import quaternion as quat
from coupled_ds_ros.core.coupled_ds import CoupledDS, DSSettings, latent_trajectories
from coupled_ds_ros.core.demonstration import Demonstration, GraspFrameDemonstration
from coupled_ds_ros.tools.evaluation import random_starts, tick_times_us

REPRO_DT_S = 0.002
#: the accuracy goal of docs/design.md §6.4: every shape's reproduction within these
#: (position RMSE / extent, mean angle).
ACCURACY_GOAL_EXTENT = 0.01
ACCURACY_GOAL_RAD = 0.01
REPRO_DURATION_FACTOR = 1.5
CONVERGENCE_DT_S = 0.005
TOL_POSITION_M = 1e-3
TOL_POSITION_EXTENT = 0.01
TOL_ORIENTATION_RAD = 0.01
#: convergence horizon: 2 × (farthest start)/v_lat + 2 T + 5 s (the slowest start of a well-fitted
#: shape needs about 1 × far/v_lat + 0.5 T: far starts move at about the latent speed).
HORIZON_PER_LATENT_SPEED = 2.0
HORIZON_PER_T = 2.0
HORIZON_EXTRA_S = 5.0


@dataclass
class CaseResult:
    """Scalar metrics of one case (``row``, flat dict, SI units) and a few curves for the figures."""

    name: str
    variant: str
    row: dict[str, float] = field(default_factory=dict)
    curves: dict[str, object] = field(default_factory=dict)


def evaluate_case(
    name: str,
    variant: str,
    train: Demonstration,
    held_out: list[Demonstration],
    settings: DSSettings,
    n_starts: int,
    n_ticks: int = 2000,
    seed: int = 0,
    threads: int = 2,
    full: bool = True,
) -> CaseResult:
    """Run the whole protocol (module doc) on one case; ``full=False``: fit, reproduction, held-out
    and field velocity only (no convergence, ticks, perturbations or DMP)."""
    res = CaseResult(name, variant)
    row = res.row
    cpu0 = time.process_time()
    ds = CoupledDS.fit(train, settings)
    row["ds_fit_cpu_s"] = time.process_time() - cpu0  # CPU time: robust to other load on the machine
    demo = ds.demo
    size = metrics.extent(demo.x)
    row["extent_m"] = size
    row["duration_s"] = demo.duration_s
    r1, r2 = ds.fit_reports["phi1"], ds.fit_reports["phi2"]
    row["ds_fit_s"] = r1.fit_time_s + r2.fit_time_s
    row["ds_steps_phi1"] = ds.phi1.n_steps
    row["ds_steps_phi2"] = ds.phi2.n_steps
    row["ds_fit_pos_err_m"] = r1.max_position_error_m
    row["ds_fit_ori_err_rad"] = max(r1.max_orientation_error_rad, r2.max_orientation_error_rad)
    # Conditioning of Φ1 along the demonstration: the smallest singular value of J_h1 at the latent
    # samples, and the narrowest step (largest width ρ or σ, times the extent: steps ≫ N wide in these
    # units are narrower than the spacing of the samples).
    a_x, _, _ = latent_trajectories(demo)
    row["ds_jh_smin_min"] = float(np.linalg.svd(ds.phi1.forward_with_jacobians(a_x)[2], compute_uv=False).min())
    row["ds_max_width_x_extent"] = float(max(ds.phi1.width.max(initial=0.0), ds.phi2.width.max(initial=0.0)) * size)
    # Cause indicators for a shape that misses the accuracy goal (read by report.misses_table).
    sv = np.linalg.svd(ds.phi1.forward_with_jacobians(a_x)[2][:, :2, :2] if np.ptp(demo.x[:, 2]) == 0.0
                       else ds.phi1.forward_with_jacobians(a_x)[2], compute_uv=False)  # fmt: skip
    row["ds_jh_cond_max"] = float(np.max(sv[:, 0] / np.maximum(sv[:, -1], 1e-300)))
    row["ds_fit_iterations"] = r1.iterations
    row["ds_fit_iterations_cap"] = settings.fit.iterations
    L_fit = float(np.max(np.linalg.norm(demo.x, axis=1)))  # the fit's length unit (its max over A and B)
    t_steps = ds.phi1.kind == 0
    row["ds_translations"] = int(np.sum(t_steps))
    row["ds_translations_at_width_cap"] = int(np.sum(ds.phi1.width[t_steps] * L_fit >= 0.999 * settings.fit.max_width))

    # Reproduction.
    duration = REPRO_DURATION_FACTOR * demo.duration_s
    start = time.perf_counter()
    r = ds.rollout(demo.x[:1], demo.q[:1], duration, REPRO_DT_S)
    row["ds_rollout_s"] = time.perf_counter() - start
    ds_traj = Trajectory(r.t, r.x[0], r.q[0])
    _score(row, "ds", ds_traj, demo)
    x_at, q_at = metrics.interpolate(ds_traj.t, ds_traj.x, ds_traj.q, demo.t)
    # Time-aligned error at t = T against the path error (largest distance of the reproduction up to T
    # from the demonstrated polyline): a lag or lead at the end shows as the first ≫ the second.
    row["ds_at_T_m"] = float(np.linalg.norm(x_at[-1] - demo.x[-1]))
    row["ds_path_max_m"] = float(metrics.path_distance(x_at, demo.x).max())
    if row["ds_rmse_rel"] > ACCURACY_GOAL_EXTENT or row["ds_ori_mean_rad"] > ACCURACY_GOAL_RAD:
        # Discretisation indicator: the same reproduction at a quarter of the step.
        fine = ds.rollout(demo.x[:1], demo.q[:1], duration, REPRO_DT_S / 4)
        xf, qf = metrics.interpolate(fine.t, fine.x[0], fine.q[0], demo.t)
        row["ds_rmse_rel_fine_dt"] = metrics.position_errors(xf, demo.x)[0] / size
        row["ds_ori_mean_rad_fine_dt"] = metrics.orientation_errors(qf, demo.q)[0]
    # Where the DS's orientation error comes from: the latent orientation lagging g2(x) (tracking,
    # an integration effect), and the learned field g1(x) ⊗ g2(x) at the reproduced positions vs the
    # demonstrated orientation at the nearest demo point (fit).
    x_lat, q_lat = ds.to_latent(x_at, q_at)
    g2 = ds.phi2.forward(x_lat)[1]
    row["ds_track_mean_rad"] = float(quat.distance(q_lat, g2).mean())
    field_q = quat.mul(ds.phi1.forward(x_lat)[1], g2)
    row["ds_field_mean_rad"] = float(metrics.sync_errors(x_at, field_q, demo.x, demo.q).mean())
    q_dec = decoupled_orientation(ds, x_at)
    row["dec_ori_mean_rad"], row["dec_ori_max_rad"] = metrics.orientation_errors(q_dec, demo.q)
    sync_dec = metrics.sync_errors(x_at, q_dec, demo.x, demo.q)
    row["dec_sync_mean_rad"], row["dec_sync_max_rad"] = float(sync_dec.mean()), float(sync_dec.max())
    res.curves["demo"] = demo
    res.curves["ds_repro"] = ds_traj
    res.curves["dec_ori_err"] = quat.distance(q_dec, demo.q)

    # Field velocity at the demonstration's points.
    v_demo, w_demo = metrics.finite_difference_twist(demo.t, demo.x, demo.q)
    v_field, w_field = ds.twist(demo.x, demo.q)
    row["ds_vel_rmse_m_s"] = metrics.rms_norm(v_field - v_demo)
    row["ds_vel_rmse_rel"] = row["ds_vel_rmse_m_s"] / max(metrics.rms_norm(v_demo), 1e-12)
    row["ds_angvel_rmse_rad_s"] = metrics.rms_norm(w_field - w_demo)

    # Held-out references.
    refs = [_reference(h, demo, settings.n_samples) for h in held_out]
    _held_out(row, "ds", refs, lambda x0, q0, d: _ds_traj(ds, x0, q0, d))

    if not full:
        return res

    # Convergence from random starts.
    if n_starts > 0:
        _convergence(row, ds, n_starts, seed, threads, size)

    # Per-tick time of the compiled evaluator at poses near this demonstration.
    if n_ticks > 0:
        ticks = tick_times_us(ds, n=n_ticks, seed=seed)
        row["ds_tick_median_us"] = float(np.median(ticks))
        row["ds_tick_p99_us"] = float(np.percentile(ticks, 99))

    # Perturbations.
    push = perturbations.push_for(demo.t, demo.x)
    hold = perturbations.hold_for(demo.t)
    ds_push = perturbations.ds_perturbed(ds, push)
    ds_hold = perturbations.ds_perturbed(ds, hold)
    _recovery(row, "ds_push", ds_push, push, demo)
    _recovery(row, "ds_hold", ds_hold, hold, demo)
    _recovery(row, "dec_push", ds_push, push, demo, q_override=decoupled_orientation(ds, ds_push.x))
    res.curves["ds_push"] = ds_push
    res.curves["push"] = push

    # DMP peer.
    if have_dmp():
        dmp = DMPPeer(demo)
        row["dmp_fit_s"] = dmp.fit_time_s
        start = time.perf_counter()
        dmp_traj = dmp.rollout(demo.x[0], demo.q[0], duration)
        row["dmp_rollout_s"] = time.perf_counter() - start
        _score(row, "dmp", dmp_traj, demo)
        _held_out(row, "dmp", refs, lambda x0, q0, d: dmp.rollout(x0[0], q0[0], d))
        dmp_push = dmp.perturbed_rollout(demo.x[0], demo.q[0], push.horizon_s, push.t_event_s,
                                         push.displacement, push.rotation)  # fmt: skip
        dmp_hold = dmp.perturbed_rollout(demo.x[0], demo.q[0], hold.horizon_s, hold.t_event_s, hold_s=hold.hold_s)
        _recovery(row, "dmp_push", dmp_push, push, demo)
        _recovery(row, "dmp_hold", dmp_hold, hold, demo)
        res.curves["dmp_repro"] = dmp_traj
        res.curves["dmp_push"] = dmp_push
    return res


def _score(row: dict, prefix: str, traj: Trajectory, demo: GraspFrameDemonstration) -> None:
    x_at, q_at = metrics.interpolate(traj.t, traj.x, traj.q, demo.t)
    row[f"{prefix}_rmse_m"], row[f"{prefix}_max_m"] = metrics.position_errors(x_at, demo.x)
    row[f"{prefix}_rmse_rel"] = row[f"{prefix}_rmse_m"] / metrics.extent(demo.x)
    row[f"{prefix}_dtw_m"] = metrics.dtw_mean(x_at, demo.x)
    row[f"{prefix}_sea_m2"] = metrics.swept_error_area(x_at, demo.x)
    row[f"{prefix}_ori_mean_rad"], row[f"{prefix}_ori_max_rad"] = metrics.orientation_errors(q_at, demo.q)
    sync = metrics.sync_errors(x_at, q_at, demo.x, demo.q)
    row[f"{prefix}_sync_mean_rad"], row[f"{prefix}_sync_max_rad"] = float(sync.mean()), float(sync.max())
    row[f"{prefix}_final_m"] = float(np.linalg.norm(traj.x[-1]))


def _reference(demo: Demonstration, frame: GraspFrameDemonstration, n: int) -> Trajectory:
    """A held-out demonstration in the training demo's grasp frame, resampled uniformly in time."""
    x, q = frame.from_original_frame(demo.x, demo.q)
    t = np.linspace(demo.t[0], demo.t[-1], n)
    xs, qs = metrics.interpolate(demo.t, x, quat.make_continuous(q), t)
    return Trajectory(t - t[0], xs, qs)


def _ds_traj(ds: CoupledDS, x0: np.ndarray, q0: np.ndarray, duration: float) -> Trajectory:
    r = ds.rollout(x0, q0, duration, REPRO_DT_S)
    return Trajectory(r.t, r.x[0], r.q[0])


def _held_out(row: dict, prefix: str, refs: list[Trajectory], run) -> None:
    if not refs:
        return
    dtw, sea, rmse = [], [], []
    for ref in refs:
        traj = run(ref.x[:1], ref.q[:1], REPRO_DURATION_FACTOR * ref.t[-1])
        x_at, _ = metrics.interpolate(traj.t, traj.x, traj.q, ref.t)
        dtw.append(metrics.dtw_mean(x_at, ref.x))
        sea.append(metrics.swept_error_area(x_at, ref.x))
        rmse.append(metrics.position_errors(x_at, ref.x)[0])
    row[f"{prefix}_heldout_dtw_m"] = float(np.mean(dtw))
    row[f"{prefix}_heldout_sea_m2"] = float(np.mean(sea))
    row[f"{prefix}_heldout_rmse_m"] = float(np.mean(rmse))


def _convergence(row: dict, ds: CoupledDS, n_starts: int, seed: int, threads: int, size: float) -> None:
    x0, q0 = random_starts(ds, n_starts, np.random.default_rng(seed))
    far = float(np.max(np.linalg.norm(x0, axis=1)))
    duration = HORIZON_PER_LATENT_SPEED * far / ds.v_lat + HORIZON_PER_T * ds.demo.duration_s + HORIZON_EXTRA_S
    tol = min(TOL_POSITION_M, TOL_POSITION_EXTENT * size)
    chunks = np.array_split(np.arange(n_starts), max(1, min(threads, n_starts)))

    def run(idx: np.ndarray):
        r = ds.rollout(x0[idx], q0[idx], duration, CONVERGENCE_DT_S, tol, TOL_ORIENTATION_RAD)
        rise = np.diff(r.V, axis=1) / np.maximum(r.V[:, :-1], 1e-12)
        return r.time_to_converge_s, float(rise.max()), np.linalg.norm(r.x[:, -1], axis=1), np.sqrt(r.V[:, 0])

    start = time.perf_counter()
    with ThreadPoolExecutor(len(chunks)) as pool:  # the compiled rollout releases the GIL
        parts = list(pool.map(run, chunks))
    row["conv_wall_s"] = time.perf_counter() - start
    times = np.concatenate([p[0] for p in parts])
    ok = np.isfinite(times)
    row["conv_starts"] = n_starts
    row["conv_rate"] = float(ok.mean())
    row["conv_tol_m"] = tol
    row["conv_median_s"] = float(np.median(times[ok])) if ok.any() else math.nan
    row["conv_max_s"] = float(np.max(times[ok])) if ok.any() else math.nan
    row["conv_horizon_s"] = duration
    row["conv_v_rise_max"] = max(p[1] for p in parts)
    final = np.concatenate([p[2] for p in parts])
    row["conv_unconverged_final_max_m"] = float(final[~ok].max()) if (~ok).any() else math.nan
    latent = np.concatenate([p[3] for p in parts]) / np.linalg.norm(ds.demo.x[0])
    row["conv_latent_start_max_rel"] = float(latent.max())  # ‖Φ1⁻¹(x0)‖ / ‖x′_1‖ of the farthest start


def _recovery(row: dict, prefix: str, traj: Trajectory, p, demo: GraspFrameDemonstration, q_override=None) -> None:
    rec = perturbations.recovery(traj, p, demo.x, demo.q, demo.duration_s, q_override=q_override)
    if not prefix.startswith("dec"):
        row[f"{prefix}_max_dev_m"] = rec.max_dev_m
        row[f"{prefix}_return_s"] = rec.return_s
        row[f"{prefix}_after_return_m"] = rec.after_return_m
        row[f"{prefix}_final_goal_m"] = rec.final_goal_m
    row[f"{prefix}_sync_mean_rad"] = rec.sync_mean_rad
    row[f"{prefix}_sync_max_rad"] = rec.sync_max_rad
