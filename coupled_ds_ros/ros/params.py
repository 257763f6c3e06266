"""Declared parameters: :class:`ParamSpec` (name, default, description with unit, range, choices) and
:class:`DeclaredParams` (declares them on a node, refuses bad values with the reason, keeps the old one).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
from rclpy.node import Node


@dataclass(frozen=True)
class ParamSpec:
    """A declared parameter: name, default (its type is the parameter's type), description with unit.

    ``low``/``high`` give an inclusive range (enforced by rclpy through the descriptor), ``choices``
    a set of allowed strings, ``read_only`` a start-up-only parameter.
    """

    name: str
    default: Any
    description: str
    unit: str = ""
    low: float | None = None
    high: float | None = None
    choices: tuple[str, ...] = ()
    read_only: bool = False

    def descriptor(self) -> ParameterDescriptor:
        text = self.description + (f" [{self.unit}]" if self.unit else "")
        if self.choices:
            text += f" (one of: {', '.join(self.choices)})"
        d = ParameterDescriptor(name=self.name, description=text, read_only=self.read_only)
        d.type = _param_type(self.default)
        if self.low is not None and self.high is not None:
            if isinstance(self.default, bool):
                pass
            elif isinstance(self.default, int):
                d.integer_range = [IntegerRange(from_value=int(self.low), to_value=int(self.high), step=0)]
            elif isinstance(self.default, float):
                d.floating_point_range = [
                    FloatingPointRange(from_value=float(self.low), to_value=float(self.high), step=0.0)
                ]
        return d

    def check(self, value: Any) -> str | None:
        """Reason the value is refused, or None. Ranges are checked here too, for array elements."""
        if self.choices and value not in self.choices:
            return f"{self.name}={value!r} is not one of {list(self.choices)}"
        values = value if isinstance(value, list | tuple) else [value]
        for v in values:
            if isinstance(v, float) and not math.isfinite(v):
                return f"{self.name} must be finite, got {value!r}"
            if isinstance(v, int | float) and not isinstance(v, bool):
                if self.low is not None and v < self.low:
                    return f"{self.name}={value!r} is below {self.low} {self.unit}".rstrip()
                if self.high is not None and v > self.high:
                    return f"{self.name}={value!r} is above {self.high} {self.unit}".rstrip()
        return None


def _param_type(default: Any) -> int:
    if isinstance(default, bool):
        return ParameterType.PARAMETER_BOOL
    if isinstance(default, int):
        return ParameterType.PARAMETER_INTEGER
    if isinstance(default, float):
        return ParameterType.PARAMETER_DOUBLE
    if isinstance(default, str):
        return ParameterType.PARAMETER_STRING
    if isinstance(default, list | tuple) and default and isinstance(default[0], float):
        return ParameterType.PARAMETER_DOUBLE_ARRAY
    if isinstance(default, list | tuple) and default and isinstance(default[0], str):
        return ParameterType.PARAMETER_STRING_ARRAY
    if isinstance(default, list | tuple) and default and isinstance(default[0], int):
        return ParameterType.PARAMETER_INTEGER_ARRAY
    raise TypeError(f"unsupported parameter default {default!r}")


class DeclaredParams:
    """Declares ``specs`` on ``node``, keeps their current values, refuses bad values with a reason.

    ``validate`` (optional) sees the full candidate set of values and returns a reason or None, for
    checks across parameters. ``on_change`` is called with the names that changed after acceptance.
    """

    def __init__(
        self,
        node: Node,
        specs: Iterable[ParamSpec],
        validate: Callable[[dict[str, Any]], str | None] | None = None,
        on_change: Callable[[set[str]], None] | None = None,
    ) -> None:
        self._node = node
        self._specs = {s.name: s for s in specs}
        self._validate = validate
        self._on_change = on_change
        self.values: dict[str, Any] = {}
        for spec in self._specs.values():
            param = node.declare_parameter(spec.name, spec.default, spec.descriptor())
            value = _plain(param.value)
            reason = spec.check(value)
            if reason:
                raise ValueError(f"{node.get_name()}: invalid parameter at start-up: {reason}")
            self.values[spec.name] = value
        if validate is not None:
            reason = validate(dict(self.values))
            if reason:
                raise ValueError(f"{node.get_name()}: invalid parameters at start-up: {reason}")
        node.add_on_set_parameters_callback(self._on_set)
        node.add_post_set_parameters_callback(self._post_set)

    def __getitem__(self, name: str) -> Any:
        return self.values[name]

    def _on_set(self, params: list[Any]) -> SetParametersResult:
        candidate = dict(self.values)
        for p in params:
            if p.name == "use_sim_time" and bool(p.value) != bool(self._node.get_parameter("use_sim_time").value):
                # The node's clock would switch to a /clock nothing publishes: its timers would stop, and a
                # velocity controller would keep applying the last command.
                reason = "use_sim_time cannot change at run time (the control loop would stop): restart the node"
                self._node.get_logger().warning(f"parameter refused: {reason}")
                return SetParametersResult(successful=False, reason=reason)
            spec = self._specs.get(p.name)
            if spec is None:
                continue
            value = _plain(p.value)
            reason = spec.check(value)
            if reason:
                self._node.get_logger().warning(f"parameter refused: {reason}")
                return SetParametersResult(successful=False, reason=reason)
            candidate[p.name] = value
        if self._validate is not None:
            reason = self._validate(candidate)
            if reason:
                self._node.get_logger().warning(f"parameter refused: {reason}")
                return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    def _post_set(self, params: list[Any]) -> None:
        changed, lines = set(), []
        for p in params:
            if p.name in self._specs:
                old, new = self.values[p.name], _plain(p.value)
                self.values[p.name] = new
                changed.add(p.name)
                unit = f" {self._specs[p.name].unit}" if self._specs[p.name].unit else ""
                lines.append(f"{p.name} {_short(old)} → {_short(new)}{unit}")
        if changed:
            self._node.get_logger().info(f"parameters changed: {', '.join(sorted(lines))}")
        if changed and self._on_change is not None:
            self._on_change(changed)


def _short(value: Any, limit: int = 60) -> str:
    """A value as a log shows it: repr, cut at ``limit`` characters (a robot_description is long)."""
    text = repr(value)
    return text if len(text) <= limit else f"{text[:limit]}… ({len(text)} characters)"


def _plain(value: Any) -> Any:
    """rclpy gives arrays as array.array or numpy; keep plain Python lists."""
    if isinstance(value, str | bool | int | float) or value is None:
        return value
    return list(value)
