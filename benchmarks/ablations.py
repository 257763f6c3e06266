"""Ablations behind docs/method.md, on the default demonstration (prints figures, writes nothing).

    python benchmarks/ablations.py

For each variant: Φ1's max fit error, the fit error at the demonstration's start, the offset of
Φ1⁻¹(B_1) from the latent line's start, and the time-aligned reproduction (RMSE, max, DTW; orientation
mean and max). Variants: the defaults; without the start anchor; β = 0.7; without the width cap; and
the demonstration with a 2 s pause inserted at 1.5 s, as is and with the pause cut
(``tools.recording.remove_pauses``).
"""

from __future__ import annotations

import sys
from pathlib import Path

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np

import coupled_ds_ros.core.diffeomorphism as dm
from coupled_ds_ros.core.coupled_ds import CoupledDS, DSSettings, latent_trajectories
from coupled_ds_ros.core.demonstration import Demonstration, load_demonstration, validate
from coupled_ds_ros.paths import config_file
from coupled_ds_ros.tools.evaluation import reproduce


def measure(label: str, demo: Demonstration, settings: DSSettings | None = None) -> None:
    ds = CoupledDS.fit(demo, settings or DSSettings(check_starts=0))
    r = reproduce(ds)
    a_x = latent_trajectories(ds.demo)[0]
    start_err = np.linalg.norm(ds.phi1.forward(a_x[:1])[0][0] - ds.demo.x[0])
    offset = np.linalg.norm(ds.phi1.inverse(ds.demo.x[:1])[0][0] - a_x[0])
    rep = ds.fit_reports["phi1"]
    print(f"{label}: Φ1 fit max {rep.max_position_error_m * 1e3:.3f} mm / "
          f"{np.degrees(rep.max_orientation_error_rad):.2f} deg, at B_1 {start_err * 1e3:.4f} mm, latent offset "
          f"{offset * 1e3:.2f} mm; reproduction RMSE {r.position_rmse_m * 1e3:.2f} mm, max "
          f"{r.position_max_m * 1e3:.2f} mm, DTW {r.dtw_position_m * 1e3:.2f} mm, orientation mean "
          f"{r.orientation_mean_rad:.4f} max {r.orientation_max_rad:.4f} rad")  # fmt: skip


def with_pause(demo: Demonstration, pause_s: float = 2.0) -> Demonstration:
    i, dt = len(demo.t) // 2, demo.t[1] - demo.t[0]
    n = round(pause_s / dt)
    t = np.concatenate([demo.t[: i + 1], demo.t[i] + dt * np.arange(1, n + 1), demo.t[i + 1 :] + n * dt])
    x = np.concatenate([demo.x[: i + 1], np.repeat(demo.x[i : i + 1], n, 0), demo.x[i + 1 :]])
    q = np.concatenate([demo.q[: i + 1], np.repeat(demo.q[i : i + 1], n, 0), demo.q[i + 1 :]])
    return validate(t, x, q)


def main() -> int:
    from coupled_ds_ros.tools.recording import pauses, remove_pauses

    demo = load_demonstration(config_file("default_demo.csv"))
    measure("defaults", demo)
    original = dm.anchor_ends
    dm.anchor_ends = lambda *args, **kwargs: original(*args, **{**kwargs, "start": False})
    try:
        measure("no start anchor", demo)
    finally:
        dm.anchor_ends = original
    measure("beta 0.7", demo, DSSettings(check_starts=0, fit=dm.FitSettings(position_step_fraction=0.7)))
    measure("no width cap (max_width 1e6)", demo, DSSettings(check_starts=0, fit=dm.FitSettings(max_width=1e6)))
    paused = with_pause(demo)
    measure("2 s pause at 1.5 s", paused)
    cut = validate(*remove_pauses(paused.t, paused.x, paused.q, pauses(paused.t, paused.x, paused.q)))
    measure("2 s pause cut out", cut)
    return 0


if __name__ == "__main__":
    sys.exit(main())
