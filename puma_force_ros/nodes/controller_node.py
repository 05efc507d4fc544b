"""The controller node: the force/position law of the paper, one step per control tick.

Topics
------
Subscribes ``/joint_states`` (q [rad], qd [rad/s]), ``/ft_sensor/wrench`` (measured F_e [N]),
``/reference/trajectory`` and ``/reference/wrench`` (X_d, Xdot_d, Xddot_d, F_d), all stamped
t_k. Publishes ``/effort_controller/commands`` (std_msgs/Float64MultiArray, tau [N m]), the
signals ``/controller/position`` (X), ``position_command`` (X_c), ``force_offset`` (dX),
``force_error`` (F_d - F_e), ``disturbance`` (v), ``compensation`` (phi),
``network_weights`` (norms of W1, W2, biases), each geometry_msgs/Vector3Stamped stamped t_k,
and ``/diagnostics`` (1 Hz wall).

Inputs are buffered by stamp. When all four inputs of tick k are present the core
``ForcePositionController.step`` runs once and its command and signals are published;
ticks older than the last one computed are dropped. Every input is validated (finite, lengths,
joint names, frame, stamps on the tick grid, not repeated, not older than the last accepted,
not far ahead); rejections are counted per reason.

Stale inputs: when the newest joint state is more than ``stale_ticks`` ahead of the last tick
computed (an input stopped arriving or keeps being rejected) the controller stops publishing
commands, so the plant's zero-order hold and then its command watchdog take over (it brakes);
this is logged and counted (``stale_trips``). When a complete tick arrives again the
controller resumes from its kept state (``resumes``).

Parameters
----------
The shared ones and ``kind``, ``gains.*`` (live, Routh-checked against the largest
``environment.stiffness_n_per_m``), ``network.learning_rate``, ``network.momentum`` (live),
the rest read-only (see config/defaults.yaml). The input subscriptions are created once the
command topic has a subscriber (the plant), so the plant's graph check covers the path.
"""

from __future__ import annotations

from typing import Any

from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import Vector3Stamped, WrenchStamped
import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import MultiDOFJointTrajectory

from puma_force_ros.core.control import ForcePositionController, Gains
from puma_force_ros.core.scenario import build_controller_config
from puma_force_ros.nodes.conversions import (
    CONTROLLER_SIGNALS,
    MessageRejectedError,
    StampGuard,
    command_msg,
    controller_signal_msgs,
    joint_state_arrays,
    reference_sample,
    stamp_ns,
    wrench_force,
)
from puma_force_ros.nodes.endpoints import LoopEndpoints
from puma_force_ros.nodes.node_parameters import (
    NodeParameters,
    routh_cross_check,
    use_sim_time_by_default,
)
from puma_force_ros.nodes.runtime import (
    Health,
    Rejections,
    run_node,
    steady_timer,
)

__all__ = ['ControllerNode', 'main']

#: How far ahead of the node's present a stamp may lie [ns].
FUTURE_HORIZON_NS = 1_000_000_000
_GAINS = ('gains.md', 'gains.kv', 'gains.kp', 'gains.ki')
_INPUTS = ('joint_states', 'force', 'trajectory', 'reference_wrench')


class ControllerNode(Node):
    """Buffers tick-k inputs, steps the control law once per tick (see the module docstring)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('controller', **kwargs)
        use_sim_time_by_default(self)
        self.params = NodeParameters(self, 'controller', cross_check=routh_cross_check)
        values = self.params.values
        self._period_s = values['control_period_s']
        self._stale_ticks = values['stale_ticks']
        self.controller = ForcePositionController(build_controller_config(values))
        self.params.on_change(self._on_parameters_changed)
        self.rejections = Rejections(self)
        self.input_guards = {
            name: StampGuard(self._period_s, FUTURE_HORIZON_NS, name) for name in _INPUTS
        }
        # tick -> input of that tick
        self._joint: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._force: dict[int, np.ndarray] = {}
        self._trajectory: dict[int, MultiDOFJointTrajectory] = {}
        self._reference_wrench: dict[int, WrenchStamped] = {}
        self.last_tick: int | None = None
        self.steps = 0
        self.stale = False
        self.stale_trips = 0
        self.resumes = 0
        self.dropped_ticks = 0
        self.gain_updates = 0
        self.resets = 0
        self.endpoints = LoopEndpoints(self)
        self.command_publisher = self.endpoints.publisher(
            Float64MultiArray, '/effort_controller/commands'
        )
        self.signal_publishers = {
            topic: self.endpoints.publisher(Vector3Stamped, topic)
            for topic in CONTROLLER_SIGNALS
        }
        self.input_subscriptions: list[Any] = []
        # refilled and published every tick (publishing serializes them at once)
        self._command: Float64MultiArray | None = None
        self._signals: dict[str, Vector3Stamped] | None = None
        self._gate = steady_timer(self, 0.02, self._open_when_matched)
        self.health = Health(self, 'controller', self._health_values, self._health_level)

    def reset(self) -> None:
        """Start afresh (a new run): forget buffered inputs and stamps, reset the law."""
        for guard in self.input_guards.values():
            guard.reset()
        for buffer in (self._joint, self._force, self._trajectory, self._reference_wrench):
            buffer.clear()
        self.last_tick = None
        self.stale = False
        self.controller.reset()
        self.resets += 1

    # ------------------------------------------------------------------ graph

    def _open_when_matched(self) -> None:
        if self.command_publisher.get_subscription_count() < 1:
            return
        self._gate.cancel()
        inputs = (
            (JointState, '/joint_states', self.on_joint_states),
            (WrenchStamped, '/ft_sensor/wrench', self.on_force),
            (MultiDOFJointTrajectory, '/reference/trajectory', self.on_trajectory),
            (WrenchStamped, '/reference/wrench', self.on_reference_wrench),
        )
        # one wake-up handles every input already queued (see LoopEndpoints.inputs)
        self.input_subscriptions = self.endpoints.inputs(inputs)

    # ------------------------------------------------------------------ inputs

    def _admit(self, name: str, topic: str, msg: Any) -> int | None:
        """Stamp check of one input; the tick index, or None when rejected."""
        try:
            ns = stamp_ns(msg)
            k = self.input_guards[name].check(ns, self.get_clock().now().nanoseconds)
        except MessageRejectedError as exc:
            self.rejections(topic, exc)
            return None
        if self.last_tick is not None and k <= self.last_tick:
            self.rejections(topic, MessageRejectedError(
                'past_stamp', f'tick {k} was already computed (last tick {self.last_tick}).'))
            return None
        return k

    def on_joint_states(self, msg: JointState) -> None:
        """Buffer tick k's joint state."""
        k = self._admit('joint_states', '/joint_states', msg)
        if k is None:
            return
        try:
            q, qd, _ = joint_state_arrays(msg)
        except MessageRejectedError as exc:
            self.rejections('/joint_states', exc)
            return
        self.input_guards['joint_states'].accept(stamp_ns(msg))
        self._joint[k] = (q, qd)
        self._check_stale(k)
        self._try_step(k)

    def on_force(self, msg: WrenchStamped) -> None:
        """Buffer tick k's measured force."""
        k = self._admit('force', '/ft_sensor/wrench', msg)
        if k is None:
            return
        try:
            force = wrench_force(msg)
        except MessageRejectedError as exc:
            self.rejections('/ft_sensor/wrench', exc)
            return
        self.input_guards['force'].accept(stamp_ns(msg))
        self._force[k] = force
        self._try_step(k)

    def on_trajectory(self, msg: MultiDOFJointTrajectory) -> None:
        """Buffer tick k's reference trajectory (validated with its wrench)."""
        k = self._admit('trajectory', '/reference/trajectory', msg)
        if k is None:
            return
        self.input_guards['trajectory'].accept(stamp_ns(msg))
        self._trajectory[k] = msg
        self._try_step(k)

    def on_reference_wrench(self, msg: WrenchStamped) -> None:
        """Buffer tick k's desired force (validated with its trajectory)."""
        k = self._admit('reference_wrench', '/reference/wrench', msg)
        if k is None:
            return
        self.input_guards['reference_wrench'].accept(stamp_ns(msg))
        self._reference_wrench[k] = msg
        self._try_step(k)

    # ------------------------------------------------------------------ tick

    def _try_step(self, k: int) -> None:
        if not (k in self._joint and k in self._force and k in self._trajectory
                and k in self._reference_wrench):
            return
        q, qd = self._joint[k]
        force = self._force[k]
        trajectory, wrench = self._trajectory[k], self._reference_wrench[k]
        self._drop_through(k)
        try:
            reference = reference_sample(trajectory, wrench, self._period_s)
        except MessageRejectedError as exc:
            self.rejections('/reference/trajectory', exc)
            return
        if self.stale:
            # the acceleration estimate would difference across the missing ticks
            self.controller.reset_estimates()
        output = self.controller.step(q, qd, force, reference)
        if not all(np.isfinite(getattr(output, name)).all()
                   for name in ('tau', *CONTROLLER_SIGNALS.values())):
            # Bounded finite inputs and valid gains should never get here; if they do, the
            # law's state is suspect: start it afresh and publish nothing for this tick.
            self.controller.reset()
            self.resets += 1
            self.get_logger().error(
                f'the control law produced a non-finite output at tick {k}; not published, '
                f'controller reset ({self.resets} so far).',
                throttle_duration_sec=1.0,
            )
            return
        self.steps += 1
        if self.stale:
            self.stale = False
            self.resumes += 1
            self.get_logger().info(f'all inputs present again at tick {k}; commands resume.')
        ns = stamp_ns(trajectory)
        self._command = command_msg(output.tau, out=self._command)
        self.command_publisher.publish(self._command)
        self._signals = controller_signal_msgs(ns, output, out=self._signals)
        for topic, signal in self._signals.items():
            self.signal_publishers[topic].publish(signal)

    def _drop_through(self, k: int) -> None:
        """Forget every buffered input of ticks <= k (k is computed now)."""
        if self.last_tick is not None and k > self.last_tick + 1:
            self.dropped_ticks += k - self.last_tick - 1
        self.last_tick = k
        for buffer in (self._joint, self._force, self._trajectory, self._reference_wrench):
            for old in [t for t in buffer if t <= k]:
                del buffer[old]

    def _check_stale(self, newest: int) -> None:
        last = -1 if self.last_tick is None else self.last_tick
        if newest - last <= self._stale_ticks:
            return
        # Buffers must not grow without bound while an input is missing.
        for buffer in (self._joint, self._force, self._trajectory, self._reference_wrench):
            for old in [t for t in buffer if t < newest - self._stale_ticks]:
                del buffer[old]
        if not self.stale:
            self.stale = True
            self.stale_trips += 1
            missing = [
                name for name, buffer in zip(
                    ('/ft_sensor/wrench', '/reference/trajectory', '/reference/wrench'),
                    (self._force, self._trajectory, self._reference_wrench))
                if newest not in buffer
            ]
            self.get_logger().error(
                f'inputs stale: joint state of tick {newest} but the last complete tick is '
                f'{last} (> stale_ticks = {self._stale_ticks}); missing {missing}. '
                'Commands stop until all inputs arrive again (the plant holds, then brakes).'
            )

    # ------------------------------------------------------------------ parameters

    def _on_parameters_changed(self, changed: dict[str, Any]) -> None:
        values = self.params.values
        if any(name in changed for name in _GAINS):
            self.controller.set_gains(Gains(*(values[name] for name in _GAINS)))
            self.gain_updates += 1
        network = self.controller.network
        if network is not None and (
            'network.learning_rate' in changed or 'network.momentum' in changed
        ):
            network.set_rates(values['network.learning_rate'], values['network.momentum'])
        if 'stale_ticks' in changed:
            self._stale_ticks = values['stale_ticks']
        self.get_logger().info(f'parameters changed live: {changed}')

    # ------------------------------------------------------------------ health

    def _health_values(self) -> dict[str, object]:
        return {
            'steps': self.steps,
            'last_tick': -1 if self.last_tick is None else self.last_tick,
            'stale': self.stale,
            'stale_trips': self.stale_trips,
            'resumes': self.resumes,
            'dropped_ticks': self.dropped_ticks,
            'gain_updates': self.gain_updates,
            'resets': self.resets,
            **self.rejections.values(),
            **self.endpoints.values(),
        }

    def _health_level(self) -> tuple[bytes, str]:
        if self.stale:
            return DiagnosticStatus.WARN, 'inputs stale: commands stopped'
        return DiagnosticStatus.OK, 'ok'


def main(args: list[str] | None = None) -> int:
    """Console script ``controller``."""
    return run_node(ControllerNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
