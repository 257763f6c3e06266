"""The start-up fit is cached: fitted once, then loaded (the same model), refitted when the demonstration,
the settings or a corrupt file say so; a cache that cannot be written only warns."""

from __future__ import annotations

import numpy as np

from coupled_ds_ros.core import DSSettings, FitSettings
from coupled_ds_ros.core.model_cache import cache_key, default_cache_dir, fit_cached
from coupled_ds_ros.paths import config_file

DEMO = config_file("default_demo.csv")
FAST = DSSettings(fit=FitSettings(iterations=30))


def _twists(ds, seed: int = 0):
    rng = np.random.default_rng(seed)
    x = rng.uniform(-0.3, 0.3, (20, 3))
    q = rng.normal(size=(20, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return ds.twist(x, q)


def test_the_second_start_loads_the_model_the_first_fitted(tmp_path):
    warnings: list[str] = []
    first, how1 = fit_cached(DEMO, FAST, tmp_path, warnings.append)
    second, how2 = fit_cached(DEMO, FAST, tmp_path, warnings.append)
    assert "cached as" in how1 and "loaded from the cache" in how2 and warnings == []
    assert len(list(tmp_path.glob("*.npz"))) == 1
    for a, b in zip(_twists(first), _twists(second), strict=True):
        np.testing.assert_array_equal(a, b)


def test_another_demonstration_or_other_settings_is_another_entry(tmp_path):
    demo = DEMO.read_bytes()
    key = cache_key(demo, FAST)
    assert cache_key(demo, FAST) == key
    assert cache_key(demo + b"\n", FAST) != key
    assert cache_key(demo, DSSettings(fit=FitSettings(iterations=31))) != key


def test_a_corrupt_cache_file_is_refitted_with_a_warning_and_replaced(tmp_path):
    fit_cached(DEMO, FAST, tmp_path)
    (entry,) = tmp_path.glob("*.npz")
    entry.write_bytes(b"not a zip")
    warnings: list[str] = []
    _, how = fit_cached(DEMO, FAST, tmp_path, warnings.append)
    assert len(warnings) == 1 and "cannot be used" in warnings[0] and str(entry) in warnings[0]
    assert "cached as" in how
    _, how = fit_cached(DEMO, FAST, tmp_path, warnings.append)
    assert "loaded from the cache" in how and len(warnings) == 1


def test_a_cache_that_cannot_be_written_warns_and_the_fit_is_used(tmp_path):
    blocked = tmp_path / "file"
    blocked.write_text("a file where the cache directory would be")
    warnings: list[str] = []
    ds, how = fit_cached(DEMO, FAST, blocked / "models", warnings.append)
    assert ds is not None and "cached as" not in how
    assert len(warnings) == 1 and "could not cache" in warnings[0]


def test_the_cache_lives_in_ros_home(monkeypatch, tmp_path):
    monkeypatch.setenv("ROS_HOME", str(tmp_path))
    assert default_cache_dir() == tmp_path / "coupled_ds_ros" / "models"
