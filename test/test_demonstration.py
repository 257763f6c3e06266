"""Demonstration files: preprocessing of docs/design.md §2.1 and a clear error for every bad file."""

import numpy as np
import pytest

from coupled_ds_ros.core import quaternion as quat
from coupled_ds_ros.core.default_demo import make_default_demonstration
from coupled_ds_ros.core.demonstration import (
    DemonstrationError,
    load_demonstration,
    save_demonstration_csv,
    to_grasp_frame,
)
from coupled_ds_ros.paths import config_file


def _write(tmp_path, text, name="demo.csv"):
    path = tmp_path / name
    path.write_text(text)
    return path


def _good_rows(n=20):
    t, x, q = make_default_demonstration(duration_s=1.0, rate_hz=n - 1)
    return t, x, q


def test_shipped_default_demonstration_matches_its_generator():
    demo = load_demonstration(config_file("default_demo.csv"))
    _, x, _ = make_default_demonstration()
    np.testing.assert_allclose(demo.x, x, atol=1e-8)
    assert 2.5 <= demo.duration_s <= 3.5
    path_length = np.sum(np.linalg.norm(np.diff(demo.x, axis=0), axis=1))
    assert 0.3 <= path_length <= 0.6
    rotation = quat.distance(demo.q[0], demo.q[-1])
    assert np.deg2rad(70) <= rotation <= np.deg2rad(110)
    # Not a plain slerp: the midpoint orientation is off the geodesic between the ends.
    mid = len(demo.q) // 2
    slerp_mid = quat.mul(quat.power(quat.mul(demo.q[-1], quat.conj(demo.q[0])), 0.5), demo.q[0])
    assert quat.distance(demo.q[mid], slerp_mid) > np.deg2rad(5)


def test_grasp_frame_series_ends_exactly_at_the_identity_pose():
    demo = load_demonstration(config_file("default_demo.csv"))
    g = to_grasp_frame(demo, 150)
    assert len(g.t) == 150
    np.testing.assert_array_equal(g.x[-1], 0.0)
    np.testing.assert_array_equal(g.q[-1], quat.IDENTITY)
    assert np.all(np.sum(g.q[1:] * g.q[:-1], axis=1) >= 0)
    assert np.allclose(np.diff(g.t), g.t[1] - g.t[0])
    x_back, q_back = g.to_original_frame(g.x, g.q)
    np.testing.assert_allclose(x_back[0], demo.x[0], atol=1e-12)
    assert quat.distance(q_back[0], demo.q[0]) < 1e-9


def test_sign_flipped_quaternions_are_made_continuous(tmp_path):
    t, x, q = _good_rows()
    q[::2] *= -1
    save_demonstration_csv(tmp_path / "flip.csv", t, x, q)
    demo = load_demonstration(tmp_path / "flip.csv")
    assert np.all(np.sum(demo.q[1:] * demo.q[:-1], axis=1) >= 0)


def test_npz_demonstrations_load(tmp_path):
    t, x, q = _good_rows()
    np.savez(tmp_path / "d.npz", t=t, x=x, q=q)
    assert len(load_demonstration(tmp_path / "d.npz").t) == len(t)


@pytest.mark.parametrize(
    "mutate, message",
    [
        (lambda t, x, q: (t, x, q[:, :3]), "missing columns"),
        (lambda t, x, q: (t[:5], x[:5], q[:5]), "too short"),
        (lambda t, x, q: (t, np.where(np.arange(len(t))[:, None] == 7, np.nan, x), q), "non-finite"),
        (lambda t, x, q: (np.r_[t[:5], t[4], t[6:]], x, q), "not strictly increasing"),
        (lambda t, x, q: (t, x, np.where(np.arange(len(t))[:, None] == 3, 0.0, q)), "zero quaternion"),
        (lambda t, x, q: (t, x, q * 1.5), "non-unit quaternion"),
        (lambda t, x, q: (t, np.tile(x[:1], (len(t), 1)), q), "does not move"),
    ],
)
def test_bad_csv_demonstrations_give_a_clear_error_naming_the_file(tmp_path, mutate, message):
    t, x, q = mutate(*_good_rows())
    header = "t,x,y,z,qw,qx,qy,qz" if q.shape[1] == 4 else "t,x,y,z,qw,qx,qy"
    rows = "\n".join(",".join(f"{v:.9g}" for v in row) for row in np.column_stack([t, x, q]))
    path = _write(tmp_path, header + "\n" + rows + "\n")
    with pytest.raises(DemonstrationError, match=message) as err:
        load_demonstration(path)
    assert str(path) in str(err.value)


def test_unreadable_files_give_a_clear_error(tmp_path):
    with pytest.raises(DemonstrationError, match="no such"):
        load_demonstration(tmp_path / "missing.csv")
    with pytest.raises(DemonstrationError, match="not a row of numbers"):
        load_demonstration(_write(tmp_path, "t,x,y,z,qw,qx,qy,qz\n0,1,2,3,1,0,0,abc\n"))
    binary = tmp_path / "b.csv"
    binary.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(DemonstrationError):
        load_demonstration(binary)
    with pytest.raises(DemonstrationError, match="npz"):
        load_demonstration(_write(tmp_path, "not a zip", "bad.npz"))
    np.savez(tmp_path / "partial.npz", t=np.arange(3.0))
    with pytest.raises(DemonstrationError, match="missing arrays"):
        load_demonstration(tmp_path / "partial.npz")
    obj = tmp_path / "obj.npz"
    np.savez(obj, t=np.array([{"a": 1}], dtype=object), x=np.zeros((1, 3)), q=np.zeros((1, 4)))
    with pytest.raises(DemonstrationError):  # object arrays would need pickle: refused
        load_demonstration(obj)
