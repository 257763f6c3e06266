"""ros/runtime.py: one clean stop however many signals arrive, errors, --help, the start-up checks."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter

from coupled_ds_ros.ros.runtime import check_compiled_tick, measure_tick_s, sim_time_refusal

# A node whose stop_for_exit is slow, so a second signal lands inside it (as launch's SIGINT does after
# the terminal's). It prints what happened; the test reads it.
NODE_SCRIPT = textwrap.dedent(
    """
    import sys, time
    from rclpy.node import Node
    from coupled_ds_ros.ros.runtime import spin_until_shutdown

    MODE = sys.argv[1]

    class Probe(Node):
        def __init__(self):
            super().__init__("runtime_probe")
            if MODE == "bad_param":
                raise ValueError("runtime_probe: invalid parameter at start-up: rate_hz=-1 is below 1")
            self.create_timer(0.01, self._tick)
            self._ticks = 0

        def _tick(self):
            self._ticks += 1
            if self._ticks == 1:
                print("spinning", flush=True)
            if MODE == "bug":
                raise RuntimeError("a bug in a callback")

        def stop_for_exit(self):
            print("shutdown started", flush=True)
            time.sleep(1.0)  # the second signal arrives now
            print("zeros published", flush=True)

        def destroy_node(self):
            time.sleep(0.5)
            super().destroy_node()
            print("destroyed", flush=True)

    sys.exit(spin_until_shutdown(Probe, sys.argv[:1] + sys.argv[2:]))
    """
)


def _start(tmp_path: Path, mode: str, *extra: str) -> subprocess.Popen[str]:
    script = tmp_path / "probe.py"
    script.write_text(NODE_SCRIPT)
    env = {**os.environ, "ROS_LOG_DIR": str(tmp_path / "log"), "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen([sys.executable, str(script), mode, *extra], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)  # fmt: skip


def _wait_for_line(proc: subprocess.Popen[str], text: str, deadline_s: float = 60.0) -> list[str]:
    lines: list[str] = []
    end = time.monotonic() + deadline_s
    assert proc.stdout is not None
    while time.monotonic() < end:
        line = proc.stdout.readline()
        if not line:
            break
        lines.append(line.strip())
        if text in line:
            return lines
    raise AssertionError(f"{text!r} not printed; got {lines}")


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_second_signal_during_shutdown_still_ends_cleanly_with_zeros_and_exit_0(tmp_path, sig):
    proc = _start(tmp_path, "ok")
    try:
        _wait_for_line(proc, "spinning")
        proc.send_signal(sig)
        _wait_for_line(proc, "shutdown started")
        proc.send_signal(signal.SIGINT)  # lands inside stop_for_exit
        time.sleep(0.2)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert "zeros published" in out and "destroyed" in out
    assert "Traceback" not in err and "KeyboardInterrupt" not in err


def test_a_start_up_error_is_one_line_without_traceback_and_exit_1(tmp_path):
    proc = _start(tmp_path, "bad_param")
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 1
    assert err.strip() == "error: runtime_probe: invalid parameter at start-up: rate_hz=-1 is below 1"


def test_an_exception_escaping_spin_prints_its_traceback_and_still_publishes_zeros(tmp_path):
    proc = _start(tmp_path, "bug")
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 1
    assert "Traceback (most recent call last)" in err and "RuntimeError: a bug in a callback" in err
    assert "zeros published" in out


def test_help_prints_the_module_usage_without_starting_dds(tmp_path):
    proc = _start(tmp_path, "ok", "--help")
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    assert out.startswith("usage: probe.py [-h] [--ros-args") and "spinning" not in out


class _Logger:
    def __init__(self) -> None:
        self.warnings: list[str] = []
        self.infos: list[str] = []

    def info(self, message: str) -> None:
        self.infos.append(message)

    def warning(self, message: str) -> None:
        self.warnings.append(message)


def _slow_evaluate(cost_s: float):
    def evaluate(x, q):
        end = time.perf_counter() + cost_s
        while time.perf_counter() < end:
            pass

    return evaluate


def test_without_numba_a_loud_warning_gives_the_measured_tick_cost():
    log = _Logger()
    assert check_compiled_tick(_slow_evaluate(0.0), 500.0, log, have_numba=False) is None
    assert len(log.warnings) == 1
    assert "NUMBA IS NOT INSTALLED" in log.warnings[0] and "ms per tick" in log.warnings[0]


def test_a_rate_the_tick_cannot_hold_is_refused_with_the_highest_rate_that_fits():
    log = _Logger()
    reason = check_compiled_tick(_slow_evaluate(0.004), 500.0, log, have_numba=False)  # 4 ms > half of 2 ms
    assert reason is not None
    assert reason.startswith("rate_hz=500 cannot be held: one DS tick takes")
    assert "numba is not installed" in reason and "set rate_hz to at most" in reason
    max_rate = int(reason.rsplit("at most ", 1)[1].split()[0])
    assert 0 < max_rate < 500


def test_the_compiled_evaluator_holds_500_hz(default_ds):
    log = _Logger()
    evaluate = default_ds.evaluator()
    assert measure_tick_s(evaluate) < 1e-3  # ~30 µs compiled; the budget at 500 Hz is 1 ms
    assert check_compiled_tick(evaluate, 500.0, log) is None
    assert log.warnings == [] and log.infos[0].startswith("DS tick")


def test_use_sim_time_is_refused_at_start_up_with_the_reason(ros_context):
    node = Node("sim_time_probe", namespace="/robot3", context=ros_context,
                parameter_overrides=[Parameter("use_sim_time", value=True)])  # fmt: skip
    plain = Node("wall_time_probe", context=ros_context)
    try:
        reason = sim_time_refusal(node)
        assert reason is not None and reason.startswith("/robot3/sim_time_probe: use_sim_time:=true is not supported")
        assert "/clock" in reason
        assert sim_time_refusal(plain) is None
    finally:
        node.destroy_node()
        plain.destroy_node()


def test_a_hung_teardown_still_exits_with_the_code_even_while_the_gil_is_held(tmp_path):
    script = tmp_path / "hang.py"
    script.write_text(textwrap.dedent(
        """
        import re
        from coupled_ds_ros.ros.runtime import _HardExitTimer

        _HardExitTimer(0.2, 0).cancel()        # a cancelled timer does nothing
        _HardExitTimer(0.5, 3)
        re.match(r"(a+)+$", "a" * 60 + "b")   # C code holding the GIL for far longer than 0.5 s
        print("not reached")
        """
    ))  # fmt: skip
    proc = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 3, proc.stdout + proc.stderr
    assert "not reached" not in proc.stdout
