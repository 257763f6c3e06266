"""``coupled-ds``: fit, roll out, evaluate and plot a coupled DS from the command line.

    coupled-ds fit DEMO [DEMO ...] -o MODEL [--iterations K] [--trim] [--time-scale S] [--position-scale S]
                   [--quaternion-order xyzw] [--goal-tolerance M] [--goal-angular-tolerance RAD]
    coupled-ds fit BAG_DIR [BAG_DIR ...] --topic /vicon/hand/hand [--object-topic /vicon/bottle/bottle] -o MODEL
                   [--no-trim]
    coupled-ds record --hand-topic T [--object-topic T] [--duration S] [--grasp-offset-out FILE] -o DEMO.csv [--bag DIR]
    coupled-ds report MODEL DEMO -o DIR [--open]
    coupled-ds rollout MODEL [--start x y z qw qx qy qz] [--duration S] [--dt S] -o OUT.csv
    coupled-ds evaluate MODEL DEMO [--starts N] [--json]
    coupled-ds plot MODEL DEMO -o DIR

Poses on the command line and in CSV files are in the demonstration's own frame (m, scalar-first
quaternions); the model stores the grasp frame G (the last demonstrated pose) to convert. Several
demonstrations of one grasp (files, or bags with the same topics) fit one model
(``core.multi_demo.fit_demonstrations``): their frame must agree (a bag's ``header.frame_id``; CSV and npz
files name none), their grasps within the goal tolerance, and G is the mean grasp. Every error is one
line on stderr with exit code 2.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import re
import sys
import time
from pathlib import Path

import numpy as np

from coupled_ds_ros.core import quaternion as quat
from coupled_ds_ros.core.coupled_ds import CoupledDS, DSSettings
from coupled_ds_ros.core.demonstration import (
    UNIT_TOLERANCE,
    DemonstrationError,
    is_zip_file,
    load_demonstration,
    save_demonstration_csv,
)
from coupled_ds_ros.core.diffeomorphism import ROTATION, TRANSLATION, FitSettings
from coupled_ds_ros.core.model_io import ModelFileError, load_model, save_model
from coupled_ds_ros.core.multi_demo import DEFAULT_GOAL_TOLERANCE_M, DEFAULT_GOAL_TOLERANCE_RAD

#: longest rollout the CLI integrates (s), and most integration steps it writes (≈ 100 MB of CSV).
MAX_ROLLOUT_S = 3600.0
MAX_ROLLOUT_STEPS = 1_000_000
#: largest integration step (s): explicit Euler on the DS is no longer faithful beyond this.
MAX_DT_S = 0.1
MAX_STARTS = 100_000


class _Parser(argparse.ArgumentParser):
    """argparse that reads ``-9.4e-05`` (and ``-inf``) as a number, not as an unknown option."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$|^-(inf|nan)$", re.I)


def _demo_options(args: argparse.Namespace) -> dict:
    return {"time_scale": args.time_scale, "position_scale": args.position_scale,
            "quaternion_order": args.quaternion_order}  # fmt: skip


def _load_demo(args: argparse.Namespace, path: Path):
    return load_demonstration(path, **_demo_options(args))


def _output_file(path: Path, kind: str) -> Path:
    """Check an output file path before any work: not a directory, not an existing file of another
    kind (a model is a zip archive, a CSV is text); a missing parent directory is created."""
    if path.is_dir():
        raise ValueError(f"{path}: is a directory; give a {kind} file name")
    if path.exists():
        if not path.is_file():
            raise ValueError(f"{path}: exists and is not a regular file")
        zipped = is_zip_file(path)
        if (kind == "model" and not zipped and path.stat().st_size > 0) or (kind == "CSV" and zipped):
            what = "a zip/npz archive" if zipped else "not a model file"
            raise ValueError(f"{path}: exists and is {what}; refusing to overwrite it with a {kind}")
    if path.parent.exists() and not path.parent.is_dir():
        raise ValueError(f"{path.parent}: is not a directory")
    path.parent.mkdir(parents=True, exist_ok=True)
    return path


def _output_dir(path: Path) -> Path:
    if path.exists() and not path.is_dir():
        raise ValueError(f"{path}: exists and is not a directory (figures go into a directory)")
    path.mkdir(parents=True, exist_ok=True)
    return path


def _load_fit_input(args: argparse.Namespace, path: Path, object_frame: bool = False):
    """The demonstration to fit: a CSV/npz file, or a rosbag2 directory (``--topic``), trimmed if asked.

    Still parts are trimmed by default for bags (a recording starts and ends with the hand at rest)
    and only with ``--trim`` for demonstration files (they are usually already cut). Trimming also
    cuts pauses inside the demonstration (re-timing the rest); without it they are only reported.
    ``object_frame`` (several bags with ``--object-topic``): the demonstration is returned in the bottle's frame
    (``T_OG`` applied to the grasp-frame poses), so that the grasps of several bags can be compared.
    Returns ``(demonstration, number of samples read, frame name or None)``: a bag's frame is the hand
    topic's ``header.frame_id`` (the object frame "<object topic>" with ``object_frame``); files carry none.
    """
    from coupled_ds_ros.core.demonstration import check_rotation_range, validate
    from coupled_ds_ros.tools.recording import pauses, relative_demonstration, remove_pauses, trim_still

    path = Path(path)
    frame = None
    if path.is_dir():
        from coupled_ds_ros.tools.bags import pose_frame_id, read_poses

        if not args.topic:
            raise ValueError(f"{path} is a bag directory: give the hand's PoseStamped topic with --topic")
        ts, ps = float(args.time_scale), float(args.position_scale)
        if not all(math.isfinite(v) and v > 0 for v in (ts, ps)):
            raise ValueError("--time-scale and --position-scale must be positive numbers")

        def read(topic: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            t, x, q = read_poses(path, topic)
            return t * ts, x * ps, q

        t, x, q = read(args.topic)
        obj = read(args.object_topic) if args.object_topic else (None, None, None)
        frame = pose_frame_id(path, args.topic)
        if args.object_topic:
            obj_frame = pose_frame_id(path, args.object_topic)
            if obj_frame != frame:
                raise ValueError(f"{path}: the hand poses ({args.topic}) are in frame {frame!r} but the object poses "
                                 f"({args.object_topic}) in {obj_frame!r}; both must be in one frame")  # fmt: skip
        trim = args.trim is not False
        source = f"{path} {args.topic}"
        if len(t) >= 2:
            validate(t, x, q, source=source)  # units, NaN, order: before trimming reads them
    else:
        if args.topic or args.object_topic:
            raise ValueError("--topic/--object-topic are for bag directories")
        demo = _load_demo(args, path)
        t, x, q = demo.t, demo.x, demo.q
        obj = (None, None, None)
        trim = bool(args.trim)
        source = str(path)
    n_read, t_read = len(t), float(t[0]) if len(t) else 0.0
    speeds = (args.trim_speed, args.trim_angular_speed)
    if not all(math.isfinite(v) and v > 0 for v in speeds):
        raise ValueError("--trim-speed and --trim-angular-speed must be positive numbers")
    if trim:
        keep = trim_still(t, x, q, *speeds)
        if keep.stop - keep.start < len(t):
            print(f"trimmed still parts: kept samples {keep.start}..{keep.stop - 1} of {len(t)} "
                  f"({t[keep.start] - t_read:.2f} s to {t[keep.stop - 1] - t_read:.2f} s)")  # fmt: skip
        t, x, q = t[keep], x[keep], q[keep]
    inner = pauses(t, x, q, *speeds)
    if inner:
        times = ", ".join(f"{t[a] - t_read:.2f}–{t[b] - t_read:.2f} s" for a, b in inner)
        if trim:
            t, x, q = remove_pauses(t, x, q, inner)
            print(f"removed {len(inner)} still part(s) inside the demonstration ({times}); later samples re-timed")
        else:
            print(f"warning: the hand is still at {times}: a time-invariant DS cannot pause, so the fit and its "
                  "timing suffer; --trim removes still parts (re-timing the rest)", file=sys.stderr)  # fmt: skip
    if obj[0] is not None:
        rel = relative_demonstration(t, x, q, *obj)  # relative to the bottle's final grasp frame
        t, x, q = rel.t, rel.x, rel.q
        if object_frame and rel.grasp_offset is not None:  # G → the bottle frame O: T_OG (x′, q′)
            off = rel.grasp_offset
            x, q = off.p + quat.rotate(off.q, x), quat.mul(off.q, q)
            frame = f"{args.object_topic} (object)"
    demo = validate(t, x, q, source=source)
    check_rotation_range(demo, source)
    return demo, n_read, frame


def _step_counts(phi) -> str:
    n_t = int((phi.kind == TRANSLATION).sum())
    n_r = int((phi.kind == ROTATION).sum())
    return f"{phi.n_steps} steps ({n_t} translations, {n_r} rotations)"


def _cmd_fit(args: argparse.Namespace) -> int:
    from coupled_ds_ros.core.multi_demo import fit_demonstrations, grasp_frames_and_goal, per_demonstration_accuracy
    from coupled_ds_ros.tools.progress import Spinner

    out = args.output if args.output.suffix == ".npz" else args.output.with_name(args.output.name + ".npz")
    _output_file(out, "model")  # save_model appends .npz too
    for name, value in (("--goal-tolerance", args.goal_tolerance),
                        ("--goal-angular-tolerance", args.goal_angular_tolerance)):  # fmt: skip
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name} {value:g}: must be a positive number")
    paths = list(args.demo)
    if len(set(map(str, paths))) != len(paths):
        raise ValueError(f"a demonstration is given twice: {' '.join(map(str, paths))}")
    loaded = [_load_fit_input(args, p, object_frame=len(paths) > 1) for p in paths]
    demos = [d for d, _, _ in loaded]
    names = [str(p) for p in paths]
    settings = DSSettings(n_samples=args.samples, fit=FitSettings(iterations=args.iterations))
    goal = None
    if len(demos) > 1:  # refuse disagreeing demonstrations before the fit (fit_demonstrations checks again)
        from coupled_ds_ros.core.multi_demo import check_frames

        check_frames([f for _, _, f in loaded], names)
        _, goal = grasp_frames_and_goal(demos, args.samples, names, args.goal_tolerance, args.goal_angular_tolerance)
    start = time.perf_counter()
    what = f"{len(demos)} demonstrations' mean" if len(demos) > 1 else "the demonstration"
    with Spinner(f"fitting Φ1 and Φ2 to {what} (at most {args.iterations} iterations each)", enabled=not args.quiet):
        ds = fit_demonstrations(demos, settings, names, [f for _, _, f in loaded], args.goal_tolerance,
                                args.goal_angular_tolerance)  # fmt: skip
    elapsed = time.perf_counter() - start
    path = save_model(args.output, ds)
    r1, r2 = ds.fit_reports["phi1"], ds.fit_reports["phi2"]
    for p, demo, (_, n_read, _) in zip(paths, demos, loaded, strict=True):
        kept = f"{len(demo.t)} kept, " if len(demo.t) != n_read else ""
        verb = "fitted" if len(demos) == 1 else "read"
        print(f"{verb} {p} ({n_read} samples read, {kept}resampled to {len(ds.demo.t)}; "
              f"{demo.duration_s:.2f} s)" + (f" in {elapsed:.2f} s" if len(demos) == 1 else ""))  # fmt: skip
    if goal is not None:
        xyz = " ".join(f"{v:.4f}" for v in goal.x)
        wxyz = " ".join(f"{v:.4f}" for v in quat.canonical(goal.q))
        print(f"fitted the mean of {len(demos)} demonstrations ({ds.demo.duration_s:.2f} s) in {elapsed:.2f} s; "
              f"goal = the mean grasp, x y z {xyz} m, qw qx qy qz {wxyz} in the files' frame (every grasp within "
              f"{goal.max_distance_m * 1e3:.1f} mm and {np.degrees(goal.max_angle_rad):.2f}° of it)")  # fmt: skip
    print(f"  Φ1: {_step_counts(ds.phi1)} from {r1.iterations} of at most {args.iterations} iterations, "
          f"max position error {r1.max_position_error_m * 1e3:.3f} mm, "
          f"max orientation error {np.degrees(r1.max_orientation_error_rad):.3f} deg")  # fmt: skip
    print(f"  Φ2: {_step_counts(ds.phi2)} from {r2.iterations} iterations, "
          f"max orientation error {np.degrees(r2.max_orientation_error_rad):.3f} deg")  # fmt: skip
    print(f"  invertibility margin ρ‖v‖/√(e/2): {ds.phi1.invertibility_margin():.3f} (< 1 required)")
    if ds.rollout_check is not None:
        print(f"  check: {ds.rollout_check.describe()}")
    print("  reproduction from each demonstration's start (time-aligned):")
    for acc in per_demonstration_accuracy(ds, names):
        print(f"    {acc.describe()}")
    print(f"wrote {path}")
    return 0


def _start_pose(values: list[float]) -> tuple[np.ndarray, np.ndarray]:
    start = np.asarray(values, dtype=float)
    if not np.all(np.isfinite(start)):
        raise ValueError(f"--start: non-finite value in {' '.join(f'{v:g}' for v in start)}")
    norm = float(np.linalg.norm(start[3:]))
    if abs(norm - 1.0) > UNIT_TOLERANCE:
        raise ValueError(f"--start: quaternion norm {norm:.4f} is more than {UNIT_TOLERANCE:.0%} from 1; "
                         "expected a unit scalar-first qw qx qy qz")  # fmt: skip
    return start[:3], start[3:] / norm


def _cmd_rollout(args: argparse.Namespace) -> int:
    _output_file(args.output, "CSV")
    ds = load_model(args.model)
    demo = ds.demo
    if args.start is None:
        x0_b, q0_b = demo.x[0], demo.q[0]
    else:
        x0_b, q0_b = demo.from_original_frame(*_start_pose(args.start))
    duration = args.duration if args.duration is not None else demo.duration_s
    if not 0.0 < duration <= MAX_ROLLOUT_S:
        raise ValueError(f"--duration {duration:g} s: must be in (0, {MAX_ROLLOUT_S:g}] s")
    if not 0.0 < args.dt <= MAX_DT_S:
        raise ValueError(f"--dt {args.dt:g} s: must be in (0, {MAX_DT_S:g}] s")
    if args.dt > duration:
        raise ValueError(f"--dt {args.dt:g} s is longer than the duration {duration:g} s")
    if duration / args.dt > MAX_ROLLOUT_STEPS:
        raise ValueError(f"--duration {duration:g} s at --dt {args.dt:g} s is {duration / args.dt:.3g} steps, "
                         f"more than {MAX_ROLLOUT_STEPS}; raise --dt or shorten --duration")  # fmt: skip
    r = ds.rollout(x0_b[None], q0_b[None], duration, args.dt)
    x, q = demo.to_original_frame(r.x[0], r.q[0])
    save_demonstration_csv(args.output, r.t, x, q)
    err = np.linalg.norm(r.x[0, -1])
    print(f"rolled out {r.t[-1]:.2f} s at dt {args.dt} s: final distance to the grasp {err * 1e3:.2f} mm, "
          f"angle {np.degrees(quat.angle(r.q[0, -1])):.2f} deg")  # fmt: skip
    print(f"wrote {args.output}")
    return 0


def _check_starts(n: int) -> None:
    if not 1 <= n <= MAX_STARTS:
        raise ValueError(f"--starts {n}: must be in [1, {MAX_STARTS}]")


def _cmd_evaluate(args: argparse.Namespace) -> int:
    from coupled_ds_ros.tools.evaluation import summary

    _check_starts(args.starts)
    ds = load_model(args.model)
    demo = _load_demo(args, args.demo)
    reference = _with_reference_demo(ds, demo)
    from coupled_ds_ros.tools.progress import Spinner

    with Spinner(f"evaluating ({args.starts} random starts, tick timing)", enabled=not args.json):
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
    from coupled_ds_ros.core.demonstration import to_grasp_frame

    demo_b = to_grasp_frame(demo, len(ds.demo.t))
    x_b, q_b = ds.demo.from_original_frame(*demo_b.to_original_frame(demo_b.x, demo_b.q))
    ref = type(demo_b)(demo_b.t, x_b, q_b, ds.demo.anchor_x, ds.demo.anchor_q)
    return dataclasses.replace(ds, demo=ref)


def _cmd_plot(args: argparse.Namespace) -> int:
    from coupled_ds_ros.tools.plotting import plot_model

    _output_dir(args.output)
    ds = load_model(args.model)
    ds = _with_reference_demo(ds, _load_demo(args, args.demo))
    for path in plot_model(ds, args.output):
        print(f"wrote {path}")
    return 0


def _cmd_record(args: argparse.Namespace) -> int:
    from coupled_ds_ros.tools.recording import run_record

    _output_file(args.output, "CSV")
    if args.duration is not None and not 0.0 < args.duration <= MAX_ROLLOUT_S:
        raise ValueError(f"--duration {args.duration:g} s: must be in (0, {MAX_ROLLOUT_S:g}] s")
    for name, value in (("--time-scale", args.time_scale), ("--position-scale", args.position_scale)):
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name} {value:g}: must be a positive number")
    return run_record(args.hand_topic, args.object_topic, args.output, args.duration, args.grasp_offset_out,
                      args.bag, args.storage, progress=not args.quiet, time_scale=args.time_scale,
                      position_scale=args.position_scale)  # fmt: skip


def _cmd_report(args: argparse.Namespace) -> int:
    from coupled_ds_ros.tools.report import write_report

    _check_starts(args.starts)
    _output_dir(args.output)
    ds = load_model(args.model)
    ds = _with_reference_demo(ds, _load_demo(args, args.demo))
    path = write_report(ds, args.output, model_path=args.model, demo_path=args.demo, n_starts=args.starts)
    print(f"wrote {path}")
    if args.open:
        import webbrowser

        webbrowser.open(path.resolve().as_uri())
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="coupled-ds", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    units = _Parser(add_help=False)
    units.add_argument("--time-scale", type=float, default=1.0,
                       help="seconds per unit of the file's time (1e-9 for ns stamps; default 1)")
    units.add_argument("--position-scale", type=float, default=1.0,
                       help="metres per unit of the file's positions (0.001 for mm; default 1)")
    units.add_argument("--quaternion-order", choices=("wxyz", "xyzw"), default="wxyz",
                       help="order of the four quaternion values in the file, whatever the header "
                            "calls them (default wxyz, scalar-first)")  # fmt: skip

    p = sub.add_parser(
        "fit", parents=[units],
        help="fit a model to a demonstration (CSV t,x,y,z,qw,qx,qy,qz, .npz or a rosbag2 dir)")
    p.add_argument("demo", type=Path, nargs="+", metavar="DEMO",
                   help="demonstration file(s), or rosbag2 directories (sqlite3 or mcap); several demonstrations "
                   "of one grasp fit one model")  # fmt: skip
    p.add_argument("-o", "--output", type=Path, required=True, help="model file (.npz)")
    p.add_argument("--goal-tolerance", type=float, default=DEFAULT_GOAL_TOLERANCE_M,
                   help="several demonstrations: their grasps (last poses) may be this far apart, m "
                   f"(default {DEFAULT_GOAL_TOLERANCE_M:g})")
    p.add_argument("--goal-angular-tolerance", type=float, default=DEFAULT_GOAL_TOLERANCE_RAD,
                   help=f"... and turned this much from each other, rad (default {DEFAULT_GOAL_TOLERANCE_RAD:g})")
    p.add_argument("--iterations", type=int, default=150, help="max fitting steps K (default 150)")
    p.add_argument("--samples", type=int, default=200, help="resampled demonstration length N (default 200)")
    p.add_argument("--topic", help="bag input: the hand's (or tool's) PoseStamped topic")
    p.add_argument("--object-topic", help="bag input: the bottle's PoseStamped topic; the demonstration is then "
                   "expressed relative to the bottle's final grasp frame")  # fmt: skip
    p.add_argument("--trim", dest="trim", action="store_true", default=None,
                   help="cut still parts at the start and end, and pauses inside (re-timing the rest; "
                   "default: on for bags, off for files)")
    p.add_argument("--no-trim", dest="trim", action="store_false", help="keep every sample")
    p.add_argument("--trim-speed", type=float, default=0.02,
                   help="still = slower than this (m/s, over a 0.2 s window; default 0.02) ...")
    p.add_argument("--trim-angular-speed", type=float, default=0.2,
                   help="... and turning slower than this (rad/s; default 0.2)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress line")
    p.set_defaults(func=_cmd_fit)

    p = sub.add_parser("rollout", help="integrate the DS from a start pose, write t,x,y,z,qw,qx,qy,qz")
    p.add_argument("model", type=Path)
    p.add_argument("--start", type=float, nargs=7, metavar=("x", "y", "z", "qw", "qx", "qy", "qz"),
                   help="start pose in the demonstration's frame (default: its first pose)")  # fmt: skip
    p.add_argument("--duration", type=float, help="seconds (default: the demonstration's duration)")
    p.add_argument("--dt", type=float, default=0.002, help="integration step in s (default 0.002)")
    p.add_argument("-o", "--output", type=Path, required=True)
    p.set_defaults(func=_cmd_rollout)

    p = sub.add_parser(
        "evaluate", parents=[units],
        help="reproduction errors, convergence from random starts, tick time")
    p.add_argument("model", type=Path)
    p.add_argument("demo", type=Path)
    p.add_argument("--starts", type=int, default=100, help="random starts (default 100)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    p.set_defaults(func=_cmd_evaluate)

    p = sub.add_parser("plot", parents=[units], help="write the fit's figures (PNG) to a directory")
    p.add_argument("model", type=Path)
    p.add_argument("demo", type=Path)
    p.add_argument("-o", "--output", type=Path, required=True)
    p.set_defaults(func=_cmd_plot)

    p = sub.add_parser("record", help="record a demonstration from a hand and a bottle PoseStamped topic")
    p.add_argument("--hand-topic", required=True, help="hand (or tool) PoseStamped, e.g. /vicon/hand/hand")
    p.add_argument("--object-topic", help="bottle PoseStamped, e.g. /vicon/bottle/bottle")
    p.add_argument("--duration", type=float, help="seconds (default: until Ctrl-C)")
    p.add_argument("--grasp-offset-out", type=Path, help="write the grasp offset T_OG as a target_node YAML file")
    p.add_argument("--bag", type=Path, help="also write the raw topics as a rosbag2 to this (new) directory")
    p.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap", help="bag storage (default mcap)")
    p.add_argument("--time-scale", type=float, default=1.0, help="seconds per unit of the stamps (default 1)")
    p.add_argument("--position-scale", type=float, default=1.0,
                   help="metres per unit of the published positions (0.001 for a bridge in mm; default 1)")
    p.add_argument("-o", "--output", type=Path, required=True, help="demonstration CSV")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress line")
    p.set_defaults(func=_cmd_record)

    p = sub.add_parser(
        "report", parents=[units],
        help="one self-contained HTML page: figures, evaluation numbers, fit settings")
    p.add_argument("model", type=Path)
    p.add_argument("demo", type=Path)
    p.add_argument("-o", "--output", type=Path, required=True, help="directory (report.html is written there)")
    p.add_argument("--starts", type=int, default=100, help="random starts of the convergence plot (default 100)")
    p.add_argument("--open", action="store_true", help="open the page in the default browser")
    p.set_defaults(func=_cmd_report)

    from coupled_ds_ros.tools.calibrate import add_parser as add_calibrate_parser

    add_calibrate_parser(sub)  # coupled-ds calibrate (tools/calibrate.py)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (DemonstrationError, ModelFileError, ValueError) as exc:
        print(f"coupled-ds: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # output piped into head & co.
        sys.stderr.close()
        return 0


if __name__ == "__main__":
    sys.exit(main())
