# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
The nodes' parameters, declared from one spec per node.

Each node module holds a `PARAMETERS` tuple of `Parameter` (name, default, description, range
or choices, run-time or read-only). `declare_parameters` declares them with their descriptors
and checks the values the node starts with; a run-time parameter's new value is checked by the
same `Parameter.check`. config/lander.yaml and the README's parameter table are generated from
the specs by ua2mdc_ros.tools.parameter_docs (which reads the nodes; this module reads none of
them).
"""

import array
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any, Callable, Dict, Optional, Sequence, Tuple, Union


class FromCheckpoint:
    """
    A default that comes from the checkpoint a policy flies (what it was trained with).

    fresh: the default when there is no checkpoint (fresh weights), if any.
    """

    def __init__(self, kind: type, fresh: Any = None):
        self.kind = kind
        self.fresh = fresh


@dataclass(frozen=True)
class Parameter:
    name: str
    default: Any          # its type is the parameter's; a list of floats takes integers too
    description: str      # the descriptor's text, the YAML comment and the README's meaning
    low: Optional[float] = None
    high: Optional[float] = None
    # the values it takes, or a function that lists them when asked (the registered algorithms:
    # one registered after import is offered too)
    choices: Union[Tuple[str, ...], Callable[[], Tuple[str, ...]]] = ()
    runtime: bool = False  # changes with `ros2 param set`; otherwise read-only after start
    # a ROS name (or a list of them) that must be absolute: a relative one would resolve into
    # the node's own namespace, where nothing else speaks
    absolute: bool = False

    @property
    def options(self) -> Tuple[str, ...]:
        return tuple(self.choices()) if callable(self.choices) else tuple(self.choices)

    @property
    def kind(self) -> type:
        if isinstance(self.default, FromCheckpoint):
            return self.default.kind
        return type(self.default)

    @property
    def number_list(self) -> bool:
        if isinstance(self.default, FromCheckpoint):
            return self.kind is list
        return self.kind is list and (not self.default or isinstance(self.default[0], float))

    def check(self, value):
        """Return `value` as the node uses it, or ValueError: one line naming the parameter."""
        if self.number_list:
            if value is None:   # a params file's `[]` arrives as "not set"
                return []
            if not isinstance(value, (list, tuple, array.array)) or \
                    any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in value):
                raise ValueError(f'parameter {self.name} must be a list of numbers such as '
                                 f'[0.0, -2.0], got {value!r}')
            return [float(v) for v in value]
        if self.options and value not in self.options:
            raise ValueError(f'parameter {self.name} must be one of {", ".join(self.options)}, '
                             f'got {value!r}')
        if self.low is not None and not self.low <= value <= self.high:
            raise ValueError(f'parameter {self.name} must be in [{self.low}, {self.high}], '
                             f'got {value!r}')
        if self.kind is list and value is None:   # `[]` from -p or a params file: not set
            return []
        names = value if self.kind is list else [value]
        if self.absolute and any(not str(n).startswith('/') for n in names):
            what = ('hold absolute names such as ' + self.default[0] if self.kind is list else
                    'be an absolute name such as ' + self.default)
            raise ValueError(f'parameter {self.name} must {what}, got {value!r}')
        return list(value) if self.kind is list else value

    def shown_default(self) -> str:
        if isinstance(self.default, FromCheckpoint):
            fresh = self.default.fresh
            return "the checkpoint's" + ('' if fresh is None else f' (fresh weights: {fresh})')
        if isinstance(self.default, bool):
            return str(self.default).lower()
        if isinstance(self.default, str):
            return f'"{self.default}"' if self.default == '' else self.default
        if isinstance(self.default, list):
            return '[' + ', '.join(f'"{v}"' if isinstance(v, str) else str(v)
                                   for v in self.default) + ']'
        return str(self.default)

    def shown_values(self) -> str:
        if self.options:
            return ' \\| '.join(self.options)
        if self.low is not None:
            shown = '{:,}' if self.kind is int else '{:g}'
            return f'[{shown.format(self.low)}, {shown.format(self.high)}]'
        return ''


def declare_parameters(node, spec: Sequence[Parameter], names: Sequence[str] = None,
                       defaults: Dict[str, Any] = None) -> SimpleNamespace:
    """
    Declare the parameters of `spec` (or those called `names`) on a node and check them.

    defaults gives FromCheckpoint parameters their value. Returns the values by name
    (`values.seed`), each checked (ValueError, one line), a number list as floats.
    """
    from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                    ParameterType)
    types = {bool: ParameterType.PARAMETER_BOOL, int: ParameterType.PARAMETER_INTEGER,
             float: ParameterType.PARAMETER_DOUBLE, str: ParameterType.PARAMETER_STRING}
    values = {}
    for p in spec:
        if names is not None and p.name not in names:
            continue
        default = defaults[p.name] if isinstance(p.default, FromCheckpoint) else p.default
        if p.kind is list:
            kind = (ParameterType.PARAMETER_DOUBLE_ARRAY if p.number_list
                    else ParameterType.PARAMETER_STRING_ARRAY)
        else:
            kind = types[p.kind]
        descriptor = ParameterDescriptor(name=p.name, type=kind, description=p.description,
                                         read_only=not p.runtime)
        if p.number_list:
            # declared with dynamic typing so that [0, -2] (integers) is taken too
            descriptor.dynamic_typing = True
            descriptor.additional_constraints = 'a list of numbers'
        if p.options:
            descriptor.additional_constraints = 'one of: ' + ', '.join(p.options)
        if p.low is not None and kind == ParameterType.PARAMETER_DOUBLE:
            descriptor.floating_point_range = [
                FloatingPointRange(from_value=float(p.low), to_value=float(p.high), step=0.0)]
        elif p.low is not None and kind == ParameterType.PARAMETER_INTEGER:
            descriptor.integer_range = [
                IntegerRange(from_value=int(p.low), to_value=int(p.high), step=1)]
        values[p.name] = p.check(node.declare_parameter(p.name, default, descriptor).value)
    return SimpleNamespace(**values)


# rclpy's own parameters of every node
RCLPY_PARAMETERS = ('use_sim_time', 'start_type_description_service')


def refuse_unknown_parameters(node, spec: Sequence[Parameter]) -> None:
    """
    Raise ValueError for a parameter given at start that this node does not have.

    A typo (`-p checkpoit:=...`) would otherwise be ignored in silence and the node fly its
    default. rclpy keeps what -p and parameter files gave this node in _parameter_overrides
    (no public accessor in Jazzy).
    """
    given = set(getattr(node, '_parameter_overrides', {}))
    unknown = sorted(given - {p.name for p in spec} - set(RCLPY_PARAMETERS))
    if unknown:
        raise ValueError(f"unknown parameter{'s' if len(unknown) > 1 else ''} "
                         f"{', '.join(unknown)}: {node.get_name()} has "
                         f"{', '.join(sorted(p.name for p in spec))}"[:400])


# rclpy's parameter services of every node (rclpy.parameter_service.ParameterService)
PARAMETER_SERVICES = ('describe_parameters', 'get_parameters', 'get_parameter_types',
                      'list_parameters', 'set_parameters', 'set_parameters_atomically')


class ParameterGuard:
    """
    Who may change a running node's parameters, and what they changed.

    Only the spec's run-time parameters change after start; every other parameter, rclpy's own
    `use_sim_time` included, is refused (counted in `refused`, a WARN naming it). Each accepted
    change is logged with its old and new value. check(parameters) may refuse a set as a whole
    (ValueError); apply(name, value) puts an accepted value to use.
    """

    def __init__(self, node, spec: Sequence[Parameter], check=None, apply=None):
        self.node = node
        self.runtime = {p.name for p in spec if p.runtime}
        self.check, self.apply = check, apply
        self.refused = 0
        self.old: Dict[str, Any] = {}
        refuse_unknown_parameters(node, spec)
        node.add_on_set_parameters_callback(self.on_set)
        node.add_post_set_parameters_callback(self.on_applied)
        self.guard_parameter_services()

    def guard_parameter_services(self) -> None:
        """
        Keep a malformed request to rclpy's parameter services from ending the node.

        rclpy builds each request's Parameter before any callback of ours runs, and raises
        out of the executor on what it cannot build (a ParameterValue of an unknown type, for
        one): the node would exit. Guarded here, not in rclpy: each parameter service's
        callback answers such a request with a refusal instead, counted in `refused`.
        """
        for service in self.node.services:
            if service.srv_name.rsplit('/', 1)[-1] in PARAMETER_SERVICES:
                service.callback = self.answer_safely(service.callback, service.srv_name)

    def answer_safely(self, callback, name: str):
        sets = name.endswith(('/set_parameters', '/set_parameters_atomically'))

        def answer(request, response):
            before = self.refused
            try:
                response = callback(request, response)
            except Exception as error:  # noqa: B902 -- whatever rclpy raised on a request
                return self.refusal(request, response, name, error)
            if sets:
                self.count_rclpy_refusals(response, self.refused - before)
            return response
        return answer

    def refusal(self, request, response, name: str, error: Exception):
        """Answer a request rclpy could not read with a refusal, counted."""
        from rcl_interfaces.msg import SetParametersResult
        self.refused += 1
        reason = f'malformed request: {error}'[:200]
        self.node.get_logger().warn(f'{name}: {reason} (refused, {self.refused} so far)',
                                    throttle_duration_sec=5.0)
        refused = SetParametersResult(successful=False, reason=reason)
        if name.endswith('/set_parameters'):        # one at a time: those before the bad one
            done = list(response.results)            # stand
            response.results = done + [refused] * (len(request.parameters) - len(done))
        elif name.endswith('/set_parameters_atomically'):
            response.result = refused
        return response                              # the other services: an empty answer

    def count_rclpy_refusals(self, response, counted: int) -> None:
        """
        Count and WARN the refusals rclpy made itself, before on_set ever ran.

        rclpy refuses a read-only parameter, one out of its range or of another type, and an
        undeclared one without calling on_set: they would go unseen.
        """
        results = list(getattr(response, 'results', None) or
                       ([response.result] if hasattr(response, 'result') else []))
        refused = [r.reason for r in results if not r.successful]
        uncounted = len(refused) - counted
        if uncounted > 0:
            self.refused += uncounted
            self.node.get_logger().warn(f"parameter change refused: {'; '.join(refused)}"[:300])

    def on_set(self, parameters):
        from rcl_interfaces.msg import SetParametersResult
        read_only = [p.name for p in parameters if p.name not in self.runtime]
        reason = None
        if read_only:
            allowed = ', '.join(sorted(self.runtime)) or 'none'
            reason = (f'{", ".join(read_only)}: read-only after start (run-time parameters of '
                      f'this node: {allowed})')
        elif self.check is not None:
            try:
                self.check(parameters)
            except ValueError as error:
                reason = str(error)
        if reason is not None:
            self.refused += 1
            self.node.get_logger().warn(f'parameter change refused: {reason}')
            return SetParametersResult(successful=False, reason=reason)
        self.old = {p.name: self.node.get_parameter(p.name).value for p in parameters}
        return SetParametersResult(successful=True)

    def on_applied(self, parameters) -> None:
        for p in parameters:
            if self.apply is not None:
                self.apply(p.name, p.value)
            self.node.get_logger().info(f'parameter {p.name}: {self.old.get(p.name)!r} -> '
                                        f'{p.value!r}')
