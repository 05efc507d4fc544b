"""Parameters of a node from the schema, and the scaffolding the four nodes share.

Parameters: `NodeParameters` declares every parameter of ``parameters.node_specs(node)``
(plus node-local extras) with a ``ParameterDescriptor`` (description, range, read-only),
reads the values back, validates them with ``parameters.validate_node_parameters`` and a
node's cross-parameter check, and installs a set-parameters callback that refuses invalid
changes with a reason sentence (the running value stays). The node works from the frozen
snapshot `NodeParameters.values`.

Scaffolding: the loop QoS (reliable, keep-last 1000, transient local), wall-clock (steady)
timers that keep running without /clock, the 1 Hz /diagnostics publisher (`Health`), and
`run_node`, the body of every console script's ``main``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
import math
import os
from types import MappingProxyType
from typing import Any

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import (
    PublisherEventCallbacks,
    QoSRequestedIncompatibleQoSInfo,
    SubscriptionEventCallbacks,
)
from rclpy.exceptions import (
    InvalidParameterTypeException,
    InvalidParameterValueException,
    ParameterException,
)
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.publisher import Publisher
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_policy_name_from_kind,
)
from rclpy.subscription import Subscription
from rclpy.time_source import TimeSource
from rclpy.timer import Timer

from puma_force_ros.core.control import Gains, check_routh
from puma_force_ros.errors import ConfigurationError, PumaForceError
from puma_force_ros.nodes.conversions import (
    MessageRejectedError,
    RejectionCounter,
    diagnostic_array_msg,
)
from puma_force_ros.parameters import ParameterSpec, node_specs, validate_node_parameters

__all__ = [
    'LOOP_QOS',
    'OPEN_BOUND',
    'Health',
    'LoopEndpoints',
    'NodeParameters',
    'Rejections',
    'descriptor',
    'routh_cross_check',
    'run_node',
    'steady_timer',
    'clock_subscription',
    'take_queued',
    'use_sim_time_by_default',
]

#: At most this many queued messages of one topic are taken per executor wake-up.
QUEUED_BATCH = 16

#: Stand-in for an open side of a floating-point range (rclpy needs finite bounds).
OPEN_BOUND = 1.0e300

#: Every topic of the control loop: nothing may be dropped, even when a reader lags.
#: Transient local: a reader that matches a writer late (discovery is not symmetric, so a
#: writer can see its reader before the reader sees it) still gets what was published, e.g.
#: the tick-0 answers at start-up. Volatile readers (ros2 topic echo) remain compatible.
LOOP_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1000,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)

_TYPES = {
    'bool': ParameterType.PARAMETER_BOOL,
    'int': ParameterType.PARAMETER_INTEGER,
    'float': ParameterType.PARAMETER_DOUBLE,
    'str': ParameterType.PARAMETER_STRING,
    'float_array': ParameterType.PARAMETER_DOUBLE_ARRAY,
    'str_array': ParameterType.PARAMETER_STRING_ARRAY,
}

CrossCheck = Callable[[Mapping[str, Any]], None]


def descriptor(spec: ParameterSpec) -> ParameterDescriptor:
    """The ``ParameterDescriptor`` of one schema entry."""
    kind = spec.kind
    text = spec.description
    if spec.choices is not None:
        text += f' One of {list(spec.choices)}.'
    if spec.length is not None:
        text += f' {spec.length} numbers.'
    d = ParameterDescriptor(
        name=spec.name,
        type=_TYPES[kind],
        description=text,
        read_only=spec.read_only,
    )
    if kind == 'float' and (spec.low is not None or spec.high is not None):
        low = -OPEN_BOUND if spec.low is None or math.isinf(spec.low) else float(spec.low)
        high = OPEN_BOUND if spec.high is None or math.isinf(spec.high) else float(spec.high)
        d.floating_point_range = [FloatingPointRange(from_value=low, to_value=high, step=0.0)]
    elif kind == 'int' and (spec.low is not None or spec.high is not None):
        low = -(2**63) if spec.low is None else int(spec.low)
        high = 2**63 - 1 if spec.high is None else int(spec.high)
        d.integer_range = [IntegerRange(from_value=low, to_value=high, step=1)]
    if spec.choices is not None:
        d.additional_constraints = f'one of {list(spec.choices)}'
    elif spec.length is not None:
        d.additional_constraints = f'exactly {spec.length} numbers'
    return d


def routh_cross_check(values: Mapping[str, Any]) -> None:
    """Refuse controller gains that violate Routh for the largest stated stiffness."""
    gains = Gains(values['gains.md'], values['gains.kv'], values['gains.kp'], values['gains.ki'])
    check_routh(gains, max(values['environment.stiffness_n_per_m']))


def _describe(name: str, value: Any) -> str:
    return f'{name} = {value!r}'


class NodeParameters:
    """Declare, read and validate a node's parameters; guard live changes.

    Parameters
    ----------
    node : Node
        The node to declare on.
    node_name : str
        Its name in the schema ('plant', 'controller', ...).
    extra_specs : iterable of ParameterSpec
        Node-local parameters that are not in the shared schema.
    cross_check : callable or None
        Called with the full value dict; raises ``ConfigurationError`` for an invalid
        combination (e.g. `routh_cross_check`).

    Raises
    ------
    ConfigurationError
        When a value given at start-up is missing its type, out of range or inconsistent,
        or a parameter file names a parameter the node does not declare.
    """

    def __init__(
        self,
        node: Node,
        node_name: str,
        extra_specs: Iterable[ParameterSpec] = (),
        cross_check: CrossCheck | None = None,
    ) -> None:
        self._node = node
        self._node_name = node_name
        self._schema_specs = {s.name: s for s in node_specs(node_name)}
        self._extra_specs = {s.name: s for s in extra_specs}
        self._specs = {**self._schema_specs, **self._extra_specs}
        self._cross_check = cross_check
        self._listeners: list[Callable[[dict[str, Any]], None]] = []
        for spec in self._specs.values():
            self._declare(spec)
        self._check_overrides()
        raw = {name: node.get_parameter(name).value for name in self._specs}
        self._values = self._validate(raw)
        self._installed = False

    @property
    def values(self) -> Mapping[str, Any]:
        """Read-only snapshot of the validated values in force."""
        return MappingProxyType(self._values)

    @property
    def specs(self) -> Mapping[str, ParameterSpec]:
        """Every declared spec by name."""
        return MappingProxyType(self._specs)

    def _declare(self, spec: ParameterSpec) -> None:
        default = list(spec.default) if isinstance(spec.default, list) else spec.default
        try:
            self._node.declare_parameter(spec.name, default, descriptor(spec))
        except InvalidParameterTypeException as exc:
            given = self._node._parameter_overrides.get(spec.name)
            shown = given.value if given is not None else '?'
            raise ConfigurationError(
                f'parameter {self._node_name}.{spec.name} = {shown!r} has the wrong type; '
                f'expected {spec.kind} (write floats with a decimal point, e.g. 1.0).'
            ) from exc
        except InvalidParameterValueException as exc:
            raise ConfigurationError(
                f'parameter {self._node_name}.{spec.name} refused at start-up: {exc}'
            ) from exc
        except ParameterException as exc:
            raise ConfigurationError(
                f'parameter {self._node_name}.{spec.name} cannot be declared: {exc}'
            ) from exc

    def _check_overrides(self) -> None:
        overrides = getattr(self._node, '_parameter_overrides', {})
        unknown = sorted(
            name
            for name in overrides
            if not self._node.has_parameter(name) and not name.startswith('qos_overrides.')
        )
        if unknown:
            raise ConfigurationError(
                f'node {self._node_name!r} has no parameter(s) {unknown}; check the spelling '
                'against config/defaults.yaml.'
            )

    def _validate(self, raw: Mapping[str, Any]) -> dict[str, Any]:
        schema_values = {k: v for k, v in raw.items() if k in self._schema_specs}
        out = validate_node_parameters(self._node_name, schema_values)
        for name, spec in self._extra_specs.items():
            out[name] = spec.check(raw[name], self._node_name)
        if self._cross_check is not None:
            self._cross_check(out)
        return out

    def on_change(self, listener: Callable[[dict[str, Any]], None]) -> None:
        """Call ``listener(changed)`` with {name: value} after each accepted change.

        Installs the validating set-parameters callbacks on first use.
        """
        self._listeners.append(listener)
        self.install()

    def install(self) -> None:
        """Install the validating on-set and the applying post-set callbacks (once)."""
        if self._installed:
            return
        self._node.add_on_set_parameters_callback(self._on_set)
        self._node.add_post_set_parameters_callback(self._post_set)
        self._installed = True

    def check_change(self, params: Iterable[Parameter]) -> str | None:
        """The reason a change would be refused, or None when it is acceptable."""
        proposed = dict(self._values)
        for p in params:
            if p.name not in self._specs:
                continue  # not ours (use_sim_time ...): rclpy's descriptors decide
            spec = self._specs[p.name]
            try:
                proposed[p.name] = spec.check(p.value, self._node_name)
            except ConfigurationError as exc:
                return f'{exc} The running value {self._values[p.name]!r} stays.'
        changed = ', '.join(_describe(p.name, p.value) for p in params if p.name in self._specs)
        try:
            if self._cross_check is not None:
                self._cross_check(proposed)
        except PumaForceError as exc:
            return f'setting {changed} refused: {exc} The running values stay.'
        return None

    def _on_set(self, params: list[Parameter]) -> SetParametersResult:
        reason = self.check_change(params)
        if reason is not None:
            self._node.get_logger().warning(reason)
            return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    def _post_set(self, params: list[Parameter]) -> None:
        changed: dict[str, Any] = {}
        for p in params:
            if p.name in self._specs:
                changed[p.name] = self._specs[p.name].check(p.value, self._node_name)
        if not changed:
            return
        self._values.update(changed)
        for listener in self._listeners:
            listener(changed)


class Rejections:
    """Counts rejected input messages per reason and logs them, throttled.

    Parameters
    ----------
    node : Node
        Whose logger to use.
    throttle_s : float
        At most one log line per this many seconds per reason.
    """

    def __init__(self, node: Node, throttle_s: float = 1.0) -> None:
        self._node = node
        self._throttle_s = throttle_s
        self.counter = RejectionCounter()

    def __call__(self, topic: str, exc: MessageRejectedError) -> None:
        """Count and log one rejected message of ``topic``."""
        self.counter.add(exc.reason)
        self._node.get_logger().warning(
            f'rejected a message on {topic} ({exc.reason}, {self.counter.counts[exc.reason]} '
            f'so far): {exc}',
            throttle_duration_sec=self._throttle_s,
        )

    def values(self) -> dict[str, int]:
        """{'rejected_total': n, 'rejected_<reason>': n, ...} for /diagnostics."""
        out = {'rejected_total': self.counter.total}
        out.update({f'rejected_{k}': v for k, v in self.counter.counts.items()})
        return out


class LoopEndpoints:
    """Creates a node's publishers and subscriptions with as few QoS event handlers as
    possible: every handler is one more entity the executor's wait set is rebuilt with on each
    wake-up.

    Publishers get none. Each subscription of the control loop keeps one, for a requested
    incompatible QoS: an incompatible publisher on a loop topic would silently stall the loop,
    so it is logged (as rclpy's default handler does) and counted (`values`, /diagnostics).
    The subscription side sees every publisher of the loop's topics; a reader that a loop
    writer cannot serve (e.g. ``ros2 topic echo`` with an incompatible profile) is reported by
    that reader's own tool.

    Parameters
    ----------
    node : Node
        The node to create the endpoints on.
    """

    def __init__(self, node: Node) -> None:
        self._node = node
        self.incompatible_qos = 0
        self._inputs: list[tuple[Subscription, Callable[[Any], None]]] = []

    def publisher(self, msg_type: type, topic: str, qos: QoSProfile | int = LOOP_QOS
                  ) -> Publisher:
        """A publisher without QoS event handlers."""
        return self._node.create_publisher(
            msg_type, topic, qos,
            event_callbacks=PublisherEventCallbacks(use_default_callbacks=False))

    def subscription(self, msg_type: type, topic: str, callback: Callable[[Any], None],
                     qos: QoSProfile = LOOP_QOS) -> Subscription:
        """A subscription whose only event handler reports an incompatible publisher."""
        def incompatible(event: QoSRequestedIncompatibleQoSInfo) -> None:
            self.incompatible_qos += 1
            policy = qos_policy_name_from_kind(event.last_policy_kind)
            self._node.get_logger().warning(
                f'a publisher on {topic} offers a QoS incompatible with this subscription '
                f'(last incompatible policy: {policy}); its messages do not arrive.')

        return self._node.create_subscription(
            msg_type, topic, callback, qos,
            event_callbacks=SubscriptionEventCallbacks(
                incompatible_qos=incompatible, use_default_callbacks=False))

    def inputs(self, specs: Iterable[tuple[type, str, Callable[[Any], None]]]
               ) -> list[Subscription]:
        """Subscribe the node's loop inputs, ``(msg_type, topic, handler)`` each.

        The callback of each runs ``handler`` on its message, then `take_queued`: whatever
        is already queued on the node's inputs and on its /clock (use_sim_time) is handled in
        the same executor wake-up instead of one wake-up per message.
        """
        specs = list(specs)
        subscriptions = [
            self.subscription(msg_type, topic, self._batched(handler))
            for msg_type, topic, handler in specs
        ]
        self._inputs.extend(
            (subscription, handler) for subscription, (_, _, handler) in zip(subscriptions, specs))
        return subscriptions

    def _batched(self, handler: Callable[[Any], None]) -> Callable[[Any], None]:
        def callback(msg: Any) -> None:
            take_clock(self._node)  # the present first: the stamp guards compare with it
            handler(msg)
            self.take_queued()
        return callback

    def take_queued(self, limit: int = QUEUED_BATCH) -> int:
        """Handle what is already queued on /clock (use_sim_time) and on each input (at most
        ``limit`` per topic) now; returns how many messages were taken."""
        taken = take_clock(self._node, limit)
        for subscription, handler in self._inputs:
            taken += take_queued(subscription, handler, limit)
        return taken

    def values(self) -> dict[str, int]:
        """{'incompatible_qos': n} for /diagnostics."""
        return {'incompatible_qos': self.incompatible_qos}


def take_queued(subscription: Subscription, callback: Callable[..., None],
                limit: int | None = None, *, raw: bool = False) -> int:
    """Call ``callback(msg)`` on each message already queued on ``subscription``, taken
    directly (no executor wake-up per message), at most ``limit``; returns how many.

    With ``raw`` the messages are taken serialized and the callback gets
    ``(bytes, message_info)``. The executor may still hold a ready event for a message taken
    here: its own take then comes back empty and it calls nothing.
    """
    taken = 0
    with subscription.handle:
        take = subscription.handle.take_message
        msg_type = subscription.msg_type
        while limit is None or taken < limit:
            result = take(msg_type, raw)
            if result is None:
                break
            if raw:
                callback(result[0], result[1])
            else:
                callback(result[0])
            taken += 1
    return taken


def clock_subscription(node: Node) -> Subscription | None:
    """The /clock subscription rclpy's ``TimeSource`` holds while use_sim_time is on, or None.

    Looked up on each call: the time source replaces it when use_sim_time changes.
    """
    for subscription in node.subscriptions:
        if isinstance(getattr(subscription.callback, '__self__', None), TimeSource):
            return subscription
    return None


def take_clock(node: Node, limit: int = QUEUED_BATCH) -> int:
    """Pass the /clock messages already queued to the node's time source now (so they need
    no executor wake-up of their own); returns how many."""
    subscription = clock_subscription(node)
    if subscription is None:
        return 0
    return take_queued(subscription, subscription.callback, limit)


def use_sim_time_by_default(node: Node) -> None:
    """Turn ``use_sim_time`` on (the plant's /clock) unless the launch set it explicitly."""
    if 'use_sim_time' not in getattr(node, '_parameter_overrides', {}):
        node.set_parameters([Parameter('use_sim_time', Parameter.Type.BOOL, True)])


def steady_timer(node: Node, period_s: float, callback: Callable[[], None]) -> Timer:
    """A timer on the wall (steady) clock: it runs whether or not /clock is published."""
    return node.create_timer(period_s, callback, clock=Clock(clock_type=ClockType.STEADY_TIME))


class Health:
    """Publishes the node's counters on /diagnostics at 1 Hz wall time.

    Parameters
    ----------
    node : Node
        The node.
    name : str
        The status is named '<name>: health'.
    values : callable
        Returns {key: value} of the counters at publication time.
    level : callable or None
        Returns (level byte, message) of the status; default OK.
    """

    def __init__(
        self,
        node: Node,
        name: str,
        values: Callable[[], Mapping[str, object]],
        level: Callable[[], tuple[bytes, str]] | None = None,
        period_s: float = 1.0,
    ) -> None:
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

        self._node = node
        self._name = name
        self._values = values
        self._level = level or (lambda: (DiagnosticStatus.OK, 'ok'))
        self.publisher = node.create_publisher(
            DiagnosticArray, '/diagnostics', 10,
            event_callbacks=PublisherEventCallbacks(use_default_callbacks=False))
        self.timer = steady_timer(node, period_s, self.publish)

    def publish(self) -> None:
        """Publish one DiagnosticArray now."""
        level, message = self._level()
        ns = self._node.get_clock().now().nanoseconds
        self.publisher.publish(
            diagnostic_array_msg(ns, self._name, self._values(), level, message)
        )


EXECUTOR_VARIABLE = 'PUMA_FORCE_ROS_EXECUTOR'
EXECUTORS = ('single', 'events')


def make_executor(kind: str | None = None, **kwargs: Any) -> Any:
    """The executor a node process spins: 'single' (rclpy's SingleThreadedExecutor) or
    'events' (rclpy's experimental, C++ EventsExecutor, several times faster here).

    ``kind`` defaults to the environment variable ``PUMA_FORCE_ROS_EXECUTOR``, else 'single'.
    """
    kind = kind or os.environ.get(EXECUTOR_VARIABLE, 'single')
    if kind == 'events':
        from rclpy.experimental import EventsExecutor

        return EventsExecutor(**kwargs)
    if kind != 'single':
        raise ConfigurationError(
            f'{EXECUTOR_VARIABLE} must be one of {list(EXECUTORS)}, got {kind!r}.'
        )
    return SingleThreadedExecutor(**kwargs)


def run_node(
    node_factory: Callable[[], Node],
    args: list[str] | None = None,
    done: Callable[[Any], int | None] | None = None,
) -> int:
    """Body of a node's ``main``: init, build, spin, shut down; returns the exit status.

    A configuration error at start-up is logged as one line and gives status 2 (no
    traceback); Ctrl-C and an external shutdown (SIGTERM) give 0; ``done(node)`` returning
    a status ends the spin with it (the plant's 'scenario complete' gives 0).
    """
    rclpy.init(args=args)
    node: Node | None = None
    try:
        try:
            node = node_factory()
        except PumaForceError as exc:
            rclpy.logging.get_logger('puma_force_ros').error(f'invalid configuration: {exc}')
            return 2
        executor = make_executor()
        executor.add_node(node)
        # SingleThreadedExecutor: no timeout, since with one it makes a new rcl timer and adds
        # it to the wait set on every wake-up; ``done`` changes only in callbacks, after which
        # spin_once returns, and a shutdown wakes the wait. The EventsExecutor needs one: its
        # spin_once() without a timeout never returns here (rclpy 9.1.2).
        timeout_s = None if isinstance(executor, SingleThreadedExecutor) else 0.1
        while rclpy.ok():
            status = done(node) if done is not None else None
            if status is not None:
                return status
            executor.spin_once(timeout_sec=timeout_s)
        return 0
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
