"""Several demonstrations of one grasp → one coupled DS (core/multi_demo.py, docs/method.md §8), and the
``coupled-ds fit a.csv b.csv c.csv`` contract. Synthetic demonstrations (minimum-jerk approaches), few
iterations: seconds."""

from __future__ import annotations

import numpy as np
import pytest

from coupled_ds_ros.core import quaternion as quat
from coupled_ds_ros.core.coupled_ds import CoupledDS, DSSettings, check_rollouts
from coupled_ds_ros.core.demonstration import (
    DemonstrationError,
    save_demonstration_csv,
    to_grasp_frame,
    validate,
)
from coupled_ds_ros.core.diffeomorphism import FitSettings, anchor_starts, fit_pose_diffeomorphism
from coupled_ds_ros.core.multi_demo import (
    FrameMismatchError,
    GoalMismatchError,
    check_frames,
    choose_goal,
    fit_demonstrations,
    mean_demonstration,
    per_demonstration_accuracy,
    reproduction_errors,
    tangent_mean,
)
from coupled_ds_ros.tools.cli import main

FAST = DSSettings(n_samples=100, fit=FitSettings(iterations=40))


def _approach(start, goal=(0.5, 0.0, 0.2), bulge=(0.0, 0.05, 0.04), q_goal=None, duration_s=2.0, turn=0.8):
    """A minimum-jerk approach from ``start`` to ``goal`` (m) with a sideways bulge, turning by ``turn`` rad
    about y into ``q_goal`` (default: a fixed grasp orientation)."""
    t = np.linspace(0.0, duration_s, 201)
    tau = t / duration_s
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    start, goal = np.asarray(start, float), np.asarray(goal, float)
    x = start + s[:, None] * (goal - start) + np.sin(np.pi * s)[:, None] * np.asarray(bulge)
    q_goal = quat.exp(np.array([0.1, 0.3, 0.0])) if q_goal is None else np.asarray(q_goal, float)
    q = quat.mul(q_goal[None], quat.exp((1.0 - s)[:, None] * np.array([0.0, turn / 2, 0.0])))
    return validate(t, x, quat.make_continuous(q))


@pytest.fixture(scope="module")
def two_demos():
    return [_approach((0.30, -0.20, 0.40)), _approach((0.28, -0.14, 0.44), bulge=(0.02, 0.04, 0.05), duration_s=2.3)]


@pytest.fixture(scope="module")
def two_demo_model(two_demos):
    return fit_demonstrations(two_demos, FAST, names=["a", "b"])


def _same_model(a: CoupledDS, b: CoupledDS) -> None:
    for p in ("phi1", "phi2"):
        for f in ("kind", "center", "vector", "width"):
            assert np.array_equal(getattr(getattr(a, p), f), getattr(getattr(b, p), f)), (p, f)
    assert np.array_equal(a.P, b.P) and a.v_lat == b.v_lat and a.r0_m == b.r0_m
    for f in ("t", "x", "q", "anchor_x", "anchor_q"):
        assert np.array_equal(getattr(a.demo, f), getattr(b.demo, f)), f


# ----------------------------------------------------------------------------------- construction


def test_one_demonstration_gives_exactly_the_one_demonstration_model():
    demo = _approach((0.3, -0.2, 0.4))
    single = CoupledDS.fit(demo, FAST)
    multi = fit_demonstrations([demo], FAST)
    _same_model(single, multi)
    assert multi.demos == () and multi.rollout_check == single.rollout_check


def test_copies_of_one_demonstration_give_the_same_model_bit_for_bit():
    demo = _approach((0.3, -0.2, 0.4))
    single = CoupledDS.fit(demo, FAST)
    multi = fit_demonstrations([demo, demo, demo], FAST)
    _same_model(single, multi)  # the mean of copies is the copy, and so is the goal
    assert len(multi.demos) == 3
    # the check starts from the 3 copies' starts as well (same start: the same peaks)
    assert multi.rollout_check.n_starts == single.rollout_check.n_starts + 3
    assert multi.rollout_check.max_linear_m_s == single.rollout_check.max_linear_m_s


def test_the_mean_demonstration_is_the_sample_wise_mean_and_ends_at_the_grasp(two_demos):
    bs = [to_grasp_frame(d, 100) for d in two_demos]
    m = mean_demonstration(bs)
    np.testing.assert_allclose(m.x, 0.5 * (bs[0].x + bs[1].x), atol=1e-15)
    np.testing.assert_allclose(m.t[-1], 0.5 * (bs[0].duration_s + bs[1].duration_s), rtol=1e-15)
    assert np.array_equal(m.x[-1], np.zeros(3)) and np.array_equal(m.q[-1], quat.IDENTITY)
    # orientation: the midpoint of the two (equal angles to each, and their sum is the angle between them)
    d0, d1, d01 = quat.distance(m.q, bs[0].q), quat.distance(m.q, bs[1].q), quat.distance(bs[0].q, bs[1].q)
    np.testing.assert_allclose(d0, d1, atol=1e-7)  # 2 arccos|⟨p, q⟩| resolves ~3e-8 rad near 0
    np.testing.assert_allclose(d0 + d1, d01, atol=1e-7)


def test_tangent_mean_of_two_rotations_about_one_axis_is_the_halfway_rotation():
    a, b = quat.exp(np.array([0.0, 0.0, 0.1])), quat.exp(np.array([0.0, 0.0, 0.5]))
    np.testing.assert_allclose(tangent_mean(np.array([a, -b]), a), quat.exp(np.array([0.0, 0.0, 0.3])), atol=1e-15)


def test_per_demonstration_accuracy_on_two_different_demonstrations_of_one_goal(two_demo_model, two_demos):
    ds = two_demo_model
    acc = per_demonstration_accuracy(ds, ["a", "b"])
    assert [a.name for a in acc] == ["a", "b"]
    # the model is fitted to their mean, which it reproduces closely from the mean's start ...
    mean_acc = reproduction_errors(ds, [ds.demo])[0]
    assert mean_acc.position_rmse_m < 0.02 * mean_acc.extent_m, mean_acc.describe()
    # ... and each demonstration from its own start within 15 % of its extent: they start 7 cm apart and
    # last 2.0 and 2.3 s, and the model runs the mean path in the mean 2.15 s (measured 6.1 % and 13.1 %)
    for a in acc:
        assert a.position_rmse_m < 0.15 * a.extent_m, a.describe()
        assert a.orientation_max_rad < 0.2, a.describe()  # measured 2.4° and 8.6° (of a 46° turn)
    # the numbers are those of a rollout from each start compared at the demonstration's samples
    b = ds.demos[1]
    r = ds.rollout(b.x[:1], b.q[:1], 1.5 * b.duration_s, 0.002)
    i = np.clip(np.round(b.t / 0.002).astype(int), 0, len(r.t) - 1)
    rmse = float(np.sqrt(np.mean(np.sum((r.x[0, i] - b.x) ** 2, axis=1))))
    assert acc[1].position_rmse_m == pytest.approx(rmse, rel=1e-12)


def test_the_invertibility_check_and_the_rollout_check_run_on_a_multi_demonstration_fit(two_demo_model):
    ds = two_demo_model
    assert ds.phi1.invertibility_margin() < 1.0 and ds.phi2.invertibility_margin() < 1.0
    assert ds.rollout_check is not None and ds.rollout_check.ok
    assert ds.rollout_check.n_starts == 3 + FAST.check_starts  # the mean's start and both demonstrations'
    # the check's bounds cover the faster demonstration: peak speed over both
    peak = max(float(np.max(np.linalg.norm(np.diff(d.x, axis=0), axis=1) / np.diff(d.t))) for d in ds.demos)
    assert ds.rollout_check.linear_limit_m_s == pytest.approx(4.0 * peak)


def test_rollouts_from_seeded_random_starts_converge_with_V_non_increasing(two_demo_model):
    ds = two_demo_model
    rng = np.random.default_rng(7)
    L = max(float(np.max(np.linalg.norm(d.x, axis=1))) for d in ds.all_demos)
    u = rng.normal(size=(12, 3))
    x0 = u / np.linalg.norm(u, axis=1, keepdims=True) * (2.0 * L * rng.random(12))[:, None]
    q0 = quat.random_uniform(12, rng)
    r = ds.rollout(x0, q0, 12.0, 0.005, tol_position_m=1e-3, tol_orientation_rad=1e-2)
    assert r.converged.all(), r.converged_step
    assert np.all(np.diff(r.V, axis=1) <= 1e-12 * max(1.0, float(r.V.max())))


def test_the_goal_is_the_mean_grasp_and_each_demonstration_is_kept_relative_to_its_own():
    g0 = np.array([0.5, 0.0, 0.2])
    q_a = quat.exp(np.array([0.1, 0.3, 0.0]))
    q_b = quat.mul(quat.exp(np.array([0.0, 0.0, 0.02])), q_a)  # 2.3° about z
    a = _approach((0.3, -0.2, 0.4), goal=g0, q_goal=q_a)
    b = _approach((0.3, -0.15, 0.42), goal=g0 + np.array([0.004, 0.0, 0.0]), q_goal=q_b)
    ds = fit_demonstrations([a, b], FAST)
    np.testing.assert_allclose(ds.demo.anchor_x, g0 + np.array([0.002, 0.0, 0.0]), atol=1e-12)
    np.testing.assert_allclose(quat.distance(ds.demo.anchor_q, q_a), 0.02, atol=1e-9)  # halfway: 1.15°
    for d, own in zip(ds.demos, (a, b), strict=True):  # each ends at the origin of the model's frame
        assert np.array_equal(d.x[-1], np.zeros(3))
        np.testing.assert_allclose(d.x, to_grasp_frame(own, FAST.n_samples).x, atol=0)


def test_grasps_beyond_the_goal_tolerance_are_refused_naming_the_demonstration():
    a = _approach((0.3, -0.2, 0.4))
    b = _approach((0.3, -0.15, 0.42))
    c = _approach((0.32, -0.2, 0.38), goal=(0.5, 0.035, 0.2))  # 35 mm off
    with pytest.raises(GoalMismatchError, match=r"^c\.csv: its grasp \(last pose\) is 35\.0 mm from that of a\.csv"):
        fit_demonstrations([a, b, c], FAST, names=["a.csv", "b.csv", "c.csv"])
    # the same three within a 40 mm tolerance fit
    fit_demonstrations([a, b, c], FAST, names=["a", "b", "c"], goal_tolerance_m=0.04)
    d = _approach((0.3, -0.2, 0.4), q_goal=quat.mul(quat.exp(np.array([0.2, 0.0, 0.0])), quat.exp([0.1, 0.3, 0.0])))
    with pytest.raises(GoalMismatchError, match=r"d: .* and 22\.9° from that of a .*0\.2 rad \(11\.5°\)"):
        fit_demonstrations([a, b, d], FAST, names=["a", "b", "d"])


def test_the_medoid_reference_names_the_outlier_not_the_good_demonstrations():
    p = np.array([[0.0, 0.0, 0.0], [0.001, 0.0, 0.0], [0.0, 0.05, 0.0], [0.0, 0.001, 0.0]])
    q = np.tile(quat.IDENTITY, (4, 1))
    with pytest.raises(GoalMismatchError, match=r"^demonstration 2: its grasp \(last pose\) is 49\.0 mm from that of "
                                                r"demonstration 3"):  # fmt: skip
        choose_goal(p, q)
    goal = choose_goal(p[[0, 1, 3]], q[:3])
    np.testing.assert_allclose(goal.x, [0.001 / 3, 0.001 / 3, 0.0], atol=1e-15)
    with pytest.raises(ValueError, match="goal tolerances must be positive"):
        choose_goal(p, q, tolerance_m=0.0)


def test_a_demonstration_that_does_not_move_is_refused():
    a = _approach((0.3, -0.2, 0.4))
    b = _approach((0.3, -0.15, 0.42))
    still = _approach((0.49, 0.0, 0.21), bulge=(0.0, 0.0, 0.0))  # starts 14 mm from its grasp, the others ~0.3 m
    with pytest.raises(DemonstrationError, match=r"^still\.csv: does not move \(relative to the others\): it starts "
                                                 r"14\.1 mm from its grasp, less than 10% of"):
        fit_demonstrations([a, b, still], FAST, names=["a.csv", "b.csv", "still.csv"])
    with pytest.raises(DemonstrationError, match="does not move"):  # below 1 mm: validate itself
        validate(np.arange(20) * 0.1, np.full((20, 3), 0.2) + 1e-5 * np.arange(20)[:, None],
                 np.tile(quat.IDENTITY, (20, 1)), source="x.csv")  # fmt: skip


def test_demonstrations_in_different_frames_are_refused():
    check_frames(["world", None, "world"], ["a", "b", "c"])
    with pytest.raises(FrameMismatchError, match=r"^c: poses in frame 'vicon', but a is in frame 'world'"):
        check_frames(["world", None, "vicon"], ["a", "b", "c"])
    demo = _approach((0.3, -0.2, 0.4))
    with pytest.raises(FrameMismatchError):
        fit_demonstrations([demo, demo], FAST, names=["a", "b"], frames=["world", "base"])


def test_reproduction_errors_score_a_held_out_demonstration(two_demo_model):
    held = _approach((0.29, -0.17, 0.42), bulge=(0.01, 0.045, 0.045), duration_s=2.15)
    acc = reproduction_errors(two_demo_model, [to_grasp_frame(held, 100)], ["held"])[0]
    assert acc.name == "held" and acc.position_rmse_m < 0.08 * acc.extent_m, acc.describe()


# ------------------------------------------------------------------------------- anchoring several starts


def test_anchor_starts_makes_every_start_and_the_attractor_exact():
    rng = np.random.default_rng(3)
    n = 40
    s = np.linspace(1.0, 0.0, n)[:, None]
    starts = np.array([[0.1, 0.0, 0.0], [0.09, 0.02, 0.0], [0.1, -0.01, 0.02]])
    src_x = np.vstack([s * a for a in starts])
    tgt_x = src_x + 0.01 * np.sin(3 * src_x) + 0.002 * rng.normal(size=src_x.shape) * (s > 0).repeat(3, 0)[:, :1]
    tgt_x[n - 1 :: n] = 0.0
    src_q = np.tile(quat.IDENTITY, (3 * n, 1))
    tgt_q = quat.exp(0.2 * np.sin(7 * src_x))
    phi, _ = fit_pose_diffeomorphism(src_x, src_q, tgt_x, tgt_q, FitSettings(iterations=5), starts=(0, n, 2 * n))
    y, q = phi.forward(np.vstack([starts, np.zeros((1, 3))]), np.tile(quat.IDENTITY, (4, 1)))
    np.testing.assert_allclose(y[:3], tgt_x[[0, n, 2 * n]], atol=1e-12)
    np.testing.assert_allclose(y[3], np.zeros(3), atol=1e-15)
    assert np.all(quat.distance(q[:3], tgt_q[[0, n, 2 * n]]) < 1e-7)
    assert quat.distance(q[3:], quat.IDENTITY[None])[0] < 1e-7
    assert phi.invertibility_margin() < 1.0
    # finite differences of the map around an anchored start match its Jacobian (the anchors are steps too)
    x = starts[1] + 1e-3
    _, _, J, _ = phi.forward_with_jacobians(x[None])
    h = 1e-6
    fd = np.column_stack([(phi.forward((x + h * e)[None])[0] - phi.forward((x - h * e)[None])[0])[0] / (2 * h)
                          for e in np.eye(3)])  # fmt: skip
    np.testing.assert_allclose(J[0], fd, atol=1e-6)
    with pytest.raises(ValueError, match="starts must be sample indices"):
        fit_pose_diffeomorphism(src_x, src_q, tgt_x, tgt_q, FitSettings(iterations=2), starts=(0, 3 * n))
    assert anchor_starts  # the public entry of the multi-start anchoring


def test_the_paths_construction_runs_and_keeps_its_invariants(two_demos):
    ds = fit_demonstrations(two_demos, FAST, construction="paths")
    assert np.array_equal(ds.P, -np.eye(3)) and ds.phi1.invertibility_margin() < 1.0
    for d in ds.demos:  # every start is anchored: Φ1⁻¹ of a demonstration's start is its latent start
        x_lat, _ = ds.to_latent(d.x[:1], d.q[:1])
        assert np.linalg.norm(x_lat[0]) == pytest.approx(np.linalg.norm(d.x[0]), rel=1e-9)
    assert check_rollouts(ds, 8).ok


# ------------------------------------------------------------------------------------------------- CLI


def _write(path, demo):
    save_demonstration_csv(path, demo.t, demo.x, demo.q)
    return str(path)


def _error(capsys, argv) -> str:
    capsys.readouterr()
    assert main([str(a) for a in argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    return err.rstrip("\n")


def test_cli_fits_several_files_and_reports_each_demonstration(tmp_path, capsys, two_demos):
    a, b = _write(tmp_path / "a.csv", two_demos[0]), _write(tmp_path / "b.csv", two_demos[1])
    model = tmp_path / "m.npz"
    assert main(["fit", a, b, "-o", str(model), "--iterations", "40", "--samples", "100", "-q"]) == 0
    out = capsys.readouterr().out
    assert f"read {a} (201 samples read, resampled to 100; 2.00 s)" in out
    assert "fitted the mean of 2 demonstrations (2.15 s)" in out
    assert "goal = the mean grasp, x y z 0.5000 0.0000 0.2000" in out
    assert f"    {a}: position RMSE " in out and f"    {b}: position RMSE " in out
    assert "invertibility margin" in out and "check: rollouts from 35 starts" in out
    assert main(["rollout", str(model), "-o", str(tmp_path / "r.csv"), "--duration", "3"]) == 0


def test_cli_single_file_fit_reports_its_reproduction(tmp_path, capsys, two_demos):
    a = _write(tmp_path / "a.csv", two_demos[0])
    assert main(["fit", a, "-o", str(tmp_path / "m"), "--iterations", "40", "--samples", "100", "-q"]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"fitted {a} (201 samples read, resampled to 100; 2.00 s) in ")
    assert f"reproduction from each demonstration's start (time-aligned):\n    {a}: position RMSE" in out


def test_cli_errors_for_demonstrations_that_disagree(tmp_path, capsys, two_demos):
    a, b = _write(tmp_path / "a.csv", two_demos[0]), _write(tmp_path / "b.csv", two_demos[1])
    off = _write(tmp_path / "off.csv", _approach((0.3, -0.2, 0.4), goal=(0.5, 0.0, 0.23)))
    still = _write(tmp_path / "still.csv", _approach((0.49, 0.0, 0.21), bulge=(0, 0, 0)))
    out = tmp_path / "m.npz"
    err = _error(capsys, ["fit", a, b, off, "-o", out])
    assert err.startswith(f"coupled-ds: error: {off}: its grasp (last pose) is 30.0 mm from that of {a}")
    assert "beyond the goal tolerance 20 mm, 0.2 rad" in err
    assert main(["fit", a, b, off, "-o", str(out), "--goal-tolerance", "0.05", "--iterations", "20", "--samples", "100",
                 "-q"]) == 0  # fmt: skip
    assert _error(capsys, ["fit", a, b, "-o", out, "--goal-tolerance", "-1"]) == (
        "coupled-ds: error: --goal-tolerance -1: must be a positive number")
    err = _error(capsys, ["fit", a, b, still, "-o", out])
    assert err.startswith(f"coupled-ds: error: {still}: does not move (relative to the others)")
    assert _error(capsys, ["fit", a, a, "-o", out]).startswith("coupled-ds: error: a demonstration is given twice")
    short = tmp_path / "short.csv"
    save_demonstration_csv(short, two_demos[0].t[:5], two_demos[0].x[:5], two_demos[0].q[:5])
    assert _error(capsys, ["fit", a, short, "-o", out]) == (
        f"coupled-ds: error: {short}: too short: 5 samples, at least 10 are needed")
    assert not out.exists() or out.stat().st_size > 0


def test_cli_refuses_bags_whose_poses_are_in_different_frames(tmp_path, capsys, two_demos):
    pytest.importorskip("rosbags")
    from coupled_ds_ros.tools.bags import write_poses

    out = tmp_path / "m.npz"
    bags = []
    for k, (demo, frame) in enumerate(zip(two_demos, ("world", "vicon"), strict=True)):
        bags.append(write_poses(tmp_path / f"bag{k}", "/hand", demo.t, demo.x, demo.q, frame_id=frame))
    err = _error(capsys, ["fit", *bags, "--topic", "/hand", "--no-trim", "-o", out])
    assert err == (f"coupled-ds: error: {bags[1]}: poses in frame 'vicon', but {bags[0]} is in frame 'world'; "
                   "demonstrations of one grasp must share one frame (the object's, or the world's)")
    same = write_poses(tmp_path / "bag2", "/hand", two_demos[1].t, two_demos[1].x, two_demos[1].q, frame_id="world")
    assert main(["fit", str(bags[0]), str(same), "--topic", "/hand", "--no-trim", "-o", str(out), "--iterations", "20",
                 "--samples", "100", "-q"]) == 0  # fmt: skip


def _bag_with_object(path, hand, object_xyz, frame_id="world", object_frame_id=None):
    """A bag with the hand's poses on /hand and a still bottle at ``object_xyz`` (identity) on /bottle."""
    from coupled_ds_ros.tools.bags import POSE_STAMPED, BagWriter, typestore

    ts = typestore()
    T = ts.types

    def msg(ns, p, q, frame):
        return T["geometry_msgs/msg/PoseStamped"](
            T["std_msgs/msg/Header"](T["builtin_interfaces/msg/Time"](ns // 10**9, ns % 10**9), frame),
            T["geometry_msgs/msg/Pose"](T["geometry_msgs/msg/Point"](*map(float, p)),
                                        T["geometry_msgs/msg/Quaternion"](*map(float, q[[1, 2, 3, 0]]))))  # fmt: skip

    with BagWriter(path) as bag:
        bag.add_topic("/hand", POSE_STAMPED)
        bag.add_topic("/bottle", POSE_STAMPED)
        for t, p, q in zip(hand.t, hand.x, hand.q, strict=True):
            ns = int(np.rint((t + 100.0) * 1e9))
            bottle = msg(ns, np.asarray(object_xyz), quat.IDENTITY, object_frame_id or frame_id)
            bag.write("/bottle", ns, ts.serialize_cdr(bottle, POSE_STAMPED))
            bag.write("/hand", ns, ts.serialize_cdr(msg(ns, p, q, frame_id), POSE_STAMPED))
    return str(path)


def test_cli_compares_the_grasp_offsets_of_bags_with_an_object_topic(tmp_path, capsys):
    pytest.importorskip("rosbags")
    a = _approach((0.30, -0.20, 0.40))  # grasps at (0.5, 0, 0.2); the bottle 5 cm in front of it
    b = _approach((0.28, -0.14, 0.44), goal=(0.5, 0.004, 0.2))  # 4 mm to the side
    c = _approach((0.32, -0.2, 0.38), goal=(0.5, 0.03, 0.2))  # 30 mm to the side
    bottle = (0.55, 0.0, 0.2)
    bags = [_bag_with_object(tmp_path / n, d, bottle) for n, d in (("a", a), ("b", b), ("c", c))]
    out = tmp_path / "m.npz"
    opts = ["--topic", "/hand", "--object-topic", "/bottle", "--no-trim", "-o", str(out)]
    err = _error(capsys, ["fit", *bags, *opts])
    # compared in the bottle frame: c's grasp offset is 26 mm from b's (the medoid)
    assert err.startswith(f"coupled-ds: error: {bags[2]}: its grasp (last pose) is 26.0 mm from that of {bags[1]}")
    assert main(["fit", bags[0], bags[1], *opts, "--iterations", "20", "--samples", "100", "-q"]) == 0
    printed = capsys.readouterr().out
    # the goal is the mean grasp offset T_OG in the bottle frame: (−0.05, 0.002, 0) m
    assert "goal = the mean grasp, x y z -0.0500 0.0020 0.0000 m" in printed, printed
    # another world frame is fine (the poses are compared relative to the bottle) ...
    other = _bag_with_object(tmp_path / "d", b, bottle, frame_id="vicon")
    assert main(["fit", bags[0], other, *opts, "--iterations", "20", "--samples", "100", "-q"]) == 0
    # ... but the hand and the bottle of one bag must be in one frame
    mixed = _bag_with_object(tmp_path / "e", b, bottle, object_frame_id="vicon")
    assert _error(capsys, ["fit", bags[0], mixed, *opts]) == (
        f"coupled-ds: error: {mixed}: the hand poses (/hand) are in frame 'world' but the object poses (/bottle) "
        "in 'vicon'; both must be in one frame")
