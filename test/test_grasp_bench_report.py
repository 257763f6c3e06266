"""benchmarks/grasp_bench.py's report and seed list, from made-up trial results (no physics)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import pytest

pytest.importorskip("mujoco")

from coupled_ds_ros.sim.mujoco.trial import TrialResult, random_trial

ROOT = Path(__file__).resolve().parent.parent


def _bench() -> ModuleType:
    spec = importlib.util.spec_from_file_location("grasp_bench", ROOT / "benchmarks" / "grasp_bench.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["grasp_bench"] = module
    spec.loader.exec_module(module)
    return module


def _result(seed: int, success: bool) -> TrialResult:
    spec = random_trial(seed)
    outcome = {"success": success, "failure": None if success else "timed_out", "failure_time_s": None if success
               else 20.0, "detail": "" if success else "no close within the time budget", "close_time_s": 8.0,
               "rise_m": 0.1, "max_slip_m": 0.002, "missed_closes": 0}
    return TrialResult(seed=seed, outcome=outcome, time_to_grasp_s=1.5 if success else None, close_error_m=0.001,
                       close_error_rad=0.01, sim_time_s=15.0, wall_time_s=4.0, vicon={}, spec=spec.describe(),
                       release_s=None if spec.scenario == "handover" else spec.carry.release_s)


def test_the_report_has_a_row_per_scenario_and_states_the_wilson_lower_bound_and_the_wall_time(
        tmp_path: Path) -> None:
    bench = _bench()
    results = [_result(s, success=s % 5 != 0) for s in range(40)]
    text = bench.write_report(results, tmp_path / "g.md", "make grasp-bench", 123.0, "side", jobs=2)
    k = sum(r.success for r in results)
    lo, _ = bench.wilson(k, len(results))
    assert f"**{k}/40 trials succeeded**" in text
    assert f"at least {100 * lo:.1f} %" in text and "in 123 s wall over 2 processes" in text
    rows = {line.split(" | ")[0].lstrip("| "): line for line in text.splitlines() if line.startswith("| put_down")
            or line.startswith("| handover")}
    assert set(rows) == {"put_down", "put_down + bottle bump", "handover"}
    for name, line in rows.items():
        n = sum(bench.kind(r) == name for r in results)
        assert f"/{n} |" in line
    assert "median max slip, mm" in text
    assert "peak pad force" not in text  # the outcome summary has no such key: the column is left out


def test_seeds_take_a_comma_separated_list() -> None:
    bench = _bench()
    assert bench._seed_list("301,302, 417") == [301, 302, 417]
    with pytest.raises(Exception, match="integers"):
        bench._seed_list("3,x")
