"""Shared fixtures. DDS stays on loopback, each test on a domain of its own (see ``ros_context``)."""

import os
import random
import tempfile
from collections.abc import Callable, Iterator
from typing import Any

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_DOMAIN_ID", str(random.Random(os.getpid()).randint(100, 200)))
os.environ.setdefault("ROS_LOG_DIR", tempfile.mkdtemp(prefix="coupled_ds_ros_log_"))
os.environ.setdefault("MPLBACKEND", "Agg")

import pytest

_SESSION_DOMAIN = int(os.environ["ROS_DOMAIN_ID"])
_tests_run = 0


@pytest.fixture
def ros_context(monkeypatch):
    """A fresh rclpy context on a domain of this test's own, shut down after the test.

    Each test gets the next domain (the processes it starts inherit it through ``ROS_DOMAIN_ID``): the
    endpoints of a previous test's participants can linger in discovery until their lease expires, and every
    node here faults when an input has a second publisher, which a leftover would be.
    """
    import rclpy
    from rclpy.context import Context

    global _tests_run
    _tests_run += 1
    domain = 100 + (_SESSION_DOMAIN - 100 + _tests_run) % 101  # 100 … 200, all valid Fast DDS domains
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain))
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    yield ctx
    rclpy.try_shutdown(context=ctx)


@pytest.fixture(scope="session")
def default_ds():
    """The DS fitted to the shipped default demonstration (fitted once per test session)."""
    from coupled_ds_ros.core.coupled_ds import CoupledDS
    from coupled_ds_ros.core.demonstration import load_demonstration
    from coupled_ds_ros.paths import config_file

    return CoupledDS.fit(load_demonstration(config_file("default_demo.csv")))


def closing_factory(build: Callable[..., Any]) -> Iterator[Callable[..., Any]]:
    """Yield a factory of test harnesses made by ``build(**params)``; close each one after the test.

    A fixture says ``yield from closing_factory(lambda **p: Harness(ros_context, **p))``.
    """
    made: list[Any] = []

    def factory(**params: Any) -> Any:
        made.append(build(**params))
        return made[-1]

    yield factory
    for harness in reversed(made):
        harness.close()
