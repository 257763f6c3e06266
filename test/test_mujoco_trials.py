"""Physics trials in lock-step: a carried bottle grasped and lifted, a grasp under a push, a knocked bottle."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

pytest.importorskip("mujoco")

from coupled_ds_ros.sim.mujoco.carry import CarryPath, static_carry
from coupled_ds_ros.sim.mujoco.objects import BottleSpec
from coupled_ds_ros.sim.mujoco.outcome import Failure
from coupled_ds_ros.sim.mujoco.scene import SceneConfig
from coupled_ds_ros.sim.mujoco.trial import Q0_RAD, GripperRegisters, LockstepRun, TrialSpec, run_trial
from coupled_ds_ros.sim.mujoco.world import Push

# A person brings the bottle from the right, slowly, and puts it down at (0.7, 0, 0.1) after 4 s.
CARRY = CarryPath(
    times_s=(0.0, 1.6, 2.8, 4.0),
    positions_m=((0.72, -0.12, 0.24), (0.7, -0.04, 0.2), (0.7, 0.0, 0.16), (0.7, 0.0, 0.101)),
    rpy_rad=((0.05, -0.05, 0.2), (0.0, 0.03, 0.1), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
)


def test_carried_bottle_is_grasped_lifted_and_held() -> None:
    r = run_trial(TrialSpec(seed=1, carry=CARRY, push=None, budget_after_release_s=6.0))
    assert r.success, r.outcome
    assert r.outcome["rise_m"] >= 0.08 and r.outcome["max_slip_m"] < 0.01
    assert r.outcome["max_touch_before_close_n"] <= 2.0
    assert r.close_error_m is not None and r.close_error_m < 0.01


def test_grasp_succeeds_after_a_push_on_the_forearm() -> None:
    push = Push(t_s=1.5, duration_s=0.3, link="forearm_link", force_n=(0.0, 60.0, 20.0))
    carry = static_carry(np.array([0.7, 0.0, 0.1]))
    r = run_trial(TrialSpec(seed=2, carry=carry, push=push, budget_after_release_s=8.0), trace_every_s=0.02)
    assert r.success, r.outcome
    assert r.spec["push"]["magnitude_n"] == pytest.approx(63.2, abs=0.1)
    # The push was a force: the same trial without it follows another path while it acts.
    calm = run_trial(TrialSpec(seed=2, carry=carry, push=None, budget_after_release_s=0.0), trace_every_s=0.02)
    off = [np.linalg.norm(np.subtract(a["tcp"], b["tcp"])) for a, b in zip(r.trace, calm.trace, strict=False)
           if 1.5 < a["t"] <= 2.0]
    assert max(off) > 0.002  # m: the servo gives way by millimetres to a 63 N push on the forearm


def test_a_wrong_object_model_drives_a_finger_into_the_bottle_and_the_outcome_says_so() -> None:
    # The Vicon object model's origin is 3 cm off the bottle axis along the finger axis: the grasp pose is
    # wrong by 3 cm and the left finger comes down on the bottle.
    spec = TrialSpec(seed=3, carry=static_carry(np.array([0.7, 0.0, 0.1])), push=None,
                     vicon_origin_error_m=(0.0, -0.03, 0.0), budget_after_release_s=6.0)
    r = run_trial(spec)
    assert not r.success
    assert r.failure in (Failure.PUSHED_AWAY, Failure.KNOCKED_OVER)
    assert r.outcome["max_touch_before_close_n"] > 2.0 or r.outcome["max_tilt_before_close_deg"] > 5.0
    assert r.outcome["close_time_s"] is None  # it never got to close


def test_a_heavy_slippery_bottle_slips_out_at_for_0_and_the_shipped_grip_force_holds_it() -> None:
    # 1 kg, Ø 50 mm, friction 0.2: FOR 0 (20 N per pad: 8 N of friction for 9.8 N of weight) lets it slide out;
    # ik_node's default FOR (62 N per pad: 25 N) holds it. The criterion can fail. (At friction 0.3, the low end of
    # the randomised bottles, FOR 0 gives 12 N and holds 1 kg.)
    bottle = BottleSpec(diameter_m=0.05, height_m=0.15, mass_kg=1.0, friction=0.2)
    carry = static_carry(np.array([0.7, 0.0, bottle.rest_z_m]))
    shipped = GripperRegisters.from_defaults()
    weak = dataclasses.replace(shipped, force=0)
    results = {}
    for name, registers in (("for_0", weak), ("shipped", shipped)):
        spec = TrialSpec(seed=4, carry=carry, push=None, budget_after_release_s=8.0, gripper_registers=registers)
        results[name] = LockstepRun(spec, scene=SceneConfig(bottle=bottle)).run()
    assert results["for_0"].failure == Failure.SLIPPED, results["for_0"].outcome
    assert results["for_0"].outcome["close_time_s"] is not None  # it did close on the bottle
    assert results["shipped"].success, results["shipped"].outcome
    assert results["shipped"].outcome["max_slip_m"] < 0.003


def test_a_hand_held_between_the_bottle_and_the_robot_is_pressed_on_and_the_trial_fails_touched_person() -> None:
    # A hand-over with the bottle turned by 180°: the person's hand and forearm are on the robot's side of it,
    # in the path of the approach. The robot does not see them; it presses on them, and the criterion says so.
    carry = CarryPath(times_s=(0.0, 2.5), positions_m=((0.72, -0.12, 0.25), (0.7, 0.0, 0.2)),
                      rpy_rad=((0.05, 0.0, math.pi), (0.0, 0.0, math.pi)), hold_until_grasp=True, floor_z_m=0.12)
    r = run_trial(TrialSpec(seed=5, carry=carry, push=None, handover_reaction_s=0.5, budget_after_release_s=8.0))
    assert r.failure == Failure.TOUCHED_PERSON, r.outcome
    assert r.outcome["max_person_contact_n"] > 10.0


def test_an_arm_folded_into_itself_fails_self_collision_naming_the_links() -> None:
    folded = (*Q0_RAD[:2], 3.05, *Q0_RAD[3:])  # the elbow folded: the wrist lies in the upper arm
    r = run_trial(TrialSpec(seed=6, carry=static_carry(np.array([0.7, 0.0, 0.1])), push=None, q0_rad=folded,
                            budget_after_release_s=1.0))
    assert r.failure == Failure.SELF_COLLISION, r.outcome
    assert "upper_arm_link" in r.outcome["detail"] and "wrist_2_link" in r.outcome["detail"]
    assert r.outcome["failure_time_s"] < 0.01  # at the first tick
