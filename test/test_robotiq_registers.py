"""The 2F-85 registers on the Menagerie 2F-85 (coupled_ds_ros/sim/mujoco/robotiq_registers.py): POS → the gap of
the stroke, SPE → the closing speed, FOR → the pad force on a fixed box, OBJ from where and why the fingers stopped."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("mujoco")

import mujoco

from coupled_ds_ros.core.kinematics import UR5E_HOME_RAD, UR_JOINT_NAMES, ArmKinematics
from coupled_ds_ros.sim.fake_urcap import OBJ_AT_POSITION, OBJ_MOVING, OBJ_STOPPED_CLOSING, OBJ_STOPPED_OPENING
from coupled_ds_ros.sim.mujoco import menagerie as mg
from coupled_ds_ros.sim.mujoco.robotiq_registers import Request, Robotiq2f85Registers, grip_force_n

#: The pad boxes' centre lies 10.8 mm nearer the flange than the closed pad centre, along tool z.
BOX_BELOW_TCP_M = 0.0108


def _world(boxes: tuple[tuple[float, float, float], ...] = ()):
    """Arm at home; ``boxes`` (half width across the fingers, offset across the fingers, m) fixed in the world at
    the TCP, each 40 mm tall and as deep as wide. Returns ``(model, data, drive)``."""
    spec = mg.build_spec()
    p, q = ArmKinematics.from_default(tcp_offset_xyz_m=mg.PAD_CENTRE_IN_TOOL0_M).fk(np.array(UR5E_HOME_RAD))
    for k, (half, across, _depth) in enumerate(boxes):
        body = spec.worldbody.add_body(name=f"object{k}", pos=p, quat=q)
        body.add_geom(name=f"object{k}", type=mujoco.mjtGeom.mjGEOM_BOX, size=[half, half, 0.02],
                      pos=[0.0, across, -BOX_BELOW_TCP_M])  # the fingers close along tool0's y
    model = spec.compile()
    data = mujoco.MjData(model)
    servo = [model.actuator(f"{n}_servo").id for n in UR_JOINT_NAMES]
    data.qpos[:6] = UR5E_HOME_RAD
    data.act[model.actuator_actadr[servo]] = UR5E_HOME_RAD
    mujoco.mj_forward(model, data)
    return model, data, Robotiq2f85Registers(model, data)


def _run(model, data, drive, seconds: float) -> list[tuple[float, int, float]]:
    """Step; per step ``(t s, OBJ, gap between the pad faces m)``."""
    log = []
    for _ in range(round(seconds / model.opt.timestep)):
        obj = drive.step(data, model.opt.timestep)
        mujoco.mj_step(model, data)
        faces = mg.pad_face_centres_world_m(model, data)
        log.append((float(data.time), obj, float(np.linalg.norm(faces[0] - faces[1]))))
    return log


def _pad_forces_n(model, data) -> np.ndarray:
    force = np.zeros(2)
    wrench = np.zeros(6)
    for i in range(data.ncon):
        c = data.contact[i]
        names = [model.body(model.geom_bodyid[g]).name for g in (c.geom1, c.geom2)]
        for side, pad in enumerate((f"{mg.GRIPPER_PREFIX}left_pad", f"{mg.GRIPPER_PREFIX}right_pad")):
            if pad in names and any(n.startswith("object") for n in names):
                mujoco.mj_contactForce(model, data, i, wrench)
                force[side] += wrench[0]
    return force


@pytest.mark.parametrize(("spe", "mm_s"), [(255, 150.0), (128, 85.2), (0, 20.0)])
def test_spe_sets_the_closing_speed(spe, mm_s) -> None:
    model, data, drive = _world()
    drive.command(Request(pos=255, spe=spe, force=128), data)
    log = _run(model, data, drive, 85.0 / mm_s + 0.3)
    t = np.array([r[0] for r in log])
    gap = np.array([r[2] for r in log])
    i, j = np.argmax(gap < 0.070), np.argmax(gap < 0.020)
    assert (gap[i] - gap[j]) / (t[j] - t[i]) * 1e3 == pytest.approx(mm_s, rel=0.05)


def test_closed_on_nothing_the_fingers_meet_and_report_at_position() -> None:
    model, data, drive = _world()
    drive.command(Request(pos=255, spe=255, force=128), data)
    log = _run(model, data, drive, 1.2)
    assert log[-1][2] < 1.5e-3
    assert {r[1] for r in log} == {OBJ_MOVING, OBJ_AT_POSITION}
    assert log[-1][1] == OBJ_AT_POSITION
    # not before the fingers have got there
    first = next(r for r in log if r[1] == OBJ_AT_POSITION)
    assert first[0] > 0.57 and first[2] < 1.5e-3


@pytest.mark.parametrize("pos", [0, 50, 128, 200])
def test_pos_is_a_gap_on_the_85_mm_stroke(pos) -> None:
    model, data, drive = _world()
    if pos == 0:
        drive.command(Request(pos=255, spe=255, force=0), data)
        _run(model, data, drive, 1.0)
    drive.command(Request(pos=pos, spe=255, force=0), data)
    log = _run(model, data, drive, 1.5)  # the servo trails its set-point by kv/kp = 0.1 s
    assert log[-1][2] == pytest.approx(0.085 * (1.0 - pos / 255.0), abs=2.1e-3)
    assert log[-1][1] == OBJ_AT_POSITION
    assert drive.position_counts(data) == pytest.approx(pos, abs=1.0)


@pytest.mark.parametrize("width_m", [0.065, 0.03])
@pytest.mark.parametrize("force", [0, 128, 255])
def test_closing_on_a_box_stops_on_it_with_the_for_grip_force(width_m, force) -> None:
    model, data, drive = _world(((width_m / 2, 0.0, width_m / 2),))
    drive.command(Request(pos=255, spe=255, force=force), data)
    log = _run(model, data, drive, 1.0)
    assert log[-1][1] == OBJ_STOPPED_CLOSING
    assert log[-1][2] == pytest.approx(width_m, abs=1e-3)
    stopped = next(r for r in log if r[1] != OBJ_MOVING)
    assert stopped[1] == OBJ_STOPPED_CLOSING
    assert stopped[0] < (0.085 - width_m) / 0.150 + 0.25  # at 150 mm/s, + the servo's lag and the settle time
    assert _pad_forces_n(model, data) == pytest.approx([grip_force_n(force)] * 2, rel=0.13)


def test_an_object_that_slips_out_is_no_longer_reported() -> None:
    model, data, drive = _world(((0.0325, 0.0, 0.0325),))
    drive.command(Request(pos=255, spe=255, force=128), data)
    assert _run(model, data, drive, 1.0)[-1][1] == OBJ_STOPPED_CLOSING
    box = model.geom("object0").id
    model.geom_contype[box] = model.geom_conaffinity[box] = 0  # gone from between the pads
    log = _run(model, data, drive, 1.0)
    assert OBJ_MOVING in [r[1] for r in log[:10]]  # within 10 ms (the contacts of the step before)
    assert log[-1][1] == OBJ_AT_POSITION and log[-1][2] < 1.5e-3


def test_opening_against_an_obstacle_stops_on_it() -> None:
    model, data, drive = _world()
    drive.command(Request(pos=255, spe=255, force=0), data)
    _run(model, data, drive, 1.0)
    left, right = mg.pad_face_centres_world_m(model, data)
    across = (left - right) / np.linalg.norm(left - right)
    # the closed gripper again, with a 10 mm cube 35 mm either side of the pads, across the fingers
    spec = mg.build_spec()
    for k, sign in enumerate((1.0, -1.0)):
        body = spec.worldbody.add_body(name=f"object{k}", pos=(left + right) / 2 + sign * 0.035 * across)
        body.add_geom(name=f"object{k}", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.005, 0.005, 0.005])
    blocked = spec.compile()
    state = mujoco.MjData(blocked)
    state.qpos[:], state.qvel[:], state.act[:] = data.qpos, data.qvel, data.act
    mujoco.mj_forward(blocked, state)
    assert not any(blocked.geom(g).name.startswith("object") for c in state.contact[: state.ncon]
                   for g in (c.geom1, c.geom2))
    drive = Robotiq2f85Registers(blocked, state)
    drive.command(Request(pos=0, spe=255, force=0), state)
    log = _run(blocked, state, drive, 1.0)
    assert log[-1][1] == OBJ_STOPPED_OPENING
    assert 0.02 < log[-1][2] < 0.06  # stopped on the cubes, short of the 85 mm open gap


def test_gto_0_holds_the_fingers_and_reads_moving() -> None:
    model, data, drive = _world()
    drive.command(Request(pos=255, spe=0, force=0), data)
    _run(model, data, drive, 1.0)
    drive.command(Request(pos=255, spe=0, force=0, gto=0), data)
    log = _run(model, data, drive, 0.5)
    assert {r[1] for r in log} == {OBJ_MOVING}
    assert log[-1][2] == pytest.approx(log[0][2], abs=3e-4)


def test_a_new_request_starts_from_where_the_fingers_are() -> None:
    model, data, drive = _world(((0.0325, 0.0, 0.0325),))
    drive.command(Request(pos=255, spe=255, force=128), data)
    _run(model, data, drive, 1.0)
    assert drive.setpoint == 255.0  # the servo pushes on: the grip force is its force limit
    drive.command(Request(pos=0, spe=0, force=128), data)  # open slowly
    assert drive.setpoint == pytest.approx(drive.position_counts(data))
    log = _run(model, data, drive, 0.6)
    # from 255 the set-point would take 3 s at 20 mm/s to come back to the fingers; from them, they open now
    assert {r[1] for r in log} == {OBJ_MOVING}
    assert log[-1][2] > 0.065 + 0.005


@pytest.mark.parametrize("bad", [{"pos": 256}, {"spe": -1}, {"force": 300}, {"gto": 2}])
def test_register_values_out_of_range_are_refused(bad) -> None:
    args = {"pos": 0, "spe": 0, "force": 0, "gto": 1, **bad}
    with pytest.raises(ValueError):
        Request(**args)


def test_for_maps_20_to_235_n() -> None:
    assert grip_force_n(0) == 20.0
    assert grip_force_n(255) == 235.0
    assert grip_force_n(128) == pytest.approx(20.0 + 215.0 * 128 / 255)
