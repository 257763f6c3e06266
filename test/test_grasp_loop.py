"""GraspLoop, the one composed loop: what it hands on, how it merges the state, and that the three separate
nodes' control objects, wired as their topics wire them, give the same commands for one recorded input
sequence (the split into nodes is transport only). Fake clock, no DDS."""

from __future__ import annotations

import ast
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from coupled_ds_ros.control.ds_controller import DsConfig, DsController, DsOutput
from coupled_ds_ros.control.grasp_loop import GraspLoop, merge_status, target_update
from coupled_ds_ros.control.gripper import NullGripper
from coupled_ds_ros.control.ik_supervisor import IkOutput
from coupled_ds_ros.control.state import State
from coupled_ds_ros.control.target_monitor import Extrapolation, Prediction, TargetMonitor, TargetStep
from coupled_ds_ros.control.target_tracker import TrackerConfig
from coupled_ds_ros.core.frames import RigidTransform
from coupled_ds_ros.core.kinematics import UR_JOINT_NAMES
from coupled_ds_ros.ros import ds_node as dsn
from coupled_ds_ros.ros import ik_params as ikp
from coupled_ds_ros.ros import target_params as tgp
from coupled_ds_ros.sim.ur5e_sim import DEFAULT_INITIAL_POSITIONS_RAD

REPO = Path(__file__).resolve().parents[1]
BASE = "base_link"
T0 = 1_800_000_000.0  # the clock (s): stamps equal the receipt times
DT = 0.002  # 500 Hz ticks
VICON_EVERY = 5  # 100 Hz


def _values() -> tuple[dict[str, Any], dict[str, Any], dict[str, Any]]:
    """The three nodes' shipped parameter defaults (what config/*.yaml holds)."""
    return (tgp.default_values(), {s.name: s.default for s in dsn.PARAMS},
            {s.name: s.default for s in ikp.PARAM_SPECS})


def _parts(ds_model: Any):
    tv, dv, iv = _values()
    kin = ikp.kinematics_from(iv, *ikp.configured_urdf(iv))
    return (tgp.monitor_from(tv), DsController(ds_model, DsConfig.from_values(dv)),
            ikp.supervisor_from(iv, kin, NullGripper()))


class ThreeNodes:
    """target_node, ds_node and ik_node's control objects wired as their topics wire them, on a bus that
    delivers at once: every message goes through the same input method the node's subscription calls
    (frame and pose checks of a message included); the timers run in the loop's order."""

    def __init__(self, target: Any, ds: DsController, ik: Any) -> None:
        self.target, self.ds, self.ik = target, ds, ik

    def on_joint_state(self, now_s: float, names: list[str], positions: list[float], stamp_s: float) -> None:
        self.ik.on_joint_state(now_s, names, positions, stamp_s)  # ik_node._on_joint_state

    def on_vicon(self, now_s: float, frame_id: str, stamp_s: float, p: np.ndarray, q: np.ndarray) -> None:
        r = self.target.on_pose(now_s, frame_id, stamp_s, p, q)  # target_node._on_sample
        if r.accepted:  # published on coupled_ds/target and coupled_ds/target_twist
            self._deliver(now_s, (r.p_grasp_base, r.q_grasp_base), (r.v_grasp_base, r.omega_grasp_base))

    def _deliver(self, now_s: float, pose: Any, twist: Any) -> None:
        if pose is not None:
            assert self.ds.on_target(now_s, BASE, *pose) is None  # ds_node._on_target
            assert self.ik.on_target(now_s, BASE, *pose) is None  # ik_node._on_target
        assert self.ds.on_target_twist(now_s, BASE, *twist) is None
        assert self.ik.on_target_twist(now_s, *twist) is None

    def tick(self, now_s: float) -> IkOutput:
        if (update := target_update(self.target.step(now_s))) is not None:  # target_node._on_timer
            self._deliver(now_s, *update)
        if (pose := self.ik.measure()) is not None:  # ik_node publishes coupled_ds/ee_pose
            assert self.ds.on_ee_pose(now_s, BASE, *pose) is None
        twist = self.ds.step(now_s).twist_base  # ds_node._tick publishes coupled_ds/twist stamped now
        assert self.ik.on_twist(now_s, BASE, now_s, twist[:3], twist[3:]) is None
        return self.ik.step(now_s)


def _bottle_for(offset_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The Vicon pose (W) of a bottle whose grasp pose (default calibration) is the start TCP + offset."""
    tv, _, iv = _values()
    kin = ikp.kinematics_from(iv, *ikp.configured_urdf(iv))
    p_G, q_G = kin.fk(np.array(DEFAULT_INITIAL_POSITIONS_RAD))
    cfg = tgp.tracker_config_from(tv)
    T_WO = cfg.T_bW.inverse().compose(RigidTransform(p_G + offset_m, q_G)).compose(cfg.T_OG.inverse())
    return T_WO.p, T_WO.q


def _bottle_at(t_s: float, p0: np.ndarray) -> np.ndarray | None:
    """The scenario: still 0.5 s, carried at 5 cm/s for 1 s, a 0.1 s dropout on the way (predicted), at
    rest, a 0.8 s dropout at 2.5 s (the target goes stale), back at rest. None: no Vicon frame."""
    if 1.0 <= t_s < 1.1 or 2.5 <= t_s < 3.3:
        return None
    moved = min(max(t_s - 0.5, 0.0), 1.0)
    return p0 + np.array([0.0, 0.05 * moved, -0.02 * moved])


def _record(ds_model: Any, ticks: int) -> list[tuple]:
    """Run the loop on an arm that follows its velocity command exactly; the input events it received."""
    loop = GraspLoop(*_parts(ds_model))
    p0, q_WO = _bottle_for(np.array([0.06, -0.04, 0.05]))
    q = np.array(DEFAULT_INITIAL_POSITIONS_RAD)
    events: list[tuple] = []
    for i in range(ticks):
        now = T0 + i * DT
        events.append(("js", now, q.tolist()))
        if i % VICON_EVERY == 0 and (p := _bottle_at(i * DT, p0)) is not None:
            events.append(("vicon", now, p, q_WO))
        events.append(("tick", now))
        for e in events[-3:]:
            _apply(loop, e)
        q = q + loop.ik.last_qdot_model * DT
    return events


def _apply(system: Any, event: tuple) -> IkOutput | None:
    kind, now = event[0], event[1]
    if kind == "js":
        system.on_joint_state(now, list(UR_JOINT_NAMES), event[2], now)
        return None
    if kind == "vicon":
        system.on_vicon(now, "map", now, event[2], event[3])
        return None
    out = system.tick(now)
    return out.ik if isinstance(system, GraspLoop) else out


def test_the_three_nodes_control_objects_give_the_loops_commands_for_one_recorded_input_sequence(default_ds):
    events = _record(default_ds, 2500)
    loop, nodes = GraspLoop(*_parts(default_ds)), ThreeNodes(*_parts(default_ds))
    worst = peak = 0.0
    states: set[str] = set()
    for e in events:
        a, b = _apply(loop, e), _apply(nodes, e)
        if a is None:
            continue
        assert a.state == b.state, f"t = {e[1] - T0:.3f} s: {a.state} vs {b.state} ({a.reason} / {b.reason})"
        worst = max(worst, float(np.max(np.abs(a.command - b.command))))
        peak = max(peak, float(np.max(np.abs(a.command))))
        states.add(a.state.value)
    assert worst <= 1e-9, worst
    assert peak > 0.05  # the arm was commanded to move: not a comparison of zeros
    assert {"TRACKING", "STALE_INPUT"} <= states, states
    assert loop.target.extrapolations == nodes.target.extrapolations >= 1  # the short dropout was predicted


def test_a_target_gone_stale_stops_the_target_for_the_ds_and_the_ik_alike(default_ds):
    loop = GraspLoop(*_parts(default_ds))
    p, q_WO = _bottle_for(np.zeros(3))
    for i in range(50):  # a bottle moving at 10 cm/s, then silent
        now = T0 + i * 0.01
        assert loop.on_vicon(now, "map", now, p + np.array([0.001 * i, 0.0, 0.0]), q_WO).accepted
        loop.tick(now)
    assert loop.ik.grasp_gate(now)["target_speed_m_s_rad_s"][0] > 0.05
    went_stale = False
    for k in range(1, 500):
        out = loop.tick(now + k * DT)
        went_stale = went_stale or out.target.went_stale
    assert went_stale
    assert loop.ik.grasp_gate(now + 1.0)["target_speed_m_s_rad_s"] == (0.0, 0.0)
    assert not loop.ds._target_twist[0].any()


def test_a_bridged_dropout_hands_the_predicted_target_to_the_ds_and_the_ik(default_ds):
    loop = GraspLoop(*_parts(default_ds))
    p, q_WO = _bottle_for(np.zeros(3))
    v = np.array([0.0, 0.1, 0.0])  # carried at 10 cm/s: a plausible twist to extrapolate
    for i in range(60):
        now = T0 + i * 0.01
        assert loop.on_vicon(now, "map", now, p + v * (i * 0.01), q_WO).accepted
        loop.tick(now)
    p_last = loop.ds.target[0].copy()
    for k in range(1, 60):  # 0.12 s of silence: within extrapolate_s
        out = loop.tick(now + k * DT)
    assert out.target.prediction is not None
    assert loop.ik.input_ages_s(now + 59 * DT)["target"] == pytest.approx(0.0)  # the IK got each prediction
    travelled = loop.ds.target[0] - p_last
    assert travelled[1] == pytest.approx(v[1] * 59 * DT, rel=0.2)  # the DS's attractor moved on with the bottle


def test_from_the_wrist_singularity_the_loop_leaves_it_and_keeps_every_housing_above_the_table(default_ds):
    """The fault suite's singular_start_wrist start (wrist 2 at 0, the wrist branch below the shipped home's):
    the arm leaves the singularity, no housing goes below the link clearance, no joint beyond its speed
    limit (the grasp itself is not reached from this branch: make faults reports it)."""
    loop = GraspLoop(*_parts(default_ds))
    clearance = loop.ik.clearance
    assert clearance is not None  # link clearance is on by default
    q = np.array([0.0, -1.55, 1.64, -1.67, 0.0, 0.0])
    p_WO, q_WO = np.array([0.5, 0.0, 0.1]), np.array([1.0, 0.0, 0.0, 0.0])
    sigma0 = np.linalg.svd(loop.ik.kinematics.jacobian(q), compute_uv=False)[-1]
    lowest, peak = np.inf, 0.0
    for i in range(round(6.0 / DT)):
        now = T0 + i * DT
        loop.on_joint_state(now, list(UR_JOINT_NAMES), q.tolist(), now)
        if i % VICON_EVERY == 0:
            loop.on_vicon(now, "map", now, p_WO, q_WO)
        out = loop.tick(now)
        q = q + out.command * DT
        lowest = min(lowest, clearance.lowest(q)[0])
        peak = max(peak, float(np.abs(out.command).max()))
    sigma = np.linalg.svd(loop.ik.kinematics.jacobian(q), compute_uv=False)[-1]
    assert sigma0 < 1e-9 < 0.05 < sigma  # it left the singularity
    assert lowest >= clearance.clearance_m - 1e-3, lowest  # every housing above the table by the clearance
    assert peak <= loop.ik.controller.config.joint_speed_limit_rad_s + 1e-9


def test_target_update_is_a_zero_twist_when_stale_the_prediction_while_bridging_else_nothing():
    assert target_update(TargetStep(State.TRACKING, False)) is None
    stale = target_update(TargetStep(State.STALE_INPUT, True))
    assert stale.pose is None and not stale.twist[0].any() and not stale.twist[1].any()
    pred = Prediction(np.ones(3), np.array([1.0, 0, 0, 0]), np.array([0.1, 0, 0]), np.zeros(3), 0.05)
    upd = target_update(TargetStep(State.TRACKING, False, pred))
    assert upd.pose[0] is pred.p_grasp_base and upd.twist[0] is pred.v_grasp_base


@pytest.mark.parametrize(("ik_state", "ds_state", "expected"), [
    (State.TRACKING, State.STALE_INPUT, State.STALE_INPUT),  # the IK moves on a zero twist: say why
    (State.CONVERGED, State.FAULT, State.FAULT),
    (State.TRACKING, State.CONVERGED, State.TRACKING),  # both move: the IK's
    (State.GRASPING, State.STALE_INPUT, State.GRASPING),  # the IK holds still for its own reason
    (State.HOLD, State.TRACKING, State.HOLD),
])
def test_the_loop_reports_the_ik_state_unless_the_ik_moves_while_the_ds_holds_still(ik_state, ds_state, expected):
    state, reason = merge_status(IkOutput(np.zeros(6), ik_state, "ik"), DsOutput(np.zeros(6), ds_state, "ds"))
    assert state is expected
    assert reason == ("ds" if expected is ds_state and expected is not ik_state else "ik")


def test_a_source_fault_reaches_all_three_parts_and_a_clean_check_clears_it(default_ds):
    loop = GraspLoop(*_parts(default_ds))
    loop.on_source_fault("two publishers on vicon")
    assert loop.target.source_fault == loop.ds.source_fault == loop.ik.source_fault == "two publishers on vicon"
    assert loop.tick(T0).state is State.FAULT
    loop.on_source_fault("")
    assert not (loop.target.source_fault or loop.ds.source_fault or loop.ik.source_fault)


def test_the_ds_and_the_ik_must_share_one_base_frame(default_ds):
    target, _, ik = _parts(default_ds)
    ds = DsController(default_ds, DsConfig(base_frame="world"))
    with pytest.raises(ValueError, match="one base frame"):
        GraspLoop(target, ds, ik)


#: the runners of the composed loop: they drive GraspLoop and call none of its parts' cycle methods
RUNNERS = ("coupled_ds_ros/ros/grasp_controller.py", "coupled_ds_ros/sim/mujoco/trial.py",
           "benchmarks/tick_cost.py")
PART_METHODS = {"on_pose", "step", "measure", "on_target", "on_target_twist", "on_ee_pose", "on_measured_ee_pose",
                "on_twist", "on_joint_state"}
PARTS = {"target", "ds", "ik", "supervisor"}


def _receiver(node: ast.expr) -> str:
    return node.attr if isinstance(node, ast.Attribute) else node.id if isinstance(node, ast.Name) else ""


@pytest.mark.parametrize("path", RUNNERS)
def test_every_runner_of_the_composed_loop_drives_the_loop_object_and_wires_nothing_of_its_own(path):
    tree = ast.parse((REPO / path).read_text(encoding="utf-8"))
    wired = sorted({f"{_receiver(n.func.value)}.{n.func.attr}" for n in ast.walk(tree)
                    if isinstance(n, ast.Call) and isinstance(n.func, ast.Attribute) and n.func.attr in PART_METHODS
                    and _receiver(n.func.value) in PARTS})
    assert not wired, f"{path} calls {wired} of the loop's parts itself: call GraspLoop instead"
    source = (REPO / path).read_text(encoding="utf-8")
    assert "GraspLoop" in source or ".loop.tick(" in source or "GraspController" in source


def test_each_accepted_vicon_sample_reaches_the_ds_and_the_ik_as_the_target_and_its_twist(default_ds):
    loop = GraspLoop(*_parts(default_ds))
    p, q_WO = _bottle_for(np.zeros(3))
    v = np.array([0.0, 0.1, 0.0])
    for i in range(30):
        now = T0 + i * 0.01
        result = loop.on_vicon(now, "map", now, p + v * (i * 0.01), q_WO)
    np.testing.assert_array_equal(loop.ds.target[0], result.p_grasp_base)
    np.testing.assert_array_equal(loop.ds.target[1], result.q_grasp_base)
    assert loop.ds.input_ages_s(now) == pytest.approx({"target": 0.0, "target_twist": 0.0, "ee_pose": np.inf})
    np.testing.assert_array_equal(loop.ds._target_twist[0], result.v_grasp_base)
    assert loop.ik.input_ages_s(now)["target"] == 0.0
    gate = loop.ik.grasp_gate(now)
    assert gate["target_age_s"] == 0.0 and gate["target_at_rest"] is False  # moving at 10 cm/s, fresh
    assert gate["target_speed_m_s_rad_s"] == pytest.approx((float(np.linalg.norm(result.v_grasp_base)),
                                                           float(np.linalg.norm(result.omega_grasp_base))))
    assert loop.ik.rejected["target"] == 0 and loop.ds.rejected["target"] == 0


def test_a_vicon_sample_in_another_frame_reaches_neither_the_ds_nor_the_ik(default_ds):
    loop = GraspLoop(*_parts(default_ds))
    p, q_WO = _bottle_for(np.zeros(3))
    result = loop.on_vicon(T0, "world", T0, p, q_WO)
    assert not result.accepted and result.reason.value == "wrong_frame"
    assert loop.ds.target is None and loop.ik.input_ages_s(T0)["target"] == np.inf


def test_the_composed_loop_closes_the_gripper_at_a_still_bottle_within_reach(default_ds):
    target, ds, ik = _parts(default_ds)
    loop = GraspLoop(target, ds, ik)
    p, q_WO = _bottle_for(np.zeros(3))  # the grasp position at the start TCP (the symmetric grasp may turn it)
    q = np.array(DEFAULT_INITIAL_POSITIONS_RAD)
    closed_at = None
    for i in range(3000):
        now = T0 + i * DT
        loop.on_joint_state(now, list(UR_JOINT_NAMES), q.tolist(), now)
        if i % VICON_EVERY == 0:
            loop.on_vicon(now, "map", now, p, q_WO)
        loop.tick(now)
        q = q + loop.ik.last_qdot_model * DT
        if loop.ik.gripper_close_requests:
            closed_at = now
            break
    assert closed_at is not None, loop.reason
    assert closed_at - T0 >= ik.config.grasp_dwell_s  # after the dwell at the grasp pose


def test_a_tick_reports_the_command_state_reason_twist_pose_and_each_parts_output(default_ds):
    loop = GraspLoop(*_parts(default_ds))
    p, q_WO = _bottle_for(np.array([0.05, 0.0, 0.0]))
    q = np.array(DEFAULT_INITIAL_POSITIONS_RAD)
    assert loop.ever_moved is False
    out = loop.tick(T0)  # nothing received yet
    assert out.ee_pose is None and loop.ever_moved is False
    for i in range(200):
        now = T0 + i * DT
        loop.on_joint_state(now, list(UR_JOINT_NAMES), q.tolist(), now)
        if i % VICON_EVERY == 0:
            loop.on_vicon(now, "map", now, p, q_WO)
        out = loop.tick(now)
        q = q + loop.ik.last_qdot_model * DT
    assert out.state is State.TRACKING and loop.ever_moved is True
    np.testing.assert_array_equal(out.command, out.ik.command)
    assert (out.state, out.reason) == merge_status(out.ik, out.ds) == (loop.state, loop.reason)
    np.testing.assert_array_equal(out.twist_base, out.ds.twist_base)
    assert out.ds.state is State.TRACKING and np.linalg.norm(out.twist_base[:3]) > 0.0
    np.testing.assert_array_equal(out.ee_pose[0], loop.ik.ee_pose[0])
    loop.on_source_fault("2 publishers on /vicon: /a, /b")
    out = loop.tick(now + DT)
    assert out.state is State.FAULT and out.reason == "2 publishers on /vicon: /a, /b"
    assert loop.ever_moved is True  # it moved once: that stays


def test_a_bridged_dropout_hands_the_predicted_twist_to_the_ik_on_the_loops_clock(default_ds):
    loop = GraspLoop(*_parts(default_ds))
    p, q_WO = _bottle_for(np.zeros(3))
    v = np.array([0.0, 0.1, 0.0])
    for i in range(60):
        now = T0 + i * 0.01
        loop.on_vicon(now, "map", now, p + v * (i * 0.01), q_WO)
        loop.tick(now)
    later = now + 30 * DT
    for k in range(1, 31):
        loop.tick(now + k * DT)
    gate = loop.ik.grasp_gate(later)
    assert gate["target_at_rest"] is False  # the predicted twist is fresh: 10 cm/s is not at rest
    assert gate["target_speed_m_s_rad_s"][0] == pytest.approx(0.1, rel=0.2)


def test_a_new_loop_waits_for_a_target(default_ds):
    loop = GraspLoop(*_parts(default_ds))
    assert (loop.state, loop.reason, loop.ever_moved) == (State.WAITING_FOR_TARGET, "no target received yet", False)


def _loop_with(default_ds: Any, target: TargetMonitor) -> GraspLoop:
    _, ds, ik = _parts(default_ds)
    return GraspLoop(target, ds, ik)


def test_a_grasp_pose_at_the_base_origin_reaches_the_ds_as_the_target(default_ds):
    """The Vicon bridges' occlusion marker (a position exactly at the origin) is a convention of the Vicon frame
    W: the grasp pose the monitor composed from an accepted sample is handed on as it is, wherever it lies."""
    identity = np.array([1.0, 0.0, 0.0, 0.0])
    config = TrackerConfig(T_bW=RigidTransform(np.array([-0.5, 0.0, 0.0]), identity), symmetry_axis_obj=())
    loop = _loop_with(default_ds, TargetMonitor(config, 0.2))
    result = loop.on_vicon(T0, "map", T0, np.array([0.5, 0.0, 0.0]), identity)
    assert result.accepted and not result.p_grasp_base.any()  # 0.5 − 0.5: the base origin exactly
    assert loop.ds.rejected["target"] == 0
    np.testing.assert_array_equal(loop.ds.target[0], np.zeros(3))
    assert loop.ds.input_ages_s(T0)["target"] == 0.0


@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")
def test_a_target_whose_squares_overflow_reaches_neither_the_ds_target_nor_its_twist(default_ds):
    """With the outlier gate and the extrapolation bounds off, a sample 1e160 m away is accepted by the monitor
    (every component finite); the DS's one finiteness check of checked inputs, on the dot products, refuses its
    pose and twist as it arrives and again when the monitor predicts from it."""
    identity = np.array([1.0, 0.0, 0.0, 0.0])
    config = TrackerConfig(max_linear_speed_m_s=np.inf, max_angular_speed_rad_s=np.inf, symmetry_axis_obj=())
    unbounded = Extrapolation(horizon_s=0.3, max_speed_m_s=np.inf, max_angular_speed_rad_s=np.inf)
    loop = _loop_with(default_ds, TargetMonitor(config, 0.2, unbounded))
    for i, x in enumerate((0.5, 0.5, 1e160)):
        now = T0 + 0.01 * i
        assert loop.on_vicon(now, "map", now, np.array([x, 0.0, 0.0]), identity).accepted
    assert (loop.ds.rejected["target"], loop.ds.rejected["target_twist"]) == (1, 1)
    np.testing.assert_array_equal(loop.ds.target[0], [0.5, 0.0, 0.0])  # the last target it could use
    out = loop.tick(now + 0.1)  # beyond after_s: the monitor predicts from the far sample
    assert out.target.prediction is not None
    assert (loop.ds.rejected["target"], loop.ds.rejected["target_twist"]) == (2, 2)
