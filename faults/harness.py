"""The whole loop in one process over real DDS (``GraspSim``), with fake_vicon replaced by a
:class:`~faults.injectors.ViconSource` and a :class:`~faults.recorder.Recorder` on the wire.

Spinning is always bounded by a deadline; conditions are polled between callbacks.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from coupled_ds_ros.control.state import State
from coupled_ds_ros.core.coupled_ds import CoupledDS
from coupled_ds_ros.sim.fake_vicon import BottleMotion
from coupled_ds_ros.sim.grasp_sim import GraspSim
from faults.injectors import ViconFault, ViconSource, Window
from faults.recorder import Recorder

#: loops run at this rate in the fault runs (the test suite's rate for five Python nodes on 2 cores)
RATE_HZ = 250.0


class Harness:
    """One in-process run. ``motion`` overrides the bottle (default: static at fake_vicon's default)."""

    def __init__(
        self,
        context: Any,
        ds: CoupledDS,
        motion: BottleMotion | None = None,
        vicon_fault: ViconFault | None = None,
        vicon_window: Window | None = None,
        initial_q_rad: np.ndarray | None = None,
        rate_hz: float = RATE_HZ,
    ) -> None:
        self.sim = GraspSim("static", ds=ds, rate_hz=rate_hz, context=context)
        self.sim.executor.remove_node(self.sim.vicon)  # fault_vicon publishes instead
        # ... and fake_vicon's publisher leaves the graph: target_node refuses two Vicon sources
        self.sim.vicon.destroy_publisher(self.sim.vicon._pub)
        # ... and its timer stops, so a case that spins it for its parameter services (parameters_refused)
        # does not publish on the destroyed publisher (InvalidHandle in the full run)
        self.sim.vicon._timer.cancel()
        if motion is not None:
            self.sim.vicon.motion = motion  # also the ground truth of GraspSim's own recorder
        if initial_q_rad is not None:
            self.sim.sim.set_positions(np.asarray(initial_q_rad, dtype=float))
        self.t0_s = time.monotonic()
        self.sim._t0 = self.t0_s  # GraspSim's recorder rows use the same time origin
        self.vicon = ViconSource(self.sim.vicon.motion, self.t0_s, vicon_fault, vicon_window, context=context)
        self.recorder = Recorder(context=context)
        for node in (self.vicon, self.recorder):
            self.sim.executor.add_node(node)
        self._closed = False

    # ------------------------------------------------------------------ time and spinning

    def now_s(self) -> float:
        """Scenario time (s since the harness started)."""
        return time.monotonic() - self.t0_s

    def mono(self, t_s: float) -> float:
        """Scenario time → monotonic clock (the recorder's time base)."""
        return self.t0_s + t_s

    def spin_until(self, condition: Callable[[], bool], timeout_s: float) -> bool:
        """Spin until ``condition()`` holds (True) or ``timeout_s`` passed (False)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.sim.executor.spin_once(timeout_sec=0.005)
            if condition():
                return True
        return False

    def spin_for(self, duration_s: float) -> None:
        self.spin_until(lambda: False, duration_s)

    def spin_to(self, t_s: float) -> None:
        """Spin until scenario time ``t_s``."""
        self.spin_for(max(0.0, t_s - self.now_s()))

    def start_when_moving(self, window: Window, earliest_s: float, timeout_s: float = 8.0) -> bool:
        """Spin to ``earliest_s``, then until the arm is commanded to move (> 0.05 rad/s) for 0.2 s, and
        move ``window`` to start now. False if the arm never moved (the run is then invalid)."""
        self.spin_to(earliest_s)
        since: list[float] = []

        def moving_for() -> bool:
            if not self.recorder.moving(0.05):
                since.clear()
                return False
            since.append(self.now_s())
            return since[-1] - since[0] >= 0.2

        ok = self.spin_until(moving_for, timeout_s)
        window.start_s = self.now_s()
        return ok

    def grasped(self) -> bool:
        return self.sim.ik.supervisor.gripper_close_requests > 0

    def run_to_grasp(self, timeout_s: float) -> bool:
        """Spin until the gripper closed (+ 0.3 s, so a second close would show) or the timeout."""
        ok = self.spin_until(self.grasped, timeout_s)
        if ok:
            self.spin_for(0.3)
        return ok

    # ------------------------------------------------------------------ summary

    def summary(self) -> dict[str, Any]:
        """GraspSim's report plus what the recorder saw on the wire."""
        r = self.sim.report()
        rec = self.recorder
        r.update(
            ik_state=self.sim.ik.state.value,
            commands_received=len(rec.commands.values),
            non_finite_commands=rec.commands.non_finite_count(),
            non_finite_twists_on_wire=rec.twists.non_finite_count(),
            max_command_rad_s=rec.max_joint_speed_rad_s(),
            reversals_per_s=rec.reversals_per_s(),
            worst_step_rad_s=rec.worst_step_rad_s(r["joint_accel_limit_rad_s2"]),
            limit_hits=int(self.sim.sim.limit_hits),
        )
        return r

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self.sim.ik.stop_for_exit()
            self.sim.ds.stop_for_exit()
        finally:
            self.vicon.destroy_node()
            self.recorder.destroy_node()
            self.sim.destroy()
            self.sim.executor.shutdown(timeout_sec=1.0)

    def __enter__(self) -> Harness:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def is_holding(state: State) -> bool:
    return state in (State.STALE_INPUT, State.FAULT, State.GRASPING, State.GRASPED, State.WAITING_FOR_TARGET)
