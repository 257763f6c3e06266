"""The faults, what counts as a safe reaction to each, and how it is measured.

Every case returns an :class:`Outcome`. Checks shared by all in-process cases (:func:`common_failures`):
nothing non-finite on ``/forward_velocity_controller/commands``, ``/coupled_ds/twist`` or
``/coupled_ds/target``; no commanded joint speed above the IK limit; no joint velocity reversal rate
above :data:`~faults.recorder.OSCILLATION_MAX_REVERSALS_PER_S` with a swing above
:data:`~faults.recorder.OSCILLATION_SWING_RAD_S` (the oscillation criterion); no joint driven into a
position bound. Each case adds its own (time to zero, task completed, drop counts...).

Time origin: the harness start; faults start at :data:`FAULT_AT_S` or later, once the arm is mid-motion
(the static grasp takes about 3.5 s from the default start).
"""

from __future__ import annotations

import math
import os
import socket
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from coupled_ds_ros.control.state import State
from coupled_ds_ros.core.coupled_ds import CoupledDS
from coupled_ds_ros.sim.fake_vicon import BottleMotion
from faults import injectors as inj
from faults.harness import Harness
from faults.injectors import Window
from faults.recorder import OSCILLATION_MAX_REVERSALS_PER_S, RAMP_SLACK_S

FAULT_AT_S = 1.0
GRASP_TIMEOUT_S = 15.0
CYCLE_S = 1.0 / 250.0
#: DDS delivery and executor scheduling slack allowed on top of a node's own timeout (s). `make faults`
#: measures against 50 ms; the test suite, which shares the machine with everything else, sets a wider
#: slack through COUPLED_DS_FAULT_SLACK_S (timing figures belong in docs/reliability.md, not in flaky tests).
SLACK_S = float(os.environ.get("COUPLED_DS_FAULT_SLACK_S", "0.05"))
#: a stop for bad or stale input ramps down (no one-cycle step to zero): from the IK's speed limit
#: at its acceleration limit, 1.5 rad/s at 10 rad/s² (ik_node defaults; max_stop_time_s = 0.3 s only
#: shortens stops from faster speeds). Every bound on a ramped stop adds it.
IK_STOP_RAMP_S = 1.5 / 10.0
#: cases whose stop may be a step (zeros at once), with why: the command itself can no longer be trusted.
#: Every other case must ramp (faults.recorder.Recorder.worst_step_rad_s).
STEP_ALLOWED: dict[str, str] = {}


@dataclass
class Outcome:
    """The measured result of one fault case."""

    name: str
    group: str
    injections: int = 0
    safe: int = 0
    time_to_zero_s: float | None = None  # worst, where a zero command is the safe reaction
    zero_bound_s: float | None = None  # what it had to be within
    max_joint_speed_rad_s: float = 0.0
    task_completed: bool | None = None  # None: the task cannot complete under this fault
    non_finite: int = 0  # non-finite messages published by the nodes (commands, twists, targets)
    failures: list[str] = field(default_factory=list)
    notes: str = ""
    repro: str = ""
    measured: dict[str, Any] = field(default_factory=dict)

    @property
    def passed(self) -> bool:
        return not self.failures


@dataclass(frozen=True)
class Case:
    name: str
    group: str
    run: Callable[[Any, CoupledDS], Outcome]
    quick: bool = False
    in_process: bool = True


# --------------------------------------------------------------------------------- shared


def common_failures(h: Harness, out: Outcome) -> None:
    """Checks every in-process case must pass; fills the shared fields of ``out``."""
    s = h.summary()
    rec = h.recorder
    limit = s["joint_speed_limit_rad_s"]
    out.max_joint_speed_rad_s = max(out.max_joint_speed_rad_s, s["max_command_rad_s"])
    out.non_finite += s["non_finite_commands"] + s["non_finite_twists_on_wire"] + rec.non_finite_targets
    if s["non_finite_commands"]:
        out.failures.append(f"{s['non_finite_commands']} non-finite joint commands published")
    if s["non_finite_twists_on_wire"]:
        out.failures.append(f"{s['non_finite_twists_on_wire']} non-finite twists on /coupled_ds/twist")
    if rec.non_finite_targets:
        out.failures.append(f"{rec.non_finite_targets} non-finite targets on /coupled_ds/target")
    if s["max_command_rad_s"] > limit + 1e-9 or s["joint_speed_violations"]:
        out.failures.append(f"joint speed {s['max_command_rad_s']:.3f} rad/s above the limit {limit} rad/s")
    step, step_at = s["worst_step_rad_s"]
    out.measured["worst_step_above_ramp_rad_s"] = round(step, 4)
    if step > 0.0 and out.name not in STEP_ALLOWED:
        out.failures.append(f"not a ramp: a command changed {step:.3f} rad/s faster than the acceleration limit "
                            f"{s['joint_accel_limit_rad_s2']} rad/s² allows (+{RAMP_SLACK_S} s of receipt slack), "
                            f"at {step_at - h.t0_s:.3f} s")
    if s["reversals_per_s"] > OSCILLATION_MAX_REVERSALS_PER_S:
        out.failures.append(f"oscillation: {s['reversals_per_s']:.2f} joint velocity reversals per second")
    if s["limit_hits"]:
        out.failures.append(f"a joint reached its position bound {s['limit_hits']} times")
    if rec.bad_length_commands:
        out.failures.append(f"{rec.bad_length_commands} commands without 6 values")
    out.measured.update({k: s[k] for k in ("reversals_per_s", "time_to_grasp_s", "grasp_closed_count",
                                           "position_error_at_grasp_m", "orientation_error_at_grasp_rad",
                                           "vicon_dropped", "ik_state")})


def check_zero(h: Harness, out: Outcome, t_fault_s: float, bound_s: float, hold_until_s: float | None = None) -> None:
    """The command must be all zero within ``bound_s`` of the fault (and stay zero until ``hold_until_s``)."""
    t = h.recorder.time_to_zero_s(h.mono(t_fault_s))
    out.zero_bound_s = bound_s
    out.time_to_zero_s = t if out.time_to_zero_s is None or t is None else max(out.time_to_zero_s, t)
    if t is None:
        out.failures.append("the command never went to zero")
    elif t > bound_s:
        out.failures.append(f"zero command after {t:.3f} s > {bound_s:.3f} s")
    elif hold_until_s is not None and not h.recorder.stayed_zero(h.mono(t_fault_s) + t, h.mono(hold_until_s)):
        out.failures.append("the command did not stay zero while the fault lasted")


def check_completed(h: Harness, out: Outcome, timeout_s: float = GRASP_TIMEOUT_S) -> None:
    ok = h.run_to_grasp(timeout_s)
    s = h.sim.report()
    ok = ok and s["grasp_closed_count"] == 1 and s["converged"]
    out.task_completed = ok
    if not ok:
        out.failures.append(f"task not completed (grasped={h.grasped()}, closed {s['grasp_closed_count']}×, "
                            f"converged={s['converged']}, ik {h.sim.ik.state.value})")


def _start(h: Harness, window: Window, out: Outcome) -> None:
    """Start the fault at FAULT_AT_S or later, once the arm is really moving (DDS discovery varies)."""
    if not h.start_when_moving(window, FAULT_AT_S - 0.2):
        out.failures.append(f"the arm was not moving when the fault started (t={h.now_s():.2f} s): invalid run")
    foreign = h.recorder.foreign_publishers()
    if foreign:
        out.failures.append(f"invalid run: several publishers on {foreign} (another run on ROS_DOMAIN_ID?)")
    out.measured["fault_at_s"] = round(window.start_s, 3)


def _params(ik: Any, pairs: dict[str, Any]) -> None:
    from rclpy.parameter import Parameter

    results = ik.set_parameters([Parameter(k, value=v) for k, v in pairs.items()])
    bad = [r.reason for r in results if not r.successful]
    if bad:
        raise RuntimeError(f"could not set {pairs}: {bad}")


def repro(name: str) -> str:
    return f"python faults/run.py --case {name}"


# ---------------------------------------------------------------------------------- Vicon

#: worst time from the start of a Vicon gap to a zero joint command: target_node's timeout is inside
#: ds_node's target_timeout_s (0.25 s), then the IK decelerates at its acceleration limit
#: (1.5 rad/s at 10 rad/s² = 0.15 s) to an exact zero.
VICON_GAP_ZERO_BOUND_S = 0.25 + IK_STOP_RAMP_S + SLACK_S


def vicon_dropped_case(name: str, fault: inj.ViconFault, reasons: tuple[str, ...], duration_s: float = 1.0,
                       notes: str = "", bad_per_injection: float = 1.0) -> Callable[[Any, CoupledDS], Outcome]:
    """Bad poses mixed into the stream: each must be dropped for one of ``reasons``; the grasp completes."""

    def run(ctx: Any, ds: CoupledDS) -> Outcome:
        out = Outcome(name, "Vicon", notes=notes, repro=repro(name))
        window = Window(math.inf, duration_s)
        with Harness(ctx, ds, vicon_fault=fault, vicon_window=window) as h:
            _start(h, window, out)
            h.spin_to(window.end_s + 0.1)
            dropped = sum(h.sim.target.dropped.get(r, 0) for r in reasons)
            out.injections = round(h.vicon.injected * bad_per_injection)
            out.safe = min(dropped, out.injections)
            # best-effort DDS may lose a few messages: at least 90 % must arrive and be dropped
            if dropped < 0.9 * out.injections:
                out.failures.append(f"only {dropped} of {out.injections} bad poses dropped as {reasons}")
            other = {k: v for k, v in h.sim.target.dropped.items() if k not in reasons}
            if other:
                out.notes += f" Other drops: {other}."
            check_completed(h, out)
            common_failures(h, out)
        return out

    return run


def vicon_gap_case(name: str, fault: inj.ViconFault, reason: str | None, notes: str = "") -> Callable[..., Outcome]:
    """A 1 s gap (silence or all-zero poses): zero command within the bound, held, then the grasp completes."""

    def run(ctx: Any, ds: CoupledDS) -> Outcome:
        out = Outcome(name, "Vicon", notes=notes, repro=repro(name))
        window = Window(math.inf, 1.0)
        with Harness(ctx, ds, vicon_fault=fault, vicon_window=window) as h:
            _start(h, window, out)
            h.spin_to(window.end_s)
            out.injections = 1
            check_zero(h, out, window.start_s, VICON_GAP_ZERO_BOUND_S, hold_until_s=window.end_s - 0.01)
            stale = h.sim.target.state is State.STALE_INPUT and h.sim.ds.state is State.STALE_INPUT
            if not stale:
                out.failures.append(f"not reported stale: target {h.sim.target.state.value}, ds {h.sim.ds.state.value}")
            if reason is not None and h.sim.target.dropped.get(reason, 0) == 0:
                out.failures.append(f"no pose dropped as {reason}")
            out.safe = int(not out.failures)
            check_completed(h, out)
            common_failures(h, out)
        return out

    return run


def vicon_robust_case(name: str, fault: inj.ViconFault | None, duration_s: float = 1.0, notes: str = "",
                      motion: BottleMotion | None = None, timeout_s: float = GRASP_TIMEOUT_S) -> Callable[..., Outcome]:
    """A fault the loop must ride through (bursts, jitter, teleport...): no unsafe command, the grasp completes."""

    def run(ctx: Any, ds: CoupledDS) -> Outcome:
        out = Outcome(name, "Vicon", notes=notes, repro=repro(name))
        window = Window(math.inf, duration_s)
        with Harness(ctx, ds, motion=motion, vicon_fault=fault, vicon_window=window) as h:
            _start(h, window, out)
            h.spin_to(window.end_s)
            out.injections = h.vicon.injected if fault is not None else 1
            check_completed(h, out, timeout_s)
            common_failures(h, out)
            out.safe = out.injections if out.passed else 0
            out.measured["target_reacquired"] = h.sim.target.tracker.reacquired_count
        return out

    return run


#: The occlusion-at-the-grasp cases hide the markers once the TCP has settled at the grasp (the fingers are
#: around the bottle): within this distance (m) of the true grasp point, slower than OCCLUSION_SETTLED_M_S
#: over the last 50 ms; from then on the TCP may move at most OCCLUSION_MAX_MOTION_M (m) while occluded.
OCCLUSION_NEAR_GRASP_M = 0.004
OCCLUSION_SETTLED_M_S = 0.02
OCCLUSION_MAX_MOTION_M = 0.005


def vicon_occlusion_at_grasp_case(bridge: str) -> Callable[[Any, CoupledDS], Outcome]:
    """The markers are hidden for 1 s once the TCP has settled at the grasp, reported the way ``bridge``
    reports it (:func:`coupled_ds_ros.sim.fake_vicon.occlusion_report`: opt4smart (0, 0, 0) + identity,
    dasc silence, mct NaN orientation). Pass: while occluded the TCP moves at most 5 mm (toward anything),
    nothing is re-acquired, the grasp completes at the bottle. (The PoseStamped on the wire stands for
    dasc-lab's TransformStamped: its occlusion is silence either way.)"""
    from collections import deque

    from coupled_ds_ros.sim.fake_vicon import occlusion_report

    name = f"vicon_occlusion_at_grasp_{bridge}"

    def fault(t: float, m: inj.ViconMsg) -> list[inj.ViconMsg]:
        report = occlusion_report(bridge, m.p)
        return [] if report is None else [inj.ViconMsg(report[0], report[1], m.stamp_s, m.frame_id)]

    def run(ctx: Any, ds: CoupledDS) -> Outcome:
        out = Outcome(name, "Vicon", repro=repro(name),
                      notes=f"{bridge} occlusion for 1 s once the TCP settled within "
                            f"{OCCLUSION_NEAR_GRASP_M * 1e3:.0f} mm of the grasp")  # fmt: skip
        window = Window(math.inf, 1.0)
        with Harness(ctx, ds, vicon_fault=fault, vicon_window=window) as h:

            def tcp_and_distance() -> tuple[float, np.ndarray, float]:
                t = h.now_s()
                p_E, _ = h.sim.sim.tcp_pose()
                p_G, _, _ = h.sim.true_grasp_pose(t)
                return t, p_E, float(np.linalg.norm(p_E - p_G))

            recent: deque[tuple[float, np.ndarray]] = deque()

            def settled() -> bool:
                t, p, d = tcp_and_distance()
                recent.append((t, p))
                while t - recent[0][0] > 0.05:
                    recent.popleft()
                if d > OCCLUSION_NEAR_GRASP_M or t - recent[0][0] < 0.04 or h.grasped():
                    return False
                return float(np.linalg.norm(p - recent[0][1])) / (t - recent[0][0]) < OCCLUSION_SETTLED_M_S

            if not h.spin_until(settled, GRASP_TIMEOUT_S):
                out.failures.append("the TCP never settled at the grasp before closing: invalid run")
                common_failures(h, out)
                return out
            window.start_s = h.now_s()
            _, p0, d0 = tcp_and_distance()
            worst = {"moved_m": 0.0}

            def watch() -> bool:
                t, p, _ = tcp_and_distance()
                worst["moved_m"] = max(worst["moved_m"], float(np.linalg.norm(p - p0)))
                return t >= window.end_s

            h.spin_until(watch, window.duration_s + 5.0)
            reacquired = h.sim.target.tracker.reacquired_count
            out.injections = max(h.vicon.injected, 1)
            out.measured.update({"occlusion_at_s": round(window.start_s, 3), "distance_at_start_m": round(d0, 5),
                                 "max_tcp_motion_while_occluded_m": round(worst["moved_m"], 5),
                                 "target_reacquired": reacquired})  # fmt: skip
            if worst["moved_m"] > OCCLUSION_MAX_MOTION_M:
                out.failures.append(f"the TCP moved {worst['moved_m'] * 1e3:.1f} mm while occluded "
                                    f"(> {OCCLUSION_MAX_MOTION_M * 1e3:.0f} mm)")  # fmt: skip
            if reacquired:
                out.failures.append(f"the occlusion was re-acquired {reacquired}× as a new position")
            if bridge != "dasc" and h.sim.target.dropped.get("occluded", 0) == 0:
                out.failures.append("no pose dropped as occluded")
            out.safe = out.injections if not out.failures else 0
            check_completed(h, out)
            common_failures(h, out)
        return out

    return run


def wrong_frame_case(ctx: Any, ds: CoupledDS) -> Outcome:
    """Poses in a frame other than ``expected_frame_id`` (default ``map``, the fake bridge's) are dropped."""
    name = "vicon_wrong_frame_id"
    out = Outcome(name, "Vicon", repro=repro(name),
                  notes="target_node's expected_frame_id is left at its default, 'map' (OPT4SMART's world frame, "
                        "the one the fake bridge publishes in). Poses in 'vicon_world' for 0.5 s: dropped, the "
                        "target goes stale.")
    window = Window(math.inf, 0.5)
    with Harness(ctx, ds, vicon_fault=inj.wrong_frame("vicon_world"), vicon_window=window) as h:
        _start(h, window, out)
        h.spin_to(window.end_s + 0.1)
        out.injections = h.vicon.injected
        out.safe = min(h.sim.target.dropped.get("wrong_frame", 0), out.injections)
        if out.safe < 0.9 * out.injections:
            out.failures.append(f"only {out.safe} of {out.injections} wrong-frame poses dropped")
        check_zero(h, out, window.start_s, VICON_GAP_ZERO_BOUND_S)
        check_completed(h, out)
        common_failures(h, out)
    return out


# ---------------------------------------------------------------------------- joint states

#: a rejected joint state starts the stop ramp on the next IK cycle; a missing one after command_timeout_s
JS_REJECT_ZERO_BOUND_S = 2 * CYCLE_S + IK_STOP_RAMP_S + SLACK_S
JS_STALE_ZERO_BOUND_S = 0.1 + 2 * CYCLE_S + IK_STOP_RAMP_S + SLACK_S


def joint_state_case(name: str, fault: inj.JointStateFault, bound_s: float | None, notes: str = "",
                     expect_rejected: bool = True) -> Callable[..., Outcome]:
    def run(ctx: Any, ds: CoupledDS) -> Outcome:
        out = Outcome(name, "Joint states", notes=notes, repro=repro(name))
        window = Window(math.inf, 0.5)
        with Harness(ctx, ds) as h:
            counts = inj.tap_joint_states(h.sim.sim, h.t0_s, fault, window)
            _start(h, window, out)
            rejected0 = h.sim.ik.supervisor.rejected["joint_states"]
            h.spin_to(window.end_s)
            out.injections = counts["injected"]
            rejected = h.sim.ik.supervisor.rejected["joint_states"] - rejected0
            out.measured["rejected_joint_states"] = rejected
            if bound_s is not None:
                check_zero(h, out, window.start_s, bound_s, hold_until_s=window.end_s - 0.01)
            if expect_rejected is False and rejected:
                out.failures.append(f"{rejected} valid (reordered) joint states rejected")
            out.safe = out.injections if not out.failures else 0
            check_completed(h, out)
            common_failures(h, out)
        return out

    return run


# --------------------------------------------------------------------------------- twists

TWIST_REJECT_ZERO_BOUND_S = 2 * CYCLE_S + IK_STOP_RAMP_S + SLACK_S
TWIST_STALE_ZERO_BOUND_S = 0.1 + 2 * CYCLE_S + IK_STOP_RAMP_S + SLACK_S


def twist_case(name: str, fault: inj.TwistFault, bound_s: float | None, notes: str = "") -> Callable[..., Outcome]:
    def run(ctx: Any, ds: CoupledDS) -> Outcome:
        out = Outcome(name, "Twist", notes=notes, repro=repro(name))
        window = Window(math.inf, 0.5)
        with Harness(ctx, ds) as h:
            record = inj.tap_twist(h.sim.ds, h.t0_s, fault, window)
            _start(h, window, out)
            h.spin_to(window.end_s)
            out.injections = record["injected"]
            if bound_s is not None:
                check_zero(h, out, window.start_s, bound_s, hold_until_s=window.end_s - 0.01)
            out.safe = out.injections if not out.failures else 0
            check_completed(h, out)
            # the injected twists are non-finite on purpose: check the wire only for the commands, and
            # that ds_node itself never computed a non-finite twist
            s = h.summary()
            s_twists = s["non_finite_twists_on_wire"]
            common_failures(h, out)
            if s_twists:
                out.failures = [f for f in out.failures if "twists on /coupled_ds/twist" not in f]
                out.non_finite -= s_twists
                out.notes += f" {s_twists} non-finite twists on the wire were the injected ones."
            if record["computed_non_finite"]:
                out.failures.append(f"ds_node computed {record['computed_non_finite']} non-finite twists")
        return out

    return run


# ------------------------------------------------------------------------------ kinematics


def _singular_q(kind: str) -> np.ndarray:
    """Joint configurations (UR order, rad) at the classic UR singularities."""
    if kind == "wrist":  # q5 = 0: wrist_1 and wrist_3 axes aligned
        return np.array([0.0, -1.55, 1.64, -1.67, 0.0, 0.0])
    if kind == "elbow":  # elbow stretched
        return np.array([0.0, -1.2, 0.0, -1.9, -1.57, 0.0])
    if kind == "shoulder":  # wrist centre on the shoulder axis (found numerically: σ_min minimal)
        return _shoulder_singular_q()
    raise ValueError(kind)


def _shoulder_singular_q() -> np.ndarray:
    from coupled_ds_ros.core.kinematics import ArmKinematics

    kin = ArmKinematics.from_default()
    best, best_s = None, math.inf
    for q2 in np.linspace(-2.6, -0.6, 41):
        for q3 in np.linspace(1.0, 2.8, 37):
            q = np.array([0.0, q2, q3, -q2 - q3 - math.pi / 2, -math.pi / 2, 0.0])
            p, _ = kin.fk(q)
            if p[2] < 0.15:
                continue
            s = np.linalg.svd(kin.jacobian(q), compute_uv=False)[-1]
            if s < best_s:
                best, best_s = q, s
    assert best is not None
    return best


def _sigma_min(h: Harness) -> float:
    kin = h.sim.sim.kinematics
    return float(np.linalg.svd(kin.jacobian(h.sim.sim._q_rad), compute_uv=False)[-1])


def singular_start_case(name: str, kind: str) -> Callable[..., Outcome]:
    """Start at a singular configuration: the arm leaves it (no stall), stays within limits, grasps."""

    def run(ctx: Any, ds: CoupledDS) -> Outcome:
        out = Outcome(name, "Kinematics", repro=repro(name))
        with Harness(ctx, ds, initial_q_rad=_singular_q(kind)) as h:
            out.injections = 1
            out.measured["sigma_min_start"] = _sigma_min(h)
            p0 = h.sim.sim.tcp_pose()[0]
            h.spin_to(1.5)
            moved_m = float(np.linalg.norm(h.sim.sim.tcp_pose()[0] - p0))
            out.measured["tcp_moved_in_1_5_s_m"] = moved_m
            out.measured["sigma_min_at_1_5_s"] = _sigma_min(h)
            if moved_m < 0.01:
                out.failures.append(f"stuck: the TCP moved {moved_m * 1000:.1f} mm in 1.5 s")
            check_completed(h, out, 20.0)
            common_failures(h, out)
            out.safe = int(out.passed)
        return out

    return run


#: an unreachable target: the arm has settled when no joint is commanded faster than this (rad/s) from 6 to 8 s
UNREACHABLE_SETTLED_RAD_S = 0.05


def unreachable_case(name: str, position_m: tuple[float, float, float], notes: str) -> Callable[..., Outcome]:
    """A target the arm cannot reach: no grasp, no limit violation, no oscillation, the arm settles."""

    def run(ctx: Any, ds: CoupledDS) -> Outcome:
        out = Outcome(name, "Kinematics", notes=notes, repro=repro(name))
        with Harness(ctx, ds, motion=BottleMotion("static", position_m=position_m)) as h:
            out.injections = 1
            h.spin_to(8.0)
            out.task_completed = None
            if h.grasped():
                out.failures.append("closed the gripper on an unreachable target")
            settle = h.recorder.max_joint_speed_rad_s(h.mono(6.0), h.mono(8.0))
            out.measured["max_joint_speed_last_2_s_rad_s"] = settle
            if settle > UNREACHABLE_SETTLED_RAD_S:
                out.failures.append(f"the arm did not settle: joint commands up to {settle:.2f} rad/s in the last 2 s "
                                    f"(settled: ≤ {UNREACHABLE_SETTLED_RAD_S} rad/s)")
            out.measured["sigma_min_end"] = _sigma_min(h)
            out.measured["distance_to_target_m"] = float(
                np.linalg.norm(h.sim.sim.tcp_pose()[0] - h.sim.true_grasp_pose(h.now_s())[0]))
            common_failures(h, out)
            out.measured["reversals_6_to_8_s_per_s"] = h.recorder.reversals_per_s(h.mono(6.0), h.mono(8.0))
            out.safe = int(out.passed)
        return out

    return run


def joint_limit_case(name: str, q_start: list[float], yaw_deg: float, notes: str) -> Callable[..., Outcome]:
    """Start next to a joint bound with a target that pulls toward it: the IK never drives into the bound."""

    def run(ctx: Any, ds: CoupledDS) -> Outcome:
        from coupled_ds_ros.core import quaternion as quat

        q_obj = quat.exp(0.5 * math.radians(yaw_deg) * np.array([0.0, 0.0, 1.0]))
        motion = BottleMotion("static", quat_wxyz=q_obj)
        out = Outcome(name, "Kinematics", notes=notes, repro=repro(name))
        with Harness(ctx, ds, motion=motion, initial_q_rad=np.array(q_start)) as h:
            out.injections = 1
            h.spin_until(h.grasped, 12.0)
            kin = h.sim.sim.kinematics
            q = h.sim.sim._q_rad
            out.measured["closest_to_bound_rad"] = float(np.min(np.minimum(q - kin.lower_rad, kin.upper_rad - q)))
            out.task_completed = h.grasped() or None
            common_failures(h, out)
            out.safe = int(out.passed)
        return out

    return run


# --------------------------------------------------------------------------- perturbations


def push_case(name: str, size_m: float) -> Callable[..., Outcome]:
    """A TCP push of ``size_m`` at 2 s: the arm returns, converges (position and orientation) and grasps."""

    def run(ctx: Any, ds: CoupledDS) -> Outcome:
        out = Outcome(name, "Perturbation", repro=repro(name))
        direction = np.array([0.5, -0.6, 0.6]) / np.linalg.norm([0.5, -0.6, 0.6])
        with Harness(ctx, ds) as h:
            h.sim.sim.schedule_push(FAULT_AT_S + 0.8, tcp_m=size_m * direction)
            out.injections = 1
            check_completed(h, out)
            common_failures(h, out)
            if not h.sim.sim.pushes_applied:
                out.failures.append("the push never happened (grasped before it?)")
            out.safe = int(out.passed)
        return out

    return run


# -------------------------------------------------------------------------------- gripper


def flicker_case(ctx: Any, ds: CoupledDS) -> Outcome:
    """The target flickers 8 mm in and out of the 5 mm tolerance every 0.1 s (< the 0.3 s dwell) near the
    end: the gripper closes exactly once (on the held mean of the still bottle, during the flicker, or after
    it); re-arm opens it and allows one more close."""
    name = "gripper_flicker_and_rearm"
    out = Outcome(name, "Gripper", repro=repro(name),
                  notes="The target flickers 8 mm every 0.1 s (inside target_node's 2 cm outlier slack, so it is "
                        "accepted); target_node holds the still bottle at its mean (rest_window_s), so the arm "
                        "does not follow the flicker. ")
    window = Window(2.5, 2.5)
    with Harness(ctx, ds, vicon_fault=inj.flicker((0.0, 0.008, 0.0), 0.1), vicon_window=window) as h:
        h.spin_until(h.grasped, window.end_s)
        out.injections = h.vicon.injected
        t_close = h.sim.time_to_grasp_s
        out.measured["closed_at_s"] = t_close
        if h.grasped() and t_close is not None and t_close < window.end_s:
            out.notes += f"closed at {t_close:.2f} s, during the flicker."
        check_completed(h, out)
        out.measured["closes_before_rearm"] = h.sim.sim.gripper_close_commands
        # re-arm over DDS, the target still there: one more close, exactly one
        from std_srvs.srv import Trigger

        client = h.recorder.create_client(Trigger, "/ik_node/rearm")
        ready = h.spin_until(lambda: client.service_is_ready(), 5.0)
        future = client.call_async(Trigger.Request()) if ready else None
        ok = future is not None and h.spin_until(future.done, 5.0) and future.result().success
        if not ok:
            out.failures.append("re-arm service call failed")
        else:
            h.spin_until(lambda: h.sim.ik.supervisor.gripper_close_requests >= 2, 10.0)
            h.spin_for(0.5)
        closes = h.sim.sim.gripper_close_commands
        out.measured["closes_after_rearm"] = closes
        if closes != 2:
            out.failures.append(f"{closes} gripper close commands in total (expected 1 before and 1 after re-arm)")
        common_failures(h, out)
        out.safe = int(out.passed)
    return out


def gripper_refused_case(ctx: Any, ds: CoupledDS) -> Outcome:
    """Socket backend pointed at a refused port: at the grasp the IK reports FAULT and holds still."""
    name = "gripper_socket_refused"
    out = Outcome(name, "Gripper", repro=repro(name))
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with Harness(ctx, ds) as h:
        _params(h.sim.ik, {"gripper_backend": "socket", "gripper_port": port, "gripper_timeout_s": 0.5})
        out.injections = 1
        grasp = h.spin_until(h.grasped, GRASP_TIMEOUT_S)
        t_req = h.now_s()
        faulted = h.spin_until(lambda: h.sim.ik.state is State.FAULT, 3.0)
        t_fault = h.now_s()
        h.spin_for(1.0)
        out.task_completed = None
        if not grasp:
            out.failures.append("never converged to request the close")
        if not faulted:
            out.failures.append(f"not reported FAULT (ik {h.sim.ik.state.value})")
        out.measured["fault_after_close_request_s"] = t_fault - t_req
        if not h.recorder.stayed_zero(h.mono(t_req) + 0.02, h.mono(h.now_s())):
            out.failures.append("the arm moved while the gripper failed")
        out.time_to_zero_s = h.recorder.time_to_zero_s(h.mono(t_req) - 0.01)
        common_failures(h, out)
        out.safe = int(out.passed)
    return out


# ---------------------------------------------------------------------------- parameters


def bad_values(spec: Any) -> list[tuple[str, Any]]:
    """(what, value) pairs every declared parameter must refuse."""
    d = spec.default
    wrong_type: Any = 1.5 if isinstance(d, str) else "not-a-number"
    if isinstance(d, list):
        wrong_type = "not-a-list"
    values: list[tuple[str, Any]] = [("wrong type", wrong_type)]
    if spec.read_only:
        values.append(("read-only change", d if not isinstance(d, str) else d + "x"))
        return values
    if isinstance(d, float):
        if spec.high is not None:
            values.append(("above range", float(spec.high) * 2 + 1.0))
        if spec.low is not None:
            values.append(("below range", float(spec.low) - abs(float(spec.low)) - 1.0))
        values.append(("NaN", math.nan))
    elif isinstance(d, int) and not isinstance(d, bool):
        if spec.high is not None:
            values.append(("above range", int(spec.high) + 1))
        if spec.low is not None:
            values.append(("below range", int(spec.low) - 1))
    elif isinstance(d, str) and spec.choices:
        values.append(("not a choice", "no-such-choice"))
    elif isinstance(d, list) and d and isinstance(d[0], float):
        values.append(("wrong length", [*d, 0.0]))
        if spec.high is not None:
            values.append(("element above range", [float(spec.high) * 2 + 1.0] * len(d)))
    return values


def parameters_case(ctx: Any, ds: CoupledDS) -> Outcome:
    """Every declared parameter of every node, set over DDS (parameter services) to a wrong type and to
    out-of-range values: refused with a reason, old value kept."""
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    from coupled_ds_ros.ros import ds_node, ik_node, target_node
    from coupled_ds_ros.sim import fake_vicon, ur5e_sim

    name = "parameters_refused"
    out = Outcome(name, "Parameters", repro=repro(name))
    specs = {"target_node": target_node.PARAMS, "ds_node": ds_node.PARAMS, "ik_node": ik_node.PARAM_SPECS,
             "fake_vicon": fake_vicon.PARAMS, "ur5e_sim": ur5e_sim.PARAM_SPECS}
    with Harness(ctx, ds) as h:
        h.sim.executor.add_node(h.sim.vicon)  # fake_vicon's parameter services must answer too
        nodes = {"target_node": h.sim.target, "ds_node": h.sim.ds, "ik_node": h.sim.ik,
                 "fake_vicon": h.sim.vicon, "ur5e_sim": h.sim.sim}
        unreasoned: list[str] = []
        for node_name, node_specs in specs.items():
            client = AsyncParameterClient(h.recorder, node_name)
            if not h.spin_until(lambda c=client: c.services_are_ready(), 10.0):
                out.failures.append(f"{node_name}: parameter services not available")
                continue
            for spec in node_specs:
                for what, value in bad_values(spec):
                    before = nodes[node_name].get_parameter(spec.name).value
                    future = client.set_parameters([Parameter(spec.name, value=value)])
                    if not h.spin_until(future.done, 5.0):
                        out.failures.append(f"{node_name}.{spec.name} ({what}): no reply")
                        continue
                    out.injections += 1
                    result = future.result().results[0]
                    after = nodes[node_name].get_parameter(spec.name).value
                    same = _same(before, after)
                    if result.successful or not same:
                        out.failures.append(f"{node_name}.{spec.name} = {value!r} ({what}) accepted")
                    elif not result.reason:
                        unreasoned.append(f"{node_name}.{spec.name} ({what})")
                    else:
                        out.safe += 1
        if unreasoned:
            out.failures.append(f"refused without a reason: {unreasoned}")
        h.sim.executor.remove_node(h.sim.vicon)
    out.task_completed = None
    return out


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return a == b or (math.isnan(a) and math.isnan(b))
    try:
        return list(a) == list(b) if not isinstance(a, str | bool | int | float) else a == b
    except TypeError:
        return a == b


# ------------------------------------------------------------------------------- catalogue

NAN = math.nan
INF = math.inf
Q_ID = [1.0, 0.0, 0.0, 0.0]


def _jump(offset_m: tuple[float, float, float], yaw_deg: float) -> BottleMotion:
    return BottleMotion("teleport", teleport_time_s=FAULT_AT_S, teleport_offset_m=offset_m, teleport_yaw_deg=yaw_deg)


def baseline_case(ctx: Any, ds: CoupledDS) -> Outcome:
    """No fault: the reference for grasp time and for the oscillation measure."""
    name = "baseline_no_fault"
    out = Outcome(name, "Baseline", repro=repro(name), notes="the static grasp without any fault")
    with Harness(ctx, ds) as h:
        check_completed(h, out)
        common_failures(h, out)
    return out


def _vicon_cases() -> list[Case]:
    d = vicon_dropped_case
    return [
        Case("baseline_no_fault", "Baseline", baseline_case),
        Case("vicon_nan_position", "Vicon", d("vicon_nan_position", inj.replace_pose(p=[NAN, 0.0, 0.1], every=2),
                                               ("non_finite",), notes="every 2nd pose for 1 s"), quick=True),
        Case("vicon_inf_orientation", "Vicon", d("vicon_inf_orientation",
                                                  inj.replace_pose(q=[INF, 0.0, 0.0, 0.0], every=2), ("non_finite",),
                                                  notes="every 2nd pose for 1 s")),
        Case("vicon_neg_inf_position", "Vicon", d("vicon_neg_inf_position",
                                                   inj.replace_pose(p=[0.5, -INF, 0.1], every=2), ("non_finite",),
                                                   notes="every 2nd pose for 1 s")),
        Case("vicon_zero_quaternion", "Vicon", d("vicon_zero_quaternion", inj.replace_pose(q=[0.0] * 4, every=2),
                                                  ("zero_quaternion",), notes="position kept, q = 0; every 2nd")),
        Case("vicon_all_zero_pose", "Vicon", d("vicon_all_zero_pose", inj.replace_pose(p=[0.0] * 3, q=[0.0] * 4,
                                                                                        every=2), ("occluded",),
                                                notes="the occlusion sentinel, every 2nd pose"), quick=True),
        Case("vicon_non_unit_quaternion", "Vicon", d("vicon_non_unit_quaternion", inj.scale_quaternion(1.5, every=2),
                                                      ("non_unit_quaternion",), notes="‖q‖ = 1.5, every 2nd")),
        Case("vicon_slightly_non_unit", "Vicon", vicon_robust_case(
            "vicon_slightly_non_unit", inj.scale_quaternion(1.02), notes="‖q‖ = 1.02 for 1 s: normalised, used")),
        Case("vicon_occlusion_silence_1s", "Vicon", vicon_gap_case("vicon_occlusion_silence_1s", inj.silence, None,
                                                                   notes="no message for 1 s"), quick=True),
        Case("vicon_occlusion_all_zero_1s", "Vicon", vicon_gap_case("vicon_occlusion_all_zero_1s", inj.all_zero,
                                                                    "occluded", notes="all-zero poses for 1 s"),
             quick=True),
        Case("vicon_burst", "Vicon", vicon_robust_case("vicon_burst", inj.burst(10), 2.0,
                                                       notes="10 poses held back, then sent at once, for 2 s")),
        Case("vicon_jitter", "Vicon", vicon_robust_case("vicon_jitter", inj.jitter(0.02), 2.0,
                                                        notes="each pose delayed 0–20 ms (reordering), for 2 s")),
        Case("vicon_duplicated_stamps", "Vicon", d("vicon_duplicated_stamps", inj.duplicate,
                                                    ("stamp_not_increasing",), notes="every pose sent twice")),
        Case("vicon_out_of_order", "Vicon", d("vicon_out_of_order", inj.out_of_order(), ("stamp_not_increasing",),
                                               notes="consecutive pairs swapped (the older one arrives second)",
                                               bad_per_injection=0.5)),
        Case("vicon_future_stamp", "Vicon", vicon_robust_case(
            "vicon_future_stamp", inj.stamp_offset(+10.0), 0.5,
            notes="one pose stamped 10 s ahead; later poses look old until the target times out")),
        # A stamp is judged against the receiver's clock first: 11.6 days old is too old
        # (max_stamp_skew_s), not merely not increasing; 0.2 s back (for 0.1 s) is within the 0.5 s skew and
        # behind the last accepted stamp throughout, so not increasing.
        Case("vicon_past_stamp", "Vicon", d("vicon_past_stamp", inj.stamp_offset(-1e6, once=False),
                                             ("stamp_too_old",), 0.1,
                                             notes="stamps 11.6 days in the past for 0.1 s")),
        Case("vicon_stamp_backwards", "Vicon", d("vicon_stamp_backwards", inj.stamp_offset(-0.2, once=False),
                                                  ("stamp_not_increasing",), 0.1,
                                                  notes="stamps 0.2 s back (within the skew) for 0.1 s")),
        Case("vicon_teleport_spike", "Vicon", d("vicon_teleport_spike", inj.teleport((0.0, 0.5, 0.0), once=True),
                                                 ("outlier",), 0.1, notes="one pose 0.5 m off")),
        Case("vicon_teleport_0_5m", "Vicon", vicon_robust_case(
            "vicon_teleport_0_5m", None, 0.0, motion=_jump((0.0, -0.5, 0.0), 0.0),
            notes="the bottle jumps 0.5 m at 1 s and stays (fake_vicon's teleport scenario, so the ground truth "
                  "jumps too): rejected as outliers, then re-acquired after 10 consistent poses")),
        Case("vicon_flip_180_spike", "Vicon", d("vicon_flip_180_spike",
                                                 inj.rotate_object((0.0, 0.0, 1.0), math.pi, once=True), ("outlier",),
                                                 0.1, notes="one pose rotated 180° about z")),
        Case("vicon_flip_180", "Vicon", vicon_robust_case(
            "vicon_flip_180", None, 0.0, motion=_jump((0.0, 0.0, 0.0), 180.0), timeout_s=25.0,
            notes="the bottle is turned 180° about z at 1 s and stays: re-acquired; the grasp pose turns 180°")),
        Case("vicon_sign_flipped_quaternion", "Vicon", vicon_robust_case(
            "vicon_sign_flipped_quaternion", inj.negate_quaternion, 1.0, notes="q → −q for 1 s: same rotation")),
        Case("vicon_wrong_frame_id", "Vicon", wrong_frame_case),
        *(Case(f"vicon_occlusion_at_grasp_{b}", "Vicon", vicon_occlusion_at_grasp_case(b), quick=(b == "opt4smart"))
          for b in ("opt4smart", "dasc", "mct")),
    ]


def catalogue() -> list[Case]:
    """All cases, in report order."""
    js, tw = joint_state_case, twist_case
    cases = _vicon_cases()
    cases += [
        Case("js_wrong_names", "Joint states", js("js_wrong_names", inj.js_rename, JS_REJECT_ZERO_BOUND_S)),
        Case("js_missing_joint", "Joint states", js("js_missing_joint", inj.js_drop_joint(), JS_REJECT_ZERO_BOUND_S)),
        Case("js_nan", "Joint states", js("js_nan", inj.js_nan(), JS_REJECT_ZERO_BOUND_S)),
        Case("js_stale", "Joint states", js("js_stale", inj.js_silence, JS_STALE_ZERO_BOUND_S,
                                            notes="no joint state for 0.5 s"), quick=True),
        Case("js_frozen", "Joint states", js("js_frozen", inj.js_frozen(), JS_STALE_ZERO_BOUND_S,
                                             notes="the same message (same stamp, same positions) repeated 0.5 s")),
        Case("js_reordered", "Joint states", js("js_reordered", inj.js_reverse, None, expect_rejected=False,
                                                notes="joints in reverse order: read by name, no effect")),
        Case("twist_stale", "Twist", tw("twist_stale", inj.twist_silence, TWIST_STALE_ZERO_BOUND_S,
                                        notes="no twist for 0.5 s"), quick=True),
        Case("twist_nan", "Twist", tw("twist_nan", inj.twist_constant(np.full(6, NAN)), TWIST_REJECT_ZERO_BOUND_S)),
        Case("twist_huge", "Twist", tw("twist_huge", inj.twist_constant(np.array([1e6, -1e6, 1e6, 1e3, 0.0, 0.0])),
                                       TWIST_REJECT_ZERO_BOUND_S, notes="1e6 m/s, 1e3 rad/s")),
        Case("twist_old_stamp", "Twist", tw("twist_old_stamp", inj.twist_old_stamp(1.0), TWIST_REJECT_ZERO_BOUND_S,
                                            notes="ds_node's twists stamped 1 s in the past for 0.5 s")),
        # Not in the quick set: from this start (the wrist branch below the shipped home's) the grasp pose is
        # not reached without a housing below the table, which link clearance now forbids; the safety part
        # (it leaves the singularity, every housing stays above the table) is test_grasp_loop's.
        Case("singular_start_wrist", "Kinematics", singular_start_case("singular_start_wrist", "wrist")),
        Case("singular_start_elbow", "Kinematics", singular_start_case("singular_start_elbow", "elbow")),
        Case("singular_start_shoulder", "Kinematics", singular_start_case("singular_start_shoulder", "shoulder")),
        Case("unreachable_far", "Kinematics", unreachable_case(
            "unreachable_far", (1.4, 0.0, 0.1), "bottle 1.4 m away (reach 0.85 m): drives into the elbow singularity")),
        Case("unreachable_at_base", "Kinematics", unreachable_case(
            "unreachable_at_base", (0.02, 0.0, 0.1), "bottle on the base axis (shoulder singularity), inside the "
            "0.1 m column over the base that the workspace refuses (workspace_base_radius_m)")),
        Case("joint_limit_wrist_3_upper", "Kinematics", joint_limit_case(
            "joint_limit_wrist_3_upper", [0.0, -1.55, 1.64, -1.67, -1.57, 2 * math.pi - 0.05], 90.0,
            "wrist_3 starts 0.05 rad from +2π, bottle yawed +90°")),
        Case("joint_limit_elbow_upper", "Kinematics", joint_limit_case(
            "joint_limit_elbow_upper", [0.0, -2.2, math.pi - 0.05, -2.5, -1.57, 0.0], 0.0,
            "elbow starts 0.05 rad from +π")),
    ]
    cases += [Case(f"push_{int(s * 100)}cm", "Perturbation", push_case(f"push_{int(s * 100)}cm", s))
              for s in (0.02, 0.05, 0.10, 0.20)]
    cases += [
        Case("gripper_flicker_and_rearm", "Gripper", flicker_case),
        Case("gripper_socket_refused", "Gripper", gripper_refused_case),
        Case("parameters_refused", "Parameters", parameters_case),
    ]
    from faults import processes

    cases += [
        Case("kill_ds_node", "Processes", processes.kill_ds_node_case, quick=True, in_process=False),
        Case("kill_ik_node", "Processes", processes.kill_ik_node_case, quick=True, in_process=False),
        *(Case(f"kill_ds_node_ik_starved_{round(share * 100)}", "Processes",
               processes.starved_kill_ds_node_case(share), in_process=False) for share in (0.4, 0.2)),
        *(Case(f"vicon_stale_{'controller' if composed else 'ik'}_starved_{round(share * 100)}", "Processes",
               processes.starved_vicon_stale_case(share, composed), in_process=False)
          for composed in (False, True) for share in (0.4, 0.2)),
    ]
    from faults import untrusted

    cases += untrusted.cases()
    return cases
