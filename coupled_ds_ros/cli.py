"""``coupled-ds``: fit, roll out, evaluate and plot a coupled DS from the command line.

    coupled-ds fit DEMO -o MODEL [--iterations K]
    coupled-ds rollout MODEL [--start x y z qw qx qy qz] [--duration S] [--dt S] -o OUT.csv
    coupled-ds evaluate MODEL DEMO [--starts N] [--json]
    coupled-ds plot MODEL DEMO -o DIR

Poses on the command line and in CSV files are in the demonstration's own frame (m, scalar-first
quaternions); the model stores the grasp frame G (the last demonstrated pose) to convert.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

from coupled_ds_ros import quaternion as quat
from coupled_ds_ros.coupled_ds import CoupledDS, DSSettings
from coupled_ds_ros.demonstration import DemonstrationError, load_demonstration, save_demonstration_csv
from coupled_ds_ros.diffeomorphism import FitSettings
from coupled_ds_ros.model_io import ModelFileError, load_model, save_model


def _cmd_fit(args: argparse.Namespace) -> int:
    demo = load_demonstration(args.demo)
    settings = DSSettings(n_samples=args.samples, fit=FitSettings(iterations=args.iterations))
    start = time.perf_counter()
    ds = CoupledDS.fit(demo, settings)
    elapsed = time.perf_counter() - start
    path = save_model(args.output, ds)
    r1, r2 = ds.fit_reports["phi1"], ds.fit_reports["phi2"]
    print(f"fitted {args.demo} ({len(demo.t)} samples, {demo.duration_s:.2f} s) in {elapsed:.2f} s")
    print(f"  Φ1: {ds.phi1.n_steps} steps, max position error {r1.max_position_error_m * 1e3:.3f} mm, "
          f"max orientation error {np.degrees(r1.max_orientation_error_rad):.3f} deg")  # fmt: skip
    print(f"  Φ2: {ds.phi2.n_steps} steps, max orientation error {np.degrees(r2.max_orientation_error_rad):.3f} deg")
    print(f"  invertibility margin ρ‖v‖/√(e/2): {ds.phi1.invertibility_margin():.3f} (< 1 required)")
    print(f"wrote {path}")
    return 0


def _cmd_rollout(args: argparse.Namespace) -> int:
    ds = load_model(args.model)
    demo = ds.demo
    if args.start is None:
        x0_b, q0_b = demo.x[0], demo.q[0]
    else:
        x0 = np.array(args.start[:3])
        q0 = quat.normalize(np.array(args.start[3:]))
        x0_b, q0_b = demo.from_original_frame(x0, q0)
    duration = args.duration if args.duration is not None else demo.duration_s
    r = ds.rollout(x0_b[None], q0_b[None], duration, args.dt)
    x, q = demo.to_original_frame(r.x[0], r.q[0])
    save_demonstration_csv(args.output, r.t, x, q)
    err = np.linalg.norm(r.x[0, -1])
    print(f"rolled out {duration:.2f} s at dt {args.dt} s: final distance to the grasp {err * 1e3:.2f} mm, "
          f"angle {np.degrees(quat.angle(r.q[0, -1])):.2f} deg")  # fmt: skip
    print(f"wrote {args.output}")
    return 0


def _cmd_evaluate(args: argparse.Namespace) -> int:
    from coupled_ds_ros.evaluation import summary

    ds = load_model(args.model)
    demo = load_demonstration(args.demo)
    reference = _with_reference_demo(ds, demo)
    result = summary(reference, n_starts=args.starts, seed=args.seed)
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    rep, conv, tick, fit = result["reproduction"], result["convergence"], result["tick_us"], result["fit"]
    print(f"model {args.model} against {args.demo}")
    print(f"  fit: Φ1 {fit['steps_phi1']} steps, Φ2 {fit['steps_phi2']} steps")
    print(f"  reproduction (time-aligned): position RMSE {rep['position_rmse_m'] * 1e3:.2f} mm, "
          f"max {rep['position_max_m'] * 1e3:.2f} mm; DTW {rep['dtw_position_m'] * 1e3:.2f} mm/sample")  # fmt: skip
    print(f"  reproduction orientation: mean {rep['orientation_mean_rad']:.4f} rad, "
          f"max {rep['orientation_max_rad']:.4f} rad")  # fmt: skip
    print(f"  reaches 1 cm at {rep['time_to_1cm_s']:.2f} s (demonstration: {rep['demo_time_to_1cm_s']:.2f} s)")
    print(f"  convergence from {conv['n_starts']} random starts: {conv['rate'] * 100:.1f} % "
          f"(≤ {conv['tolerance_m'] * 1e3:.0f} mm, ≤ {conv['tolerance_rad']} rad), "
          f"median {conv['median_time_s']:.2f} s, max {conv['max_time_s']:.2f} s")  # fmt: skip
    print(f"  per-tick twist: median {tick['median']:.1f} µs, p99 {tick['p99']:.1f} µs")
    return 0


def _with_reference_demo(ds: CoupledDS, demo) -> CoupledDS:
    """Evaluate against the given demonstration (resampled into the model's grasp frame)."""
    from coupled_ds_ros.demonstration import to_grasp_frame

    demo_b = to_grasp_frame(demo, len(ds.demo.t))
    x_b, q_b = ds.demo.from_original_frame(*demo_b.to_original_frame(demo_b.x, demo_b.q))
    ref = type(demo_b)(demo_b.t, x_b, q_b, ds.demo.anchor_x, ds.demo.anchor_q)
    return dataclasses.replace(ds, demo=ref)


def _cmd_plot(args: argparse.Namespace) -> int:
    from coupled_ds_ros.plotting import plot_model

    ds = load_model(args.model)
    ds = _with_reference_demo(ds, load_demonstration(args.demo))
    for path in plot_model(ds, args.output):
        print(f"wrote {path}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="coupled-ds", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("fit", help="fit a model to a demonstration (CSV t,x,y,z,qw,qx,qy,qz or .npz)")
    p.add_argument("demo", type=Path)
    p.add_argument("-o", "--output", type=Path, required=True, help="model file (.npz)")
    p.add_argument("--iterations", type=int, default=150, help="max fitting steps K (default 150)")
    p.add_argument("--samples", type=int, default=200, help="resampled demonstration length N (default 200)")
    p.set_defaults(func=_cmd_fit)

    p = sub.add_parser("rollout", help="integrate the DS from a start pose, write t,x,y,z,qw,qx,qy,qz")
    p.add_argument("model", type=Path)
    p.add_argument("--start", type=float, nargs=7, metavar=("x", "y", "z", "qw", "qx", "qy", "qz"),
                   help="start pose in the demonstration's frame (default: its first pose)")  # fmt: skip
    p.add_argument("--duration", type=float, help="seconds (default: the demonstration's duration)")
    p.add_argument("--dt", type=float, default=0.002, help="integration step in s (default 0.002)")
    p.add_argument("-o", "--output", type=Path, required=True)
    p.set_defaults(func=_cmd_rollout)

    p = sub.add_parser("evaluate", help="reproduction errors, convergence from random starts, tick time")
    p.add_argument("model", type=Path)
    p.add_argument("demo", type=Path)
    p.add_argument("--starts", type=int, default=100, help="random starts (default 100)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    p.set_defaults(func=_cmd_evaluate)

    p = sub.add_parser("plot", help="write the fit's figures (PNG) to a directory")
    p.add_argument("model", type=Path)
    p.add_argument("demo", type=Path)
    p.add_argument("-o", "--output", type=Path, required=True)
    p.set_defaults(func=_cmd_plot)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (DemonstrationError, ModelFileError, ValueError) as exc:
        print(f"coupled-ds: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
