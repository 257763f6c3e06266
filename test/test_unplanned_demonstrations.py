"""Demonstrations nobody planned for: turns beyond 180°, wrong units, files written the
other way, pauses; and the fit-time rollout check that keeps a spinning model from being written."""

import dataclasses

import numpy as np
import pytest

import coupled_ds_ros.core.coupled_ds as coupled_ds
from coupled_ds_ros.core import quaternion as quat
from coupled_ds_ros.core.coupled_ds import CoupledDS, UnsafeModelError, check_rollouts
from coupled_ds_ros.core.demonstration import (
    DemonstrationError,
    load_demonstration,
    rotation_from_final,
    save_demonstration_csv,
    validate,
)
from coupled_ds_ros.paths import config_file
from coupled_ds_ros.tools.recording import pauses, remove_pauses


def turning_demo(deg: float, n: int = 300, duration_s: float = 3.0):
    """A 3 s minimum-jerk approach turning ``deg`` about z (world frame) towards its final pose."""
    t = np.linspace(0.0, duration_s, n)
    s = t / duration_s
    s = 10 * s**3 - 15 * s**4 + 6 * s**5
    x = np.column_stack([0.4 * (1 - s), 0.1 * np.sin(np.pi * s), 0.2 * (1 - s)])
    a = np.radians(deg) * s
    q = np.column_stack([np.cos(a / 2), 0 * a, 0 * a, np.sin(a / 2)])
    return t, x, q


def _last_time_over_180(deg: float) -> float:
    """Independent of the code under test: the minimum-jerk phase where deg·(1 − s) falls to 180°."""
    t = turning_demo(deg)[0]
    s = t / t[-1]
    s = 10 * s**3 - 15 * s**4 + 6 * s**5
    return float(t[np.flatnonzero(np.radians(deg) * (1 - s) > np.pi)[-1]])


# ----------------------------------------------------------------------------- > 180°


def test_relative_rotation_is_followed_past_180_degrees_not_canonicalised():
    q = turning_demo(200.0)[2]
    theta = np.degrees(rotation_from_final(q))
    assert theta[0] == pytest.approx(200.0, abs=1e-9)  # not the canonical 160°
    assert theta[-1] == pytest.approx(0.0, abs=1e-9)
    assert np.all(np.diff(theta) <= 1e-9)  # the turn is monotonic: so is its reading


@pytest.mark.parametrize("deg", [180.5, 185.0, 200.0, 270.0, 350.0])
def test_fit_refuses_a_turn_beyond_180_degrees_in_memory_and_from_csv_alike(tmp_path, deg):
    t, x, q = turning_demo(deg)
    path = tmp_path / "turn.csv"
    save_demonstration_csv(path, t, x, q)
    t_last = _last_time_over_180(deg)
    messages = []
    for demo in (validate(t, x, q), load_demonstration(path)):
        with pytest.raises(DemonstrationError) as err:
            CoupledDS.fit(demo)
        messages.append(str(err.value))
    expected = (
        f"demonstration: the orientation is more than 180° from the final pose until t = {t_last:.3f} s "
        f"(sample {int(np.searchsorted(t, t_last))}; {deg:.1f}° at most), and the DS turns at most 180° "
        f"towards the grasp (the shortest way); trim the demonstration to start after t = {t_last:.3f} s, "
        "or choose a final pose less than 180° from every earlier one"
    )
    assert messages == [expected, expected]


def test_a_demonstration_trimmed_after_the_reported_time_fits_without_spinning():
    t, x, q = turning_demo(200.0)
    keep = t > _last_time_over_180(200.0)
    ds = CoupledDS.fit(validate(t[keep], x[keep], q[keep]))
    assert ds.rollout_check is not None and ds.rollout_check.ok
    assert ds.fit_reports["phi1"].max_orientation_error_rad < np.radians(1.0)


def test_179_degrees_is_reproduced_within_a_degree():
    ds = CoupledDS.fit(validate(*turning_demo(179.0)))
    assert ds.fit_reports["phi1"].max_orientation_error_rad < np.radians(1.0)
    r = ds.rollout(ds.demo.x[:1], ds.demo.q[:1], 6.0, 0.002)
    turned = np.sum(quat.distance(r.q[0, 1:], r.q[0, :-1]))
    assert turned < np.radians(185.0)


def test_rollout_check_refuses_the_spinning_model_a_200_degree_demo_used_to_give(monkeypatch):
    monkeypatch.setattr(coupled_ds, "check_rotation_range", lambda *a, **k: None)  # the old behaviour
    with pytest.raises(UnsafeModelError, match=r"^fit refused: rollouts from 33 starts .* peak angular speed"):
        CoupledDS.fit(validate(*turning_demo(200.0)))


def test_rollout_check_catches_a_model_that_runs_too_fast():
    ds = CoupledDS.fit(validate(*turning_demo(90.0)))
    assert ds.rollout_check.ok
    fast = dataclasses.replace(ds, v_lat=ds.v_lat * 20.0)  # 20× the demonstrated speed everywhere
    check = check_rollouts(fast, 8)
    assert not check.ok and check.max_linear_m_s > check.linear_limit_m_s


@pytest.mark.parametrize("deg", [90.0, 179.0])
def test_fitted_models_stay_within_speed_and_turning_bounds_from_fresh_random_starts(deg):
    """Fitted models stay within the rollout bounds from starts the fit-time check did not see (seed 1, 96 starts)."""
    ds = CoupledDS.fit(validate(*turning_demo(deg)))
    check = check_rollouts(ds, 96, seed=1)
    assert check.ok, check.describe()
    # The bound itself, recomputed here from the demonstration: 2 (1.5 rad/s + peak demo ω).
    demo_w = quat.distance(ds.demo.q[1:], ds.demo.q[:-1]) / np.diff(ds.demo.t)
    assert check.angular_limit_rad_s == pytest.approx(2.0 * (1.5 + demo_w.max()))


# ------------------------------------------------------------------------------- units


def _default():
    return load_demonstration(config_file("default_demo.csv"))


def test_nanosecond_stamps_are_refused_with_the_scale_that_fixes_them(tmp_path):
    d = _default()
    path = tmp_path / "ns.csv"
    stamps = 1_700_000_000_000_000_000 + np.rint(d.t * 1e9).astype(np.int64)  # epoch ns, as a logger writes
    rows = [f"{s},{','.join(f'{v:.9g}' for v in (*xi, *qi))}" for s, xi, qi in zip(stamps, d.x, d.q, strict=True)]
    path.write_text("t,x,y,z,qw,qx,qy,qz\n" + "\n".join(rows) + "\n")
    with pytest.raises(DemonstrationError) as err:
        load_demonstration(path)
    assert str(err.value) == (
        f"{path}: lasts 3e+09 s, more than 1 h: not a hand demonstration; timestamps in ns? "
        "rescale them with --time-scale 1e-09"
    )
    fixed = load_demonstration(path, time_scale=1e-9)
    assert fixed.duration_s == pytest.approx(3.0, abs=1e-6)


def test_millimetre_positions_are_refused_with_the_scale_that_fixes_them(tmp_path):
    d = _default()
    path = tmp_path / "mm.csv"
    save_demonstration_csv(path, d.t, d.x * 1e3, d.q)
    extent = np.max(np.linalg.norm(d.x - d.x[-1], axis=1)) * 1e3
    with pytest.raises(DemonstrationError) as err:
        load_demonstration(path)
    assert str(err.value) == (
        f"{path}: positions reach {extent:.4g} m from the final one, more than 5 m: not a hand demonstration; "
        "positions in mm (Vicon's unit)? rescale them with --position-scale 0.001 (0.01 for cm)"
    )
    np.testing.assert_allclose(load_demonstration(path, position_scale=1e-3).x, d.x, atol=1e-9)


def test_a_demonstration_of_exactly_an_hour_is_still_accepted():
    t = np.linspace(0.0, 3600.0, 20)
    x = np.column_stack([np.linspace(0.3, 0.0, 20), np.zeros(20), np.zeros(20)])
    assert validate(t, x, np.tile(quat.IDENTITY, (20, 1))).duration_s == 3600.0


# ---------------------------------------------------------------------- file variants


def test_xyzw_values_under_the_qw_qx_qy_qz_header_load_with_quaternion_order_xyzw(tmp_path):
    d = _default()
    path = tmp_path / "xyzw.csv"
    save_demonstration_csv(path, d.t, d.x, quat.to_xyzw(d.q))
    np.testing.assert_allclose(load_demonstration(path, quaternion_order="xyzw").q, d.q, atol=1e-8)
    wrong = load_demonstration(path)  # read as wxyz: a different (wrong) rotation series
    assert np.max(quat.distance(wrong.q, d.q)) > 0.5


def test_utf8_bom_and_comment_lines_are_read(tmp_path):
    d = _default()
    plain = tmp_path / "plain.csv"
    save_demonstration_csv(plain, d.t, d.x, d.q)
    lines = plain.read_text().splitlines()
    path = tmp_path / "excel.csv"
    path.write_bytes(("\ufeff# exported by a spreadsheet\n" + lines[0] + "\n# a note\n" + "\n".join(lines[1:]))
                     .encode("utf-8"))  # fmt: skip
    np.testing.assert_array_equal(load_demonstration(path).x, load_demonstration(plain).x)


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ("", "empty file (expected a header t,x,y,z,qw,qx,qy,qz and rows)"),
        ("# only a comment\n\n", "empty file (expected a header t,x,y,z,qw,qx,qy,qz and rows)"),
        ("t,x,y,z,qw,qx,qy,qz\n", "no data rows after the header (line 1)"),
    ],
)
def test_empty_files_say_so(tmp_path, content, message):
    path = tmp_path / "demo.csv"
    path.write_text(content)
    with pytest.raises(DemonstrationError) as err:
        load_demonstration(path)
    assert str(err.value) == f"{path}: {message}"


def test_a_text_file_named_npz_and_a_folder_are_named_for_what_they_are(tmp_path):
    path = tmp_path / "demo.npz"
    path.write_text("t,x,y,z,qw,qx,qy,qz\n")
    with pytest.raises(DemonstrationError) as err:
        load_demonstration(path)
    assert str(err.value) == f"{path}: not an .npz (zip) archive; a CSV file named .npz? rename it to .csv"
    with pytest.raises(DemonstrationError) as err:
        load_demonstration(tmp_path)
    assert str(err.value) == f"{tmp_path}: is a directory, not a demonstration file"


def test_xyzw_order_applies_to_npz_arrays_too(tmp_path):
    d = _default()
    path = tmp_path / "d.npz"
    np.savez(path, t=d.t, x=d.x, q=quat.to_xyzw(d.q))
    np.testing.assert_allclose(load_demonstration(path, quaternion_order="xyzw").q, d.q, atol=1e-12)


# ------------------------------------------------------------------------------ pauses


def _with_pause(pause_s: float = 2.0):
    d = _default()
    i, dt = len(d.t) // 2, d.t[1] - d.t[0]
    n = round(pause_s / dt)
    t = np.concatenate([d.t[: i + 1], d.t[i] + dt * np.arange(1, n + 1), d.t[i + 1 :] + n * dt])
    x = np.concatenate([d.x[: i + 1], np.repeat(d.x[i : i + 1], n, 0), d.x[i + 1 :]])
    q = np.concatenate([d.q[: i + 1], np.repeat(d.q[i : i + 1], n, 0), d.q[i + 1 :]])
    return d, t, x, q, float(d.t[i])


def test_a_pause_inside_is_found_with_its_times_and_cut_out_restoring_the_original_timing():
    d, t, x, q, t_pause = _with_pause(2.0)
    found = pauses(t, x, q)
    assert len(found) == 1
    a, b = found[0]
    assert t[a] == pytest.approx(t_pause, abs=0.011) and t[b] == pytest.approx(t_pause + 2.0, abs=0.011)
    t2, x2, _ = remove_pauses(t, x, q, found)
    assert t2[-1] == pytest.approx(d.t[-1], abs=0.011)  # the 2 s are gone, the rest keeps its timing
    assert np.all(np.diff(t2) > 0)
    np.testing.assert_allclose(x2[-1], d.x[-1])


def test_no_pause_is_reported_in_a_demonstration_that_never_stops():
    d = _default()
    assert pauses(d.t, d.x, d.q) == []
