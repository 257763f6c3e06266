"""`source setup.bash` gives a fresh shell the environment `make` uses, and the README's commands work there."""

from __future__ import annotations

import importlib.util
import os
import subprocess
from pathlib import Path

import pytest

CHECKOUT = Path(__file__).resolve().parent.parent
VENV_BIN = CHECKOUT / ".venv" / "bin"
ENV_VARS = ("AMENT_PREFIX_PATH", "RMW_IMPLEMENTATION", "ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_DOMAIN_ID", "ROS_HOME",
            "ROS_LOG_DIR", "MPLBACKEND", "NUMBA_CACHE_DIR")
needs_venv = pytest.mark.skipif(not (VENV_BIN / "activate").is_file(), reason="no .venv here (make setup makes it)")
HAVE_ROS2CLI = (VENV_BIN / "ros2").is_file() and importlib.util.find_spec("ros2cli") is not None


def _fresh_env(**extra: str) -> dict[str, str]:
    """A login-like environment: none of the variables make or setup.bash set, no venv on PATH."""
    path = ":".join(p for p in os.environ.get("PATH", "").split(":") if not p.startswith(str(CHECKOUT)))
    env = {k: v for k, v in os.environ.items() if k not in ENV_VARS and k not in ("VIRTUAL_ENV", "PYTHONPATH")}
    return {**env, "PATH": path, **extra}


def _bash(script: str, cwd: Path, **extra: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["bash", "-c", script], cwd=cwd, env=_fresh_env(**extra), capture_output=True, text=True,
                          timeout=300)


def _pairs(text: str) -> dict[str, str]:
    return dict(line.split("=", 1) for line in text.splitlines() if "=" in line)


@needs_venv
def test_setup_bash_gives_the_environment_make_uses(tmp_path):
    make = subprocess.run(["make", "-s", "env"], cwd=CHECKOUT, env=_fresh_env(), capture_output=True, text=True,
                          timeout=60)
    assert make.returncode == 0, make.stderr
    printed = "; ".join(f'echo "{v}=${{{v}}}"' for v in ENV_VARS)
    shell = _bash(f"source {CHECKOUT}/setup.bash && {printed}", cwd=tmp_path)  # sourced from another directory
    assert shell.returncode == 0, shell.stderr
    assert _pairs(shell.stdout) == _pairs(make.stdout)
    assert set(_pairs(make.stdout)) == set(ENV_VARS)


@needs_venv
def test_a_variable_set_before_keeps_its_value_and_sourcing_twice_changes_nothing(tmp_path):
    shell = _bash(f"source {CHECKOUT}/setup.bash && source {CHECKOUT}/setup.bash && "
                  'echo "ROS_DOMAIN_ID=$ROS_DOMAIN_ID"; echo "AMENT_PREFIX_PATH=$AMENT_PREFIX_PATH"',
                  cwd=tmp_path, ROS_DOMAIN_ID="7")  # fmt: skip
    got = _pairs(shell.stdout)
    assert got["ROS_DOMAIN_ID"] == "7"
    assert got["AMENT_PREFIX_PATH"] == str(CHECKOUT / ".venv")


@needs_venv
def test_the_readme_commands_run_in_that_shell(tmp_path):
    """The CLI of the README (coupled-ds), the package's executables by name, and the ROS tools' index."""
    script = f"source {CHECKOUT}/setup.bash && coupled-ds --help >/dev/null && echo CLI-OK"
    if HAVE_ROS2CLI:
        script += " && ros2 pkg list && ros2 pkg executables coupled_ds_ros"
    out = _bash(script, cwd=tmp_path, ROS_HOME=str(tmp_path), ROS_LOG_DIR=str(tmp_path / "log"))
    assert out.returncode == 0, out.stdout + out.stderr
    assert "CLI-OK" in out.stdout
    if HAVE_ROS2CLI:
        assert "\ncoupled_ds_ros\n" in f"\n{out.stdout}"
        assert "coupled_ds_ros target_node" in out.stdout and "coupled_ds_ros grasp_controller" in out.stdout


def test_without_the_venv_setup_bash_says_what_to_run(tmp_path):
    copy = tmp_path / "checkout"
    copy.mkdir()
    (copy / "setup.bash").write_text((CHECKOUT / "setup.bash").read_text())
    out = _bash(f"source {copy}/setup.bash; echo done", cwd=tmp_path)
    assert "run 'make setup' first" in out.stderr and "done" in out.stdout
