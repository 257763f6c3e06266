"""The coupled position/orientation DS of Gao, Li, Xiao, "Learning Dynamical System for Grasping Motion"
(arXiv 2108.06728): learn it from one demonstration (or several of one grasp), save and load it, evaluate
and integrate it. No ROS.

Conventions: positions in m, time in s, quaternions scalar-first ``[w, x, y, z]``, angular velocities in
rad/s in the world frame of the poses. A model lives in its **grasp frame** G (the demonstration's last
pose is ``(0, q_I)``); callers express the end-effector pose relative to the grasp pose
(:func:`coupled_ds_ros.core.frames.pose_in_grasp_frame`) and map the twist back
(:func:`coupled_ds_ros.core.frames.twist_to_base`).

Demonstrations
    :func:`load_demonstration` (CSV or ``.npz`` file → :class:`Demonstration`: ``t`` (N,) s, ``x`` (N, 3) m,
    ``q`` (N, 4) in any one frame), :func:`validate` (arrays → :class:`Demonstration`),
    :func:`save_demonstration_csv`; bad input raises :class:`DemonstrationError` naming the problem.

Fit
    ``CoupledDS.fit(demonstration, DSSettings(...))`` → :class:`CoupledDS` (its last pose is the grasp).
    :class:`DSSettings`: the DS (resampling, gains, the orientation feedback gain in 1/s, the 180°
    hysteresis); its ``fit`` is a :class:`FitSettings` (the greedy diffeomorphism fit). A fit whose
    rollouts fail the safety check raises :class:`UnsafeModelError`. Several demonstrations of one grasp:
    ``fit_demonstrations([d1, d2, ...], settings, names=...)`` (:mod:`coupled_ds_ros.core.multi_demo`: the
    paper's construction on their mean, the goal the mean of their grasps; demonstrations whose grasps
    differ beyond a tolerance raise :class:`GoalMismatchError`).

Save / load
    :func:`save_model` / :func:`load_model` (``.npz``, no pickle); a bad file raises :class:`ModelFileError`.

Evaluate
    ``CoupledDS.twist(x, q)``: batched, stateless, grasp frame G in → twist ``(v (N, 3) m/s, ω (N, 3) rad/s)``
    in G. ``CoupledDS.evaluator()`` → :class:`TwistEvaluator`: one pose per call, compiled, with the 180°
    side memory (the control tick; ``reset()`` when the target jumps).

Roll out
    ``CoupledDS.rollout(x0, q0, duration_s, dt_s)`` → :class:`Rollout`: integrated states in G
    (``t`` s, ``x`` m, ``q``, the Lyapunov value ``V`` m², the step where each start converged).

The names are imported on first use (``import coupled_ds_ros.core.quaternion`` does not load the
compiled kernels).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from coupled_ds_ros.core.coupled_ds import CoupledDS, DSSettings, Rollout, TwistEvaluator, UnsafeModelError
    from coupled_ds_ros.core.demonstration import (
        Demonstration,
        DemonstrationError,
        load_demonstration,
        save_demonstration_csv,
        validate,
    )
    from coupled_ds_ros.core.diffeomorphism import FitSettings
    from coupled_ds_ros.core.model_io import ModelFileError, load_model, save_model
    from coupled_ds_ros.core.multi_demo import GoalMismatchError, fit_demonstrations

#: public name → the submodule that defines it
_HOME = {
    "Demonstration": "demonstration",
    "DemonstrationError": "demonstration",
    "load_demonstration": "demonstration",
    "save_demonstration_csv": "demonstration",
    "validate": "demonstration",
    "CoupledDS": "coupled_ds",
    "DSSettings": "coupled_ds",
    "Rollout": "coupled_ds",
    "TwistEvaluator": "coupled_ds",
    "UnsafeModelError": "coupled_ds",
    "FitSettings": "diffeomorphism",
    "ModelFileError": "model_io",
    "load_model": "model_io",
    "save_model": "model_io",
    "GoalMismatchError": "multi_demo",
    "fit_demonstrations": "multi_demo",
}

__all__ = [
    "CoupledDS",
    "DSSettings",
    "Demonstration",
    "DemonstrationError",
    "FitSettings",
    "GoalMismatchError",
    "ModelFileError",
    "Rollout",
    "TwistEvaluator",
    "UnsafeModelError",
    "fit_demonstrations",
    "load_demonstration",
    "load_model",
    "save_demonstration_csv",
    "save_model",
    "validate",
]


def __getattr__(name: str) -> Any:
    home = _HOME.get(name)
    if home is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{home}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
