"""Model files: an exact round trip, and a clear error for every bad file (never pickle)."""

import numpy as np
import pytest

from coupled_ds_ros.core import quaternion as quat
from coupled_ds_ros.core.model_io import FORMAT_VERSION, ModelFileError, load_model, save_model


def test_saved_model_reloads_to_the_same_field(default_ds, tmp_path):
    path = save_model(tmp_path / "m", default_ds)
    assert path.suffix == ".npz"
    ds = load_model(path)
    rng = np.random.default_rng(0)
    x, q = rng.normal(size=(20, 3)) * 0.3, quat.random_uniform(20, rng)
    for a, b in zip(default_ds.twist(x, q), ds.twist(x, q), strict=True):
        np.testing.assert_array_equal(a, b)
    assert ds.settings == default_ds.settings
    assert ds.fit_reports["phi1"].max_position_error_m == default_ds.fit_reports["phi1"].max_position_error_m


def _rewrite(src, dst, **changes):
    with np.load(src, allow_pickle=False) as data:
        arrays = {k: data[k] for k in data.files}
    arrays.update(changes)
    for k in [k for k, v in changes.items() if v is None]:
        del arrays[k]
    np.savez(dst, **arrays)
    return dst


def test_a_model_saved_with_the_old_beta_keys_loads_them_under_the_new_names(default_ds, tmp_path):
    import dataclasses
    import json

    good = save_model(tmp_path / "good.npz", default_ds)
    settings = dataclasses.asdict(default_ds.settings)
    del settings["orientation_gain_per_s"], settings["fit"]["position_step_fraction"]
    del settings["fit"]["orientation_step_fraction"]
    settings["beta"], settings["fit"]["beta"], settings["fit"]["beta_q"] = -6.5, 0.45, 0.8  # the old keys
    old = _rewrite(good, tmp_path / "old.npz", settings_json=np.array(json.dumps(settings)))
    loaded = load_model(old).settings
    assert loaded.orientation_gain_per_s == -6.5
    assert (loaded.fit.position_step_fraction, loaded.fit.orientation_step_fraction) == (0.45, 0.8)
    assert dataclasses.replace(loaded, orientation_gain_per_s=default_ds.settings.orientation_gain_per_s,
                               fit=default_ds.settings.fit) == default_ds.settings  # the rest unchanged


def test_bad_model_files_give_a_clear_error_naming_the_file(default_ds, tmp_path):
    good = save_model(tmp_path / "good.npz", default_ds)
    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    cases = {
        tmp_path / "missing.npz": "no such model file",
        truncated: "not a readable model",
        _rewrite(good, tmp_path / "v.npz", format_version=np.int64(FORMAT_VERSION + 1)): "format version",
        _rewrite(good, tmp_path / "nan.npz", phi1_center=np.full_like(default_ds.phi1.center, np.nan)): "non-finite",
        _rewrite(good, tmp_path / "gone.npz", P=None): "missing P",
        _rewrite(good, tmp_path / "posdef.npz", P=np.eye(3)): "negative definite",
        _rewrite(good, tmp_path / "shape.npz", phi1_width=np.zeros(3)): "malformed",
        _rewrite(good, tmp_path / "bound.npz", phi1_width=default_ds.phi1.width * 100): "invertibility",
        _rewrite(good, tmp_path / "json.npz", settings_json=np.array("{not json")): "malformed",
    }
    for path, message in cases.items():
        with pytest.raises(ModelFileError, match=message) as err:
            load_model(path)
        assert str(path) in str(err.value)


def test_object_arrays_are_refused_without_unpickling(default_ds, tmp_path):
    good = save_model(tmp_path / "good.npz", default_ds)
    evil = _rewrite(good, tmp_path / "evil.npz", P=np.array([object()], dtype=object))
    with pytest.raises(ModelFileError):
        load_model(evil)
