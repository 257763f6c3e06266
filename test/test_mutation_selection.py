"""make mutation runs, per mutant, only the test files setup.cfg's ``[mutmut]`` selection lists: a new test file of
the control or core code that is not listed kills nothing there, and docs/testing.md would report its mutants as
surviving. Every test file that imports the package's maths or decisions without ROS must be listed."""

import configparser
import re
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
# what marks a test file as a ROS one (the selection leaves those out: DDS, slow, not the decisions)
ROS = re.compile(r"\brclpy\b|ros_context|coupled_ds_ros\.(ros|sim)\b")
UNIT = re.compile(r"coupled_ds_ros\.(control|core)\b|from coupled_ds_ros\.(control|core)")
# test files of the tools (benchmarks, calibration, CLI, reports): they reach the maths and decisions only
# through whole runs, which would make each mutant's run minutes long; the files above test the same code
TOOLS = {"test/test_benchmarks.py", "test/test_calibrate.py", "test/test_cli.py", "test/test_cli_contract.py",
         "test/test_report.py"}


def _selection() -> set[str]:
    cfg = configparser.ConfigParser()
    cfg.read(REPO / "setup.cfg")
    return set(cfg["mutmut"]["pytest_add_cli_args_test_selection"].split())


def test_every_ros_free_test_file_of_control_and_core_is_in_the_mutation_selection():
    selected = _selection()
    missing = sorted(
        f"test/{p.name}" for p in (REPO / "test").glob("test_*.py")
        if UNIT.search(text := p.read_text()) and not ROS.search(text)
        and f"test/{p.name}" not in selected | TOOLS
    )
    assert not missing, f"add to setup.cfg [mutmut] pytest_add_cli_args_test_selection: {missing}"


def test_every_file_in_the_mutation_selection_exists():
    assert not sorted(f for f in _selection() if not (REPO / f).is_file())
