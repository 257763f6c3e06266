"""The physics world on Menagerie's UR5e + 2F-85: kinematics equal to Pinocchio's, the UR-like servo, the 2F-85's
registers, the bottle's own size and friction, the person felt by the robot, self-contacts, pushes, the Vicon view."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("mujoco")

from coupled_ds_ros.core import quaternion as quat
from coupled_ds_ros.core.kinematics import ArmKinematics
from coupled_ds_ros.sim.fake_urcap import OBJ_AT_POSITION, OBJ_STOPPED_CLOSING
from coupled_ds_ros.sim.mujoco.objects import BottleSpec
from coupled_ds_ros.sim.mujoco.scene import SceneConfig
from coupled_ds_ros.sim.mujoco.trial import GRASP_OFFSET, Q0_RAD
from coupled_ds_ros.sim.mujoco.world import PhysicsWorld, Push

# Arm pose with the TCP at the default side grasp of a bottle standing at (0.7, 0, 0.1) (wrist 1 above wrist 2).
Q_GRASP = np.array([-0.3005, -1.037, 2.0307, -0.9937, 1.2703, -1.5708])


@pytest.fixture(scope="module")
def kin() -> ArmKinematics:
    return ArmKinematics.from_default()


def test_mujoco_tcp_equals_pinocchio_fk_tool0_plus_015(kin: ArmKinematics) -> None:
    world = PhysicsWorld()
    rng = np.random.default_rng(3)
    for q in [np.array(Q0_RAD), *rng.uniform(-3.0, 3.0, (6, 6))]:
        world.data.qpos[world._qadr] = q
        import mujoco

        mujoco.mj_kinematics(world.model, world.data)
        p, r = world.tcp_pose()
        p_ref, r_ref = kin.fk(q)
        assert np.allclose(p, p_ref, atol=1e-9)
        assert quat.distance(r, r_ref) < 1e-6  # arccos near 1: ~1e-8 of rounding


def test_velocity_command_persists_until_the_next_one() -> None:
    world = PhysicsWorld(q0_rad=np.array(Q0_RAD))
    world.command_velocity(np.array([0.3, 0.0, 0.0, 0.0, 0.0, 0.0]))
    for _ in range(250):  # 0.5 s with no new command
        world.step(0.002)
    assert world.q_rad[0] - Q0_RAD[0] == pytest.approx(0.15, abs=0.005)
    assert world.qdot_rad_s[0] == pytest.approx(0.3, abs=0.01)


def test_position_streaming_moves_the_setpoint_and_holds() -> None:
    world = PhysicsWorld(q0_rad=np.array(Q0_RAD))
    goal = np.array(Q0_RAD) + np.array([0.05, -0.03, 0.02, 0.0, 0.04, 0.0])
    world.command_position(goal)
    for _ in range(500):
        world.step(0.002)
    assert np.allclose(world.q_rad, goal, atol=3e-3)
    assert np.max(np.abs(world.qdot_rad_s)) < 0.01


def test_gripper_limits_are_the_2f85_datasheet_figures() -> None:
    world = PhysicsWorld()
    with pytest.raises(ValueError, match="speed"):
        world.close_gripper(speed_m_s=0.2)
    with pytest.raises(ValueError, match="force"):
        world.close_gripper(force_n=300.0)
    assert world.gripper_status().gap_m == pytest.approx(0.085, abs=1e-3)  # open: the 85 mm stroke


def test_fingers_close_on_a_bottle_and_report_it_and_close_fully_on_nothing() -> None:
    p, q = PhysicsWorld(q0_rad=Q_GRASP).tcp_pose()
    p_g, q_g = GRASP_OFFSET.p, GRASP_OFFSET.q  # TCP at the grasp: the bottle frame is there too (offset 0)
    assert np.allclose(p, [0.7, 0.0, 0.1], atol=6e-3) and quat.distance(q, q_g) < 1e-3 and not np.any(p_g)
    world = PhysicsWorld(q0_rad=Q_GRASP, bottle_pose=(p, quat.IDENTITY))
    world.close_gripper(0.1, 60.0)
    for _ in range(400):
        world.step(0.002)
    g = world.gripper_status()
    assert g.object_detected and not g.moving and world.gripper.obj == OBJ_STOPPED_CLOSING
    assert g.gap_m == pytest.approx(0.065, abs=0.002)  # the bottle's diameter, minus the pads' give
    c = world.contacts()
    assert c.left_pad_n == pytest.approx(60.0, rel=0.15) and c.right_pad_n == pytest.approx(60.0, rel=0.15)
    assert c.other_robot_n == 0.0  # only the pads touch it

    empty = PhysicsWorld(q0_rad=Q_GRASP, bottle_pose=(np.array([0.2, 0.5, 0.1]), quat.IDENTITY))
    empty.close_gripper(0.15, 60.0)
    for _ in range(600):  # 85 mm at 150 mm/s, the servo's lag, 20 ms standing still
        empty.step(0.002)
    g = empty.gripper_status()
    assert not g.object_detected and g.gap_m < 0.003 and empty.gripper.obj == OBJ_AT_POSITION
    assert empty.self_contacts() == []  # the pads meeting is inside the gripper, not a collision


def test_the_bottles_own_friction_and_size_are_simulated() -> None:
    bottle = BottleSpec(diameter_m=0.05, height_m=0.15, mass_kg=0.9, friction=0.35, com_height_fraction=0.3)
    world = PhysicsWorld(SceneConfig(bottle=bottle), bottle_pose=(np.array([0.7, 0.0, 0.075]), quat.IDENTITY))
    g = world.model.geom("bottle")
    assert g.size[0] == pytest.approx(0.025) and g.size[1] == pytest.approx(0.075)
    assert world.model.body("bottle").mass[0] == pytest.approx(0.9)
    assert world.model.body_ipos[world.model.body("bottle").id][2] == pytest.approx(-0.2 * 0.15)
    for _ in range(200):
        world.step(0.002)
    # Standing on the table: its weight on the table, and a sideways force just under μ m g does not slide it, one
    # just over does (the bottle's friction is the contact's: it has priority over the table's 0.5).
    assert world.contacts().table_n == pytest.approx(0.9 * 9.81, rel=0.05)
    mu_mg = 0.35 * 0.9 * 9.81
    for scale, moves in ((0.8, False), (1.5, True)):
        w = PhysicsWorld(SceneConfig(bottle=bottle), bottle_pose=(np.array([0.7, 0.0, 0.075]), quat.IDENTITY))
        for _ in range(100):
            w.step(0.002)
        x0 = w.bottle_pose()[0][0]
        # at the bottom's height (no tipping torque about the base edge)
        w.push(Push(w.time_s, 0.3, "bottle", (scale * mu_mg, 0.0, 0.0), point_offset_m=(0.0, 0.0, -0.045 + 0.005)))
        for _ in range(200):
            w.step(0.002)
        assert (w.bottle_pose()[0][0] - x0 > 0.005) == moves, (scale, w.bottle_pose()[0][0] - x0)


def test_a_push_is_a_force_that_deflects_the_arm_and_the_servo_recovers() -> None:
    world = PhysicsWorld(q0_rad=np.array(Q0_RAD))
    for _ in range(50):
        world.step(0.002)
    p0, _ = world.tcp_pose()
    world.push(Push(world.time_s, 0.3, "wrist_3_link", (0.0, 80.0, 0.0)))
    peak = 0.0
    for _ in range(150):
        world.step(0.002)
        peak = max(peak, float(np.linalg.norm(world.tcp_pose()[0] - p0)))
    for _ in range(500):
        world.step(0.002)
    assert 0.005 < peak < 0.2  # moved by millimetres to centimetres, not teleported
    assert np.linalg.norm(world.tcp_pose()[0] - p0) < 1e-3
    assert len(world.pushes_applied) == 1
    with pytest.raises(ValueError, match="push target"):
        world.push(Push(0.0, 0.1, "table", (1.0, 0.0, 0.0)))


def test_hand_carries_the_bottle_until_it_lets_go() -> None:
    world = PhysicsWorld(bottle_pose=(np.array([0.7, 0.0, 0.25]), quat.IDENTITY), hand_holding=True)
    world.set_hand_pose(np.array([0.7, 0.0, 0.25]), quat.IDENTITY)
    for k in range(200):
        world.set_hand_pose(np.array([0.7, 0.001 * k, 0.25]), quat.IDENTITY)
        world.step(0.002)
    assert world.bottle_pose()[0][1] == pytest.approx(0.2, abs=0.01)  # follows the hand moving at 0.5 m/s
    assert world.person_contact_n() == 0.0  # the hand holds the bottle without a contact force on it
    world.release_bottle()
    for _ in range(400):
        world.step(0.002)
    assert world.bottle_pose()[0][2] < 0.12  # fell to the table (O at 0.1 when standing, lower if lying)


def test_the_robot_feels_the_persons_hand_and_the_world_reports_the_force() -> None:
    world = PhysicsWorld(q0_rad=Q_GRASP, bottle_pose=(np.array([0.2, 0.5, 0.1]), quat.IDENTITY))
    pad = world.data.geom_xpos[world.model.geom("2f85/left_pad1").id].copy()
    palm_in_hand = world.model.geom_pos[world.model.geom("hand_palm").id]
    world.set_hand_pose(pad - palm_in_hand + np.array([0.0, 0.0, 0.0]), quat.IDENTITY)  # the palm on the pad
    world.step(0.002)
    assert world.person_contact_n() > 1.0
    assert world.contacts().robot_n == 0.0 and world.self_contacts() == []


def test_a_folded_elbow_is_a_self_contact_naming_the_two_links() -> None:
    folded = np.array([Q0_RAD[0], Q0_RAD[1], 3.05, *Q0_RAD[3:]])
    world = PhysicsWorld(q0_rad=folded)
    world.step(0.002)
    names = {frozenset(c[:2]) for c in world.self_contacts()}
    assert frozenset(("forearm_link_collision1", "upper_arm_link_collision0")) in names
    assert PhysicsWorld(q0_rad=np.array(Q0_RAD)).self_contacts() == []


def test_a_marker_under_a_finger_pad_is_hidden_from_the_vicon() -> None:
    world = PhysicsWorld(q0_rad=Q_GRASP)
    assert world.visible_markers() == 4
    pad = world.model.geom("2f85/left_pad1").id
    assert world._under_pad(world.data.geom_xpos[pad].copy(), 0.007)
    assert not world._under_pad(world.data.geom_xpos[pad] + np.array([0.0, 0.0, 0.05]), 0.007)
