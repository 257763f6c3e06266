"""The coupled-ds command-line contract: every bad input gets one exact line on
stderr and exit code 2, never a traceback and never exit 0 with garbage; the odd-but-valid inputs
give a correct result."""

import numpy as np
import pytest

from coupled_ds_ros.core import quaternion as quat
from coupled_ds_ros.core.default_demo import make_default_demonstration
from coupled_ds_ros.core.demonstration import load_demonstration, save_demonstration_csv
from coupled_ds_ros.core.model_io import load_model
from coupled_ds_ros.paths import config_file
from coupled_ds_ros.tools.cli import main

DEMO = str(config_file("default_demo.csv"))


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    path = tmp_path_factory.mktemp("model") / "model.npz"
    assert main(["fit", DEMO, "-o", str(path), "--iterations", "40", "-q"]) == 0
    return path


def _error(capsys, argv) -> str:
    """Run argv, require exit code 2 and exactly one stderr line; return it."""
    capsys.readouterr()
    assert main([str(a) for a in argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    return err.rstrip("\n")


# ------------------------------------------------------------------------------- rollout


def test_a_negative_start_in_scientific_notation_is_a_number(model, tmp_path):
    out = tmp_path / "r.csv"
    start = ["-0.1", "-9.4e-05", "0.2", "1", "0", "0", "0"]
    assert main(["rollout", str(model), "--start", *start, "--duration", "1", "-o", str(out)]) == 0
    np.testing.assert_allclose(load_demonstration(out).x[0], [-0.1, -9.4e-05, 0.2], atol=1e-12)


@pytest.mark.parametrize(
    ("start", "message"),
    [
        (["nan", 0, 0, 1, 0, 0, 0], "--start: non-finite value in nan 0 0 1 0 0 0"),
        ([0.5, 0, "inf", 1, 0, 0, 0], "--start: non-finite value in 0.5 0 inf 1 0 0 0"),
        ([0.5, 0, 0.4, 1.2, 0, 0, 0],
         "--start: quaternion norm 1.2000 is more than 1% from 1; expected a unit scalar-first qw qx qy qz"),
        ([0.5, 0, 0.4, 0, 0, 0, 0],
         "--start: quaternion norm 0.0000 is more than 1% from 1; expected a unit scalar-first qw qx qy qz"),
    ],
)  # fmt: skip
def test_bad_start_poses_are_refused(model, tmp_path, capsys, start, message):
    out = tmp_path / "r.csv"
    assert _error(capsys, ["rollout", model, "--start", *start, "-o", out]) == f"coupled-ds: error: {message}"
    assert not out.exists()


def test_a_start_quaternion_within_one_percent_is_normalised_like_a_demo_file(model, tmp_path):
    out = tmp_path / "r.csv"
    assert main(["rollout", str(model), "--start", "0.5", "0", "0.4", "1.005", "0", "0", "0", "--duration", "0.5",
                 "-o", str(out)]) == 0  # fmt: skip
    np.testing.assert_allclose(load_demonstration(out).q[0], quat.IDENTITY, atol=1e-12)


@pytest.mark.parametrize(
    ("options", "message"),
    [
        (["--duration", "1e9"], "--duration 1e+09 s: must be in (0, 3600] s"),
        (["--duration", "1e5"], "--duration 100000 s: must be in (0, 3600] s"),
        (["--duration", "0"], "--duration 0 s: must be in (0, 3600] s"),
        (["--duration", "nan"], "--duration nan s: must be in (0, 3600] s"),
        (["--duration", "-3"], "--duration -3 s: must be in (0, 3600] s"),
        (["--duration", "3", "--dt", "10"], "--dt 10 s: must be in (0, 0.1] s"),
        (["--duration", "3", "--dt", "0"], "--dt 0 s: must be in (0, 0.1] s"),
        (["--duration", "0.05", "--dt", "0.1"], "--dt 0.1 s is longer than the duration 0.05 s"),
        (["--duration", "3600", "--dt", "0.002"],
         "--duration 3600 s at --dt 0.002 s is 1.8e+06 steps, more than 1000000; raise --dt or shorten --duration"),
    ],
)  # fmt: skip
def test_rollout_duration_and_step_bounds(model, tmp_path, capsys, options, message):
    out = tmp_path / "r.csv"
    assert _error(capsys, ["rollout", model, *options, "-o", out]) == f"coupled-ds: error: {message}"


def test_rollout_output_paths(model, tmp_path, capsys):
    nested = tmp_path / "new" / "folder" / "r.csv"
    assert main(["rollout", str(model), "--duration", "0.5", "-o", str(nested)]) == 0  # missing parents: made
    assert load_demonstration(nested).duration_s == pytest.approx(0.5)
    assert _error(capsys, ["rollout", model, "-o", tmp_path]) == (
        f"coupled-ds: error: {tmp_path}: is a directory; give a CSV file name"
    )
    assert _error(capsys, ["rollout", model, "-o", model]) == (
        f"coupled-ds: error: {model}: exists and is a zip/npz archive; refusing to overwrite it with a CSV"
    )
    assert load_model(model).phi1.n_steps > 0  # untouched
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert _error(capsys, ["rollout", model, "-o", blocker / "r.csv"]) == (
        f"coupled-ds: error: {blocker}: is not a directory"
    )


# ------------------------------------------------------------------------------ model files


def test_model_arguments_that_are_not_models(model, tmp_path, capsys):
    assert _error(capsys, ["rollout", tmp_path, "-o", tmp_path / "r.csv"]) == (
        f"coupled-ds: error: {tmp_path}: is a directory, not a model file"
    )
    text = tmp_path / "model.npz"
    text.write_text("t,x,y,z,qw,qx,qy,qz\n")
    assert _error(capsys, ["evaluate", text, DEMO]) == (
        f"coupled-ds: error: {text}: not a model file (an .npz file is a zip archive; this one is not)"
    )
    assert _error(capsys, ["plot", tmp_path / "nope.npz", DEMO, "-o", tmp_path / "p"]) == (
        f"coupled-ds: error: {tmp_path / 'nope.npz'}: no such model file"
    )


def test_fit_output_paths(tmp_path, capsys):
    demo_copy = tmp_path / "demo.npz"
    demo_copy.write_text("not a model\n")
    assert _error(capsys, ["fit", DEMO, "-o", demo_copy]) == (
        f"coupled-ds: error: {demo_copy}: exists and is not a model file; refusing to overwrite it with a model"
    )
    assert demo_copy.read_text() == "not a model\n"
    folder = tmp_path / "models.npz"
    folder.mkdir()
    assert _error(capsys, ["fit", DEMO, "-o", folder]) == (
        f"coupled-ds: error: {folder}: is a directory; give a model file name"
    )


def test_plot_and_report_need_a_directory(model, tmp_path, capsys):
    f = tmp_path / "file.txt"
    f.write_text("x")
    assert _error(capsys, ["plot", model, DEMO, "-o", f]) == (
        f"coupled-ds: error: {f}: exists and is not a directory (figures go into a directory)"
    )
    assert _error(capsys, ["report", model, DEMO, "-o", f]) == (
        f"coupled-ds: error: {f}: exists and is not a directory (figures go into a directory)"
    )


@pytest.mark.parametrize("command", ["evaluate", "report"])
def test_zero_starts_are_refused(model, tmp_path, capsys, command):
    extra = ["-o", tmp_path / "r"] if command == "report" else []
    assert _error(capsys, [command, model, DEMO, "--starts", "0", *extra]) == (
        "coupled-ds: error: --starts 0: must be in [1, 100000]"
    )


# ------------------------------------------------------------------------------ demo files


def test_empty_and_mislabelled_demo_files(tmp_path, capsys):
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    assert _error(capsys, ["fit", empty, "-o", tmp_path / "m.npz"]) == (
        f"coupled-ds: error: {empty}: empty file (expected a header t,x,y,z,qw,qx,qy,qz and rows)"
    )
    text = tmp_path / "demo.npz"
    text.write_text("t,x,y,z,qw,qx,qy,qz\n0,0,0,0,1,0,0,0\n")
    assert _error(capsys, ["fit", text, "-o", tmp_path / "m.npz"]) == (
        f"coupled-ds: error: {text}: not an .npz (zip) archive; a CSV file named .npz? rename it to .csv"
    )
    assert _error(capsys, ["fit", DEMO, "-o", tmp_path / "m.npz", "--time-scale", "-1"]) == (
        "coupled-ds: error: time scale must be a positive number, got -1"
    )


def test_fit_reads_excel_bom_and_comments_and_reports_what_it_used(tmp_path, capsys):
    t, x, q = make_default_demonstration(rate_hz=20000 / 3.0)
    path = tmp_path / "dense.csv"
    save_demonstration_csv(path, t, x, q)
    path.write_bytes(b"\xef\xbb\xbf# from a spreadsheet\n" + path.read_bytes())
    model = tmp_path / "m.npz"
    capsys.readouterr()
    assert main(["fit", str(path), "-o", str(model), "--iterations", "30", "-q"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith(f"fitted {path} ({len(t)} samples read, resampled to 200; 3.00 s) in ")
    ds = load_model(model)
    n_t = int((ds.phi1.kind == 0).sum())
    assert lines[1].startswith(
        f"  Φ1: {ds.phi1.n_steps} steps ({n_t} translations, {ds.phi1.n_steps - n_t} rotations) "
        "from 30 of at most 30 iterations, "
    )
    # Each iteration adds at most one translation and one rotation; the anchors add at most 4.
    assert ds.phi1.n_steps <= 2 * 30 + 4


def test_quaternion_order_xyzw_recovers_the_demonstration(tmp_path):
    demo = load_demonstration(DEMO)
    path = tmp_path / "xyzw.csv"
    save_demonstration_csv(path, demo.t, demo.x, quat.to_xyzw(demo.q))
    good, wrong = tmp_path / "good.npz", tmp_path / "wrong.npz"
    assert main(["fit", str(path), "--quaternion-order", "xyzw", "-o", str(good), "--iterations", "20", "-q"]) == 0
    np.testing.assert_allclose(load_model(good).demo.anchor_q, demo.q[-1], atol=1e-8)
    assert main(["fit", str(path), "-o", str(wrong), "--iterations", "20", "-q"]) == 0  # as labelled: wrong
    assert quat.distance(load_model(wrong).demo.anchor_q, demo.q[-1]) > 0.5


def test_unit_mistakes_are_refused_and_the_scale_options_fix_them(tmp_path, capsys):
    demo = load_demonstration(DEMO)
    mm = tmp_path / "mm.csv"
    save_demonstration_csv(mm, demo.t, demo.x * 1000.0, demo.q)
    err = _error(capsys, ["fit", mm, "-o", tmp_path / "m.npz"])
    assert err.startswith(f"coupled-ds: error: {mm}: positions reach ")
    assert err.endswith("rescale them with --position-scale 0.001 (0.01 for cm)")
    assert main(["fit", str(mm), "--position-scale", "0.001", "-o", str(tmp_path / "m.npz"), "--iterations", "20",
                 "-q"]) == 0  # fmt: skip
    np.testing.assert_allclose(load_model(tmp_path / "m.npz").demo.anchor_x, demo.x[-1], atol=1e-9)


def test_a_turn_beyond_180_degrees_is_refused_naming_the_file(tmp_path, capsys):
    t = np.linspace(0, 3, 301)
    s = t / 3
    x = np.column_stack([0.4 * (1 - s), 0 * s, 0.2 * (1 - s)])
    a = np.radians(200.0) * s
    path = tmp_path / "turn.csv"
    save_demonstration_csv(path, t, x, np.column_stack([np.cos(a / 2), 0 * a, 0 * a, np.sin(a / 2)]))
    err = _error(capsys, ["fit", path, "-o", tmp_path / "m.npz"])
    # Linear timing: 200° (1 − s) > 180° until s = 0.1, i.e. t = 0.29 s (the last sample before 0.3 s).
    assert err.startswith(f"coupled-ds: error: {path}: the orientation is more than 180° from the final pose "
                          "until t = 0.290 s (sample 29; 200.0° at most)")  # fmt: skip
    assert not (tmp_path / "m.npz").exists()


def _paused_demo(path):
    demo = load_demonstration(DEMO)
    i, dt = len(demo.t) // 2, demo.t[1] - demo.t[0]
    n = round(2.0 / dt)
    t = np.concatenate([demo.t[: i + 1], demo.t[i] + dt * np.arange(1, n + 1), demo.t[i + 1 :] + n * dt])
    x = np.concatenate([demo.x[: i + 1], np.repeat(demo.x[i : i + 1], n, 0), demo.x[i + 1 :]])
    q = np.concatenate([demo.q[: i + 1], np.repeat(demo.q[i : i + 1], n, 0), demo.q[i + 1 :]])
    save_demonstration_csv(path, t, x, q)
    return demo


def test_a_pause_is_warned_about_and_trim_cuts_it_out(tmp_path, capsys):
    path = tmp_path / "pause.csv"
    demo = _paused_demo(path)
    capsys.readouterr()
    assert main(["fit", str(path), "-o", str(tmp_path / "a.npz"), "--iterations", "60", "-q"]) == 0
    captured = capsys.readouterr()
    assert captured.err == (
        "warning: the hand is still at 1.50–3.50 s: a time-invariant DS cannot pause, so the fit and its timing "
        "suffer; --trim removes still parts (re-timing the rest)\n"
    )
    paused = load_model(tmp_path / "a.npz")
    assert main(["fit", str(path), "--trim", "-o", str(tmp_path / "b.npz"), "--iterations", "60", "-q"]) == 0
    out = capsys.readouterr().out
    assert "removed 1 still part(s) inside the demonstration (1.50–3.50 s); later samples re-timed" in out
    trimmed = load_model(tmp_path / "b.npz")
    assert paused.demo.duration_s == pytest.approx(demo.duration_s + 2.0, abs=0.02)
    assert trimmed.demo.duration_s < demo.duration_s  # the pause and the slow ends are gone
    # The fit gets better without the pause (the DS cannot represent a stop).
    e_paused = paused.fit_reports["phi1"].max_position_error_m
    e_trimmed = trimmed.fit_reports["phi1"].max_position_error_m
    assert e_trimmed < 0.6 * e_paused


# ------------------------------------------------------------------------------ bag path


def test_a_bag_in_millimetres_is_refused_and_position_scale_fixes_it(tmp_path, capsys):
    from coupled_ds_ros.tools.bags import write_poses

    demo = load_demonstration(DEMO)
    bag = tmp_path / "bag"
    write_poses(bag, "/vicon/hand/hand", demo.t + 1.7e9, demo.x * 1000.0, demo.q)
    err = _error(capsys, ["fit", bag, "--topic", "/vicon/hand/hand", "-o", tmp_path / "m.npz"])
    assert err.startswith(f"coupled-ds: error: {bag} /vicon/hand/hand: positions reach ")
    assert err.endswith("--position-scale 0.001 (0.01 for cm)")
    assert main(["fit", str(bag), "--topic", "/vicon/hand/hand", "--position-scale", "0.001", "--no-trim", "-o",
                 str(tmp_path / "m.npz"), "--iterations", "20", "-q"]) == 0  # fmt: skip
    np.testing.assert_allclose(load_model(tmp_path / "m.npz").demo.anchor_x, demo.x[-1], atol=1e-6)
