"""coupled_ds_ros.core's public API: every name in ``__all__`` resolves to its definition, the chain a user
runs (load a demonstration, fit, save, load, evaluate, roll out) works through it alone, and importing one
core module does not load the compiled kernels."""

import subprocess
import sys

import numpy as np

import coupled_ds_ros.core as core


def test_every_public_name_resolves_to_the_object_its_module_defines():
    import importlib

    assert sorted(core.__all__) == sorted(core._HOME) and len(set(core.__all__)) == len(core.__all__)
    for name in core.__all__:
        home = importlib.import_module(f"coupled_ds_ros.core.{core._HOME[name]}")
        assert getattr(core, name) is getattr(home, name)
    assert set(core.__all__) <= set(dir(core))


def test_an_unknown_name_is_an_attribute_error_naming_it():
    try:
        core.fit_everything  # noqa: B018
    except AttributeError as exc:
        assert "fit_everything" in str(exc)
    else:
        raise AssertionError("no AttributeError")


def test_fit_save_load_evaluate_and_roll_out_through_the_public_api(tmp_path):
    from coupled_ds_ros.paths import config_file

    demo = core.load_demonstration(config_file("default_demo.csv"))
    ds = core.CoupledDS.fit(demo, core.DSSettings(check_starts=0, fit=core.FitSettings(iterations=10)))
    loaded = core.load_model(core.save_model(tmp_path / "m.npz", ds))
    x0, q0 = loaded.demo.x[:1], loaded.demo.q[:1]
    evaluator = loaded.evaluator()
    assert isinstance(evaluator, core.TwistEvaluator)
    np.testing.assert_allclose(evaluator(x0[0], q0[0]), np.concatenate(ds.twist(x0, q0), axis=1)[0], atol=1e-9)
    run = loaded.rollout(x0, q0, duration_s=0.2, dt_s=0.01)
    assert isinstance(run, core.Rollout) and run.V[0, -1] < run.V[0, 0]  # moving towards the grasp


def test_importing_the_quaternion_module_loads_neither_the_model_nor_numba():
    code = ("import sys, coupled_ds_ros.core.quaternion; "
            "print(sorted(m for m in sys.modules if m.startswith('coupled_ds_ros.core') or m == 'numba'))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "['coupled_ds_ros.core', 'coupled_ds_ros.core.quaternion']"
