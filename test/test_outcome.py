"""OutcomeMonitor's unsafe class says which limit was exceeded (a typed flag, not the detail text)."""

from types import SimpleNamespace

import numpy as np
import pytest

pytest.importorskip("mujoco")

from coupled_ds_ros.sim.mujoco.outcome import Failure, OutcomeMonitor, OutcomePhase
from coupled_ds_ros.sim.mujoco.world import Contacts


def _world(speed_rad_s: float, torque_ratio: float):
    limit = np.full(6, 150.0)
    pose = (np.array([0.7, 0.0, 0.1]), np.array([1.0, 0.0, 0.0, 0.0]))
    return SimpleNamespace(time_s=1.0, qdot_rad_s=np.full(6, speed_rad_s), effort_limit_nm=limit,
                           torque_demand_nm=lambda: limit * torque_ratio, hand_holding=False,
                           tcp_pose=lambda: pose, bottle_pose=lambda: pose, bottle_tilt_rad=lambda: 0.0,
                           contacts=lambda: Contacts(0.0, 0.0, 0.0, 0.0), person_contact_n=lambda: 0.0,
                           self_contacts=lambda: [])


@pytest.mark.parametrize("speed, torque, speed_flag", [(4.0, 0.5, True), (1.0, 1.5, False), (4.0, 1.5, True)])
def test_an_unsafe_outcome_flags_a_joint_speed_above_the_limit_but_not_a_torque_demand(speed, torque, speed_flag):
    m = OutcomeMonitor()
    m.update(_world(speed, torque), OutcomePhase.APPROACH)
    assert m.failure is Failure.UNSAFE and m.unsafe_joint_speed is speed_flag
    m.update(_world(4.0, 0.5), OutcomePhase.APPROACH)  # decided: a later speed does not change the class
    assert m.unsafe_joint_speed is speed_flag


def test_the_outcome_phase_values_are_the_strings_traces_write():
    assert OutcomePhase.HOLDING == "holding" and OutcomePhase("retry") is OutcomePhase.RETRY
