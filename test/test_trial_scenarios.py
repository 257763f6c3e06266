"""The randomised trials' scenarios: varied bottles, put-downs, bumps of the standing bottle, hand-overs.

Units: m, s, N, rad; base frame; quaternions ``[w, x, y, z]``.
"""

from __future__ import annotations

import itertools
import json
import math
from collections import Counter
from dataclasses import dataclass, field

import numpy as np
import pytest

pytest.importorskip("mujoco")

from coupled_ds_ros.core import quaternion as quat
from coupled_ds_ros.sim.mujoco import objects
from coupled_ds_ros.sim.mujoco.carry import MAX_DRIFT_M_S, WITHDRAW_M, CarryPath
from coupled_ds_ros.sim.mujoco.objects import BottleSpec
from coupled_ds_ros.sim.mujoco.trial import (
    G_M_S2,
    PersonHand,
    TrialSpec,
    bottle_bump,
    random_trial,
)

SEEDS = range(300)


@pytest.fixture(scope="module")
def trials() -> list[TrialSpec]:
    return [random_trial(s) for s in SEEDS]


def _lowest_point_z_m(p: np.ndarray, q: np.ndarray, bottle: BottleSpec) -> float:
    """The lowest point of the bottle's bottom rim (m) with O at ``p``, oriented ``q``."""
    axis = quat.rotate(q, np.array([0.0, 0.0, 1.0]))
    sin_tilt = math.sqrt(max(0.0, 1.0 - axis[2] ** 2))
    return float(p[2] - 0.5 * bottle.height_m * axis[2] - bottle.radius_m * sin_tilt)


# ------------------------------------------------------------------------------------ drawing


def test_random_trial_is_the_same_for_the_same_seed_and_differs_between_seeds() -> None:
    a, b = random_trial(17), random_trial(17)
    assert a == b
    assert json.dumps(a.describe(), sort_keys=True) == json.dumps(b.describe(), sort_keys=True)
    assert random_trial(18) != a
    assert random_trial(18).bottle != a.bottle


def test_random_trials_draw_bottles_within_the_ranges_of_objects(trials: list[TrialSpec]) -> None:
    for t in trials:
        b = t.bottle
        assert objects.DIAMETER_RANGE_M[0] <= b.diameter_m <= objects.DIAMETER_RANGE_M[1]
        assert objects.HEIGHT_RANGE_M[0] <= b.height_m <= objects.HEIGHT_RANGE_M[1]
        assert objects.MASS_RANGE_KG[0] <= b.mass_kg <= objects.MASS_RANGE_KG[1]
        assert objects.FRICTION_RANGE[0] <= b.friction <= objects.FRICTION_RANGE[1]
        assert b.com_height_fraction in (0.5, objects.HALF_FULL_COM_FRACTION)
    assert len({t.bottle for t in trials}) == len(trials)


def test_scenario_kinds_occur_in_their_intended_proportions_over_seeds_0_to_299(trials: list[TrialSpec]) -> None:
    kinds = Counter("handover" if t.scenario == "handover" else "bump" if t.bump else "put_down" for t in trials)
    n = len(trials)
    # handover 1/4, put-down with a bump 3/4 × 1/3 = 1/4, plain put-down 1/2 (±~3.5 binomial σ)
    assert 0.25 * n - 26 <= kinds["handover"] <= 0.25 * n + 26, kinds
    assert 0.25 * n - 26 <= kinds["bump"] <= 0.25 * n + 26, kinds
    assert 0.5 * n - 30 <= kinds["put_down"] <= 0.5 * n + 30, kinds
    assert all(t.bump is None for t in trials if t.scenario == "handover")  # nobody bumps a bottle in a hand
    assert all(t.push is not None and 20.0 <= t.push.magnitude_n <= 100.0 for t in trials)  # the arm push stays


def test_put_down_height_follows_the_bottle(trials: list[TrialSpec]) -> None:
    for t in trials:
        if t.scenario == "put_down":
            assert t.carry.put_down_m[2] == pytest.approx(t.bottle.rest_z_m + 0.001)
            assert t.carry.release_s == t.carry.arrive_s


def test_a_carried_bottle_keeps_its_bottom_above_the_table(trials: list[TrialSpec]) -> None:
    for t in trials:
        c = t.carry
        # Until the set-down starts (put-down) or throughout (hand-over: carried, then held out, drifting).
        end = c.times_s[-2] if t.scenario == "put_down" else c.arrive_s + 15.0
        lowest = min(_lowest_point_z_m(*c.hand_pose(s), t.bottle) for s in np.arange(0.0, end, 0.05))
        assert lowest >= 0.02, (t.seed, t.scenario, lowest)


# ------------------------------------------------------------------------------------ the bump


def test_a_bump_pushes_the_standing_bottle_low_harder_than_its_sliding_friction(trials: list[TrialSpec]) -> None:
    bumped = [t for t in trials if t.bump is not None]
    assert bumped
    for t in bumped:
        b, p = t.bottle, t.bump
        f = np.array(p.force_n)
        f_h, f_down = float(np.linalg.norm(f[:2])), -float(f[2])
        assert p.link == "bottle"
        assert 0.0 <= f_down <= math.tan(math.radians(3.0)) * f_h + 1e-9  # mostly horizontal
        assert f_h > 1.05 * b.friction * (b.mass_kg * G_M_S2 + f_down)  # it slides
        assert f_h <= 2.5 * b.friction * b.mass_kg * G_M_S2 + 1e-9
        assert t.carry.release_s + 0.2 <= p.t_s <= t.carry.release_s + 0.8
        assert 0.1 - 1e-9 <= p.duration_s <= 0.3 + 1e-9
        off = np.array(p.point_offset_m)
        # On the side the force comes from, at the surface, between 1 cm above the bottom and the centre of mass.
        assert float(np.linalg.norm(off[:2])) == pytest.approx(b.radius_m)
        assert float(off[:2] @ f[:2]) < 0.0
        com_above_bottom_m = b.height_m / 2.0 + b.com_in_o_m
        assert 0.01 - 1e-9 <= off[2] + com_above_bottom_m <= com_above_bottom_m


# Bottles the physics check uses: the tests' bottle, a slender one on a grippy table, a half-full one, a squat
# light slippery one.
BUMP_BOTTLES = (
    BottleSpec(),
    BottleSpec(diameter_m=0.05, height_m=0.25, mass_kg=0.6, friction=0.9),
    BottleSpec(diameter_m=0.065, height_m=0.2, mass_kg=0.8, friction=0.7, com_height_fraction=0.3),
    BottleSpec(diameter_m=0.08, height_m=0.15, mass_kg=0.25, friction=0.3),
)


@pytest.mark.parametrize("bottle", BUMP_BOTTLES, ids=["default", "slender_grippy", "half_full", "squat_slippery"])
def test_a_bump_slides_a_standing_bottle_a_few_cm_without_tipping_it(bottle: BottleSpec) -> None:
    """The bump alone, in the world the trials run in: the arm at home, far away (needs the Menagerie world:
    ``SceneConfig.bottle``, pushes on the bottle at ``Push.point_offset_m``)."""
    from coupled_ds_ros.sim.mujoco.scene import SceneConfig
    from coupled_ds_ros.sim.mujoco.trial import Q0_RAD
    from coupled_ds_ros.sim.mujoco.world import PhysicsWorld

    bump = bottle_bump(np.random.default_rng(3), bottle, release_s=0.0)
    p0 = np.array([0.7, 0.0, bottle.rest_z_m])
    w = PhysicsWorld(SceneConfig(bottle=bottle), np.array(Q0_RAD), (p0, quat.IDENTITY.copy()))
    w.push(bump)
    w.command_velocity(np.zeros(6))
    max_tilt = 0.0
    while w.time_s < 1.5:
        w.step(0.002)
        max_tilt = max(max_tilt, w.bottle_tilt_rad())
    assert w.pushes_applied == [bump]
    moved_m = float(np.linalg.norm(w.bottle_pose()[0][:2] - p0[:2]))
    assert math.degrees(max_tilt) < 5.0
    assert 0.005 <= moved_m <= 0.10


# ------------------------------------------------------------------------------------ the hand-over


def test_a_handover_is_held_out_in_front_of_the_robot_upright_and_not_put_down(trials: list[TrialSpec]) -> None:
    handovers = [t for t in trials if t.scenario == "handover"]
    assert handovers
    for t in handovers:
        c = t.carry
        x, y, z = c.put_down_m
        assert 0.60 <= x <= 0.75 and -0.15 <= y <= 0.15 and 0.15 <= z <= 0.30
        assert c.rpy_rad[-1][:2] == (0.0, 0.0)
        assert c.release_s == math.inf and t.describe()["release_s"] is None
        assert 0.3 <= t.handover_reaction_s <= 0.8
        assert math.isfinite(t.duration_s) and t.duration_s > c.arrive_s + t.budget_after_release_s
        assert t.grasp_clock_start_s == c.arrive_s  # its time to grasp counts from the holding spot
    assert any(np.linalg.norm(t.carry.drift_m_s) == 0.0 for t in handovers)  # some still
    assert any(np.linalg.norm(t.carry.drift_m_s) > 0.0 for t in handovers)  # some drifting


def test_a_handover_carry_holds_or_drifts_at_most_5_mm_s_and_withdraws_only_after_the_release_is_set(
        trials: list[TrialSpec]) -> None:
    for t in (t for t in trials if t.scenario == "handover"):
        c = t.carry
        times = c.arrive_s + np.arange(0.0, 20.0, 0.5)
        held = [c.hand_pose(s) for s in times]  # no release given: the person keeps holding
        for (pa, qa), (pb, _) in itertools.pairwise(held):
            assert np.linalg.norm(pb - pa) / 0.5 <= MAX_DRIFT_M_S + 1e-9
            assert quat.distance(qa, held[0][1]) < 1e-6  # upright, yaw kept
        assert held[-1][0][2] >= c.floor_z_m - 1e-12
        t_rel = c.arrive_s + 3.2
        p_rel, _ = c.hand_pose(t_rel)
        for s in times[times <= t_rel]:  # before the release, the same with or without it
            np.testing.assert_allclose(c.hand_pose(s, t_rel)[0], c.hand_pose(s)[0])
        p_gone, _ = c.hand_pose(t_rel + c.withdraw_s, t_rel)
        np.testing.assert_allclose(p_gone - p_rel, WITHDRAW_M, atol=1e-12)  # withdrawn from where it was
        np.testing.assert_allclose(c.hand_pose(t_rel + 5.0, t_rel)[0], p_gone)


@dataclass
class _FakeWorld:
    """What :class:`PersonHand` uses of a world: time, the hand, the weld, the gripper's object flag."""

    time_s: float = 0.0
    hand_holding: bool = True
    detected: bool = False
    hand: list[np.ndarray] = field(default_factory=list)

    def gripper_status(self) -> object:
        return type("G", (), {"object_detected": self.detected})()

    def set_hand_pose(self, p_m: np.ndarray, q_wxyz: np.ndarray) -> None:
        self.hand.append(np.asarray(p_m))

    def release_bottle(self) -> None:
        self.hand_holding = False


HANDOVER = CarryPath(times_s=(0.0, 2.0), positions_m=((0.75, -0.1, 0.3), (0.7, 0.0, 0.2)),
                     rpy_rad=((0.0, 0.0, 0.0), (0.0, 0.0, 0.0)), hold_until_grasp=True,
                     drift_m_s=(0.0, 0.003, 0.0), floor_z_m=0.12)


def test_a_handover_person_holds_still_once_the_gripper_has_the_bottle_and_lets_go_a_reaction_time_later() -> None:
    hand, w = PersonHand(HANDOVER, reaction_s=0.4), _FakeWorld()
    for k in range(3000):  # 6 s of 2 ms ticks; the fingers stop on the bottle at 4.0 s
        w.time_s = k * 0.002
        w.detected = w.time_s >= 4.0 - 1e-9
        hand.update(w)
    assert hand.object_detected_s == pytest.approx(4.0)
    assert hand.released_at_s == pytest.approx(4.4, abs=0.0021)
    assert not w.hand_holding
    # Held still in x, drifting 3 mm/s in y until the gripper has it (4.0 s: 2 s after arriving), then still until
    # the release, then withdrawn from there.
    at_release = HANDOVER.hand_pose(hand.release_s, still_from_s=hand.object_detected_s)[0]
    np.testing.assert_allclose(at_release, [0.7, 0.003 * 2.0, 0.2], atol=1e-9)
    np.testing.assert_allclose(w.hand[-1], at_release + np.array(WITHDRAW_M), atol=1e-9)


def test_a_handover_person_never_lets_go_when_the_gripper_never_detects_the_bottle() -> None:
    hand, w = PersonHand(HANDOVER, reaction_s=0.4), _FakeWorld()
    for k in range(0, 10000, 5):
        w.time_s = k * 0.002
        hand.update(w)
    assert w.hand_holding and hand.released_at_s is None and hand.object_detected_s is None
    assert w.hand[-1][1] == pytest.approx(0.003 * (w.time_s - 2.0))


def test_a_put_down_person_lets_go_at_the_last_knot_whatever_the_gripper_says() -> None:
    carry = CarryPath(times_s=(0.0, 2.0), positions_m=((0.75, -0.1, 0.3), (0.7, 0.0, 0.101)),
                      rpy_rad=((0.0, 0.0, 0.0), (0.0, 0.0, 0.0)))
    hand, w = PersonHand(carry, reaction_s=0.4), _FakeWorld(detected=True)
    for k in range(1500):
        w.time_s = k * 0.002
        hand.update(w)
    assert hand.released_at_s == pytest.approx(2.0) and hand.object_detected_s is None


def test_a_handover_trial_closes_on_the_held_bottle_and_the_person_lets_go_after_it() -> None:
    """One hand-over in physics (the default bottle, no push): the person holds the bottle out, the gripper
    closes on it, the person lets go 0.5 s after the fingers stopped on it."""
    from coupled_ds_ros.sim.mujoco.scene import SceneConfig
    from coupled_ds_ros.sim.mujoco.trial import run_trial

    carry = CarryPath(times_s=(0.0, 2.5), positions_m=((0.72, -0.12, 0.25), (0.7, 0.0, 0.2)),
                      rpy_rad=((0.05, 0.0, 0.2), (0.0, 0.0, 0.0)), hold_until_grasp=True, floor_z_m=0.12)
    spec = TrialSpec(seed=5, carry=carry, push=None, handover_reaction_s=0.5, budget_after_release_s=8.0)
    r = run_trial(spec, scene=SceneConfig())
    assert r.spec["scenario"] == "handover" and r.spec["release_s"] is None
    assert r.object_detected_s is not None and r.release_s is not None
    assert r.release_s - r.object_detected_s == pytest.approx(0.5, abs=0.0021)
    assert r.outcome["close_time_s"] is not None and r.outcome["close_time_s"] < r.object_detected_s
    assert r.time_to_grasp_s == pytest.approx(r.outcome["close_time_s"] - carry.arrive_s)
