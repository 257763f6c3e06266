"""Shared fixtures. DDS stays on loopback, each test on a domain of its own (see ``ros_context``)."""

import os
import tempfile
import weakref
from collections.abc import Callable, Iterator
from typing import Any

import pytest

from coupled_ds_ros.tools.domains import claim_domain

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
# Never the user's ROS_DOMAIN_ID (a robot may be on it) nor another run's: a domain of this session's own for
# what runs outside ``ros_context``, held until the session ends.
_SESSION_DOMAIN = claim_domain()
os.environ["ROS_DOMAIN_ID"] = str(_SESSION_DOMAIN.domain_id)
os.environ.setdefault("ROS_LOG_DIR", tempfile.mkdtemp(prefix="coupled_ds_ros_log_"))
os.environ.setdefault("MPLBACKEND", "Agg")


@pytest.fixture
def ros_context(monkeypatch):
    """A fresh rclpy context on a domain of this test's own, shut down after the test.

    The domain is claimed from ``coupled_ds_ros.tools.domains`` (the processes the test starts inherit it
    through ``ROS_DOMAIN_ID``): no other run on this machine holds it, and none left it within the last
    ~20 s — the endpoints of a killed participant linger in discovery until their lease expires, and every
    node here faults when an input has a second publisher, which a leftover would be. Every node made on
    the context is destroyed at the end: a shut-down context whose nodes live on keeps its DDS participant,
    and so its publishers, on the domain for the next test that gets it.
    """
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node

    claim = claim_domain()
    monkeypatch.setenv("ROS_DOMAIN_ID", str(claim.domain_id))
    ctx = Context()
    rclpy.init(context=ctx, domain_id=claim.domain_id)
    made: list[weakref.ref] = []
    node_init = Node.__init__

    def recording_init(self: Node, *args: Any, **kwargs: Any) -> None:
        node_init(self, *args, **kwargs)
        if self.context is ctx:
            made.append(weakref.ref(self))

    monkeypatch.setattr(Node, "__init__", recording_init)
    yield ctx
    rclpy.try_shutdown(context=ctx)
    for ref in made:
        node = ref()
        if node is not None:
            try:
                node.destroy_node()
            except Exception:  # already destroyed, or its handle gone with the context
                pass
    claim.release()


def _preload_default_ds():
    """``COUPLED_DS_TEST_MODEL_FILE``: the default DS, loaded from that model file with its kernels warm.

    ``make mutation`` sets it for the control/ run: thousands of short pytest sessions forked from one process
    that imported this file, against mutants that cannot change the fit (core/ is not mutated in that run);
    loaded here, before the fork, neither the fit nor numba's first calls are paid per session.
    """
    path = os.environ.get("COUPLED_DS_TEST_MODEL_FILE")
    if not path:
        return None
    from coupled_ds_ros.core import dls_kernel, ds_step_kernel
    from coupled_ds_ros.core.model_io import load_model

    try:
        ds = load_model(path)
        dls_kernel.warm()
        ds_step_kernel.warm(ds.evaluator()._args)
    except Exception:  # mutmut's forced-fail check imports this with every function raising: fit in the fixture
        return None
    return ds


_PRELOADED_DS = _preload_default_ds()


@pytest.fixture(scope="session")
def default_ds():
    """The DS fitted to the shipped default demonstration (fitted once per test session)."""
    if _PRELOADED_DS is not None:
        return _PRELOADED_DS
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
