"""The graph contract: nodes, topics, signals and controller signals, as data.

ROS-free and dependency-free (frozen dataclasses and tuples, nothing imported from the
package but `errors`), so that the core, io/, the nodes and the launcher can all iterate the
same tables. Every other table of the graph derives from these: the launcher's start order
and restartable nodes, ``parameters.NODE_NAMES``, the monitor's subscriptions, the recorder's
contract topics, the offline MCAP writer and reader, report's needed topics, the simulator's
signal list and the message layer's ``TOPICS`` / ``CONTROLLER_SIGNALS``.

Topic names are written relative (``'joint_states'``); only ``/clock`` and ``/diagnostics``,
whose names ROS fixes, are absolute. `ros_name` gives the name the nodes use: the relative
name, which the node's namespace resolves (``bringup --namespace robot1`` starts every node
with ``-r __ns:=/robot1 -r /clock:=/robot1/clock``, so the whole graph, its clock included,
moves). `resolve` gives the fully-qualified name in a namespace, the name a log holds
(``'/joint_states'`` in the root namespace, ``'/robot1/joint_states'`` in ``robot1``).

Adding a node: one `NodeSpec` row in `NODES` and a `TopicSpec` row per topic it publishes
(plus its module and its parameter schema; setup.py reads its console script from here).
Adding a controller signal: one `ControllerSignal` row in `CONTROLLER_SIGNAL_SPECS` (plus the
field of ``ControllerOutput`` and the line of ``core.simulator.simulate`` that records it).
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = [
    'CONTROLLER_SIGNAL_SPECS',
    'GLOBAL_TOPICS',
    'LOOP_INPUTS',
    'NODES',
    'QOS_CLASSES',
    'SIGNALS',
    'TOPIC_SPECS',
    'ControllerSignal',
    'NodeSpec',
    'SignalSpec',
    'TopicSpec',
    'carrier',
    'consumers',
    'topic_in',
    'controller_signals',
    'loop_inputs',
    'node',
    'node_names',
    'normalize_namespace',
    'resolve',
    'ros_name',
    'start_order',
    'tick_topics',
    'topic',
    'topic_types',
]


@dataclass(frozen=True)
class NodeSpec:
    """One node of the graph.

    Attributes
    ----------
    name : str
        Node name (also its parameter section and console script).
    module : str
        Python module run as ``python -m <module>``.
    start_order : int
        The launcher starts the nodes by increasing order.
    restartable : bool
        Whether ``bringup --restart`` may restart it when it dies.
    launched : bool
        Whether the launcher starts it by default (``--no-record`` leaves out the recorder
        only: it is the one node of the graph that is optional).
    in_loop : bool
        Part of the control loop: its parameters build the scenario.
    """

    name: str
    module: str
    start_order: int
    restartable: bool
    launched: bool = True
    in_loop: bool = True


@dataclass(frozen=True)
class SignalSpec:
    """One recorded signal of a run (a key of ``SimulationResult.signals``).

    Attributes
    ----------
    name : str
        Signal name.
    shape : tuple of int
        Shape of one sample: (3,) or () for a scalar.
    unit : str
        SI unit of the samples.
    derived_from : str or None
        For a signal no topic carries: the (relative) topic it is computed from.
    """

    name: str
    shape: tuple[int, ...]
    unit: str
    derived_from: str | None = None


@dataclass(frozen=True)
class TopicSpec:
    """One topic of the graph.

    Attributes
    ----------
    name : str
        Relative name ('joint_states'), absolute only where ROS fixes it ('/clock').
    type_name : str
        Message type, 'pkg/msg/Type'.
    publisher : str
        The node that publishes it (``'*'``: every node).
    per_tick : bool
        One message per control tick (a tick topic), in the order of a lockstep tick.
    qos : str
        QoS class, one of `QOS_CLASSES` (mapped to a profile by the nodes).
    signals : tuple of str
        The `SIGNALS` it carries, in the message's order.
    """

    name: str
    type_name: str
    publisher: str
    per_tick: bool
    qos: str
    signals: tuple[str, ...] = ()

    @property
    def ros_name(self) -> str:
        """The name the nodes publish it under (`ros_name`: relative, or ROS's absolute)."""
        return ros_name(self.name)

    @property
    def full_name(self) -> str:
        """Its fully-qualified name in the root namespace (`resolve`), as a log holds it."""
        return resolve(self.name)


@dataclass(frozen=True)
class ControllerSignal:
    """An internal signal of the controller published on its own topic.

    Attributes
    ----------
    field : str
        Attribute of ``core.control.ControllerOutput`` (also the `SIGNALS` name), shape (3,).
    topic : str
        Relative topic name.
    unit : str
        SI unit of the samples.
    """

    field: str
    topic: str
    unit: str


#: QoS classes of the topics: 'loop' (reliable, volatile, keep-last 1000: nothing of the
#: control loop may be lost, and no message of it outlives the moment it was published, so no
#: history of one run reaches a reader of the next; start-up is made safe by matching checks,
#: not by history, and ``ros2 topic pub`` defaults are compatible), 'diagnostics' (rclpy's
#: default depth 10), 'view' (reliable, volatile, depth 10: frames for viewers), 'latched'
#: (reliable, transient local, depth 1: one message a late joiner still gets, e.g. the robot
#: description; never a loop input).
QOS_CLASSES: tuple[str, ...] = ('loop', 'diagnostics', 'view', 'latched')

NODES: tuple[NodeSpec, ...] = (
    NodeSpec('plant', 'puma_force_ros.nodes.plant_node', 5, restartable=False),
    NodeSpec('ft_sensor', 'puma_force_ros.nodes.ft_sensor_node', 2, restartable=True),
    NodeSpec('trajectory', 'puma_force_ros.nodes.trajectory_node', 3, restartable=False),
    NodeSpec('controller', 'puma_force_ros.nodes.controller_node', 4, restartable=False),
    # First, so that it sees the first tick; the plant (which drives the ticks) last.
    NodeSpec('recorder', 'puma_force_ros.nodes.recorder_node', 0, restartable=True,
             in_loop=False),
    # The 3D view: listens to the loop at its own rate, never part of it.
    NodeSpec('visualization', 'puma_force_ros.nodes.visualization_node', 1, restartable=True,
             in_loop=False),
)

#: The controller's internal signals, each on its own Vector3Stamped topic.
CONTROLLER_SIGNAL_SPECS: tuple[ControllerSignal, ...] = (
    ControllerSignal('x', 'controller/position', 'm'),
    ControllerSignal('x_c', 'controller/position_command', 'm'),
    ControllerSignal('dx', 'controller/force_offset', 'm'),
    ControllerSignal('force_error', 'controller/force_error', 'N'),
    ControllerSignal('v', 'controller/disturbance', 'N'),
    ControllerSignal('phi', 'controller/compensation', 'N'),
    ControllerSignal('weight_norms', 'controller/network_weights', '1'),
)

#: Every signal of a run: name, shape per sample, unit, and for those no topic carries the
#: topic they are computed from; the controller signals follow from the table above.
SIGNALS: tuple[SignalSpec, ...] = (
    SignalSpec('q', (3,), 'rad'),
    SignalSpec('qd', (3,), 'rad/s'),
    SignalSpec('tau', (3,), 'N m', derived_from='effort_controller/commands'),
    SignalSpec('tau_command', (3,), 'N m'),
    SignalSpec('xd', (3,), 'm/s', derived_from='joint_states'),
    SignalSpec('x_d', (3,), 'm'),
    SignalSpec('xd_d', (3,), 'm/s'),
    SignalSpec('xdd_d', (3,), 'm/s^2'),
    SignalSpec('f_e', (3,), 'N'),
    SignalSpec('f_meas', (3,), 'N'),
    SignalSpec('f_d', (3,), 'N'),
    SignalSpec('normal', (3,), '1', derived_from='joint_states'),
    SignalSpec('stiffness', (), 'N/m', derived_from='joint_states'),
    SignalSpec('penetration', (), 'm', derived_from='joint_states'),
    *(SignalSpec(c.field, (3,), c.unit) for c in CONTROLLER_SIGNAL_SPECS),
)

_VECTOR3_STAMPED = 'geometry_msgs/msg/Vector3Stamped'
_WRENCH_STAMPED = 'geometry_msgs/msg/WrenchStamped'

#: Every topic, tick topics in the order of one lockstep tick.
TOPIC_SPECS: tuple[TopicSpec, ...] = (
    TopicSpec('/clock', 'rosgraph_msgs/msg/Clock', 'plant', True, 'loop'),
    TopicSpec('joint_states', 'sensor_msgs/msg/JointState', 'plant', True, 'loop',
              ('q', 'qd')),
    TopicSpec('contact/wrench', _WRENCH_STAMPED, 'plant', True, 'loop', ('f_e',)),
    TopicSpec('ft_sensor/wrench', _WRENCH_STAMPED, 'ft_sensor', True, 'loop', ('f_meas',)),
    TopicSpec('reference/trajectory', 'trajectory_msgs/msg/MultiDOFJointTrajectory',
              'trajectory', True, 'loop', ('x_d', 'xd_d', 'xdd_d')),
    TopicSpec('reference/wrench', _WRENCH_STAMPED, 'trajectory', True, 'loop', ('f_d',)),
    TopicSpec('effort_controller/commands', 'std_msgs/msg/Float64MultiArray', 'controller',
              True, 'loop', ('tau_command',)),
    *(TopicSpec(s.topic, _VECTOR3_STAMPED, 'controller', True, 'loop', (s.field,))
      for s in CONTROLLER_SIGNAL_SPECS),
    TopicSpec('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray', '*', False,
              'diagnostics'),
    # The plant's run state (matched, stalled, complete, diverged), one message per change;
    # 'loop' QoS: the plant waits for its status subscribers before the first state.
    TopicSpec('plant/status', 'diagnostic_msgs/msg/DiagnosticStatus', 'plant', False, 'loop'),
    TopicSpec('visualization/markers', 'visualization_msgs/msg/MarkerArray', 'visualization',
              False, 'view'),
    TopicSpec('robot_description', 'std_msgs/msg/String', 'visualization', False, 'latched'),
)


#: Absolute names the graph keeps in every namespace (ROS fixes them; the graph's clock is
#: remapped into the namespace instead, see `resolve`).
GLOBAL_TOPICS: tuple[str, ...] = ('/diagnostics', '/parameter_events', '/rosout')


#: The loop inputs of each node: the topics whose messages drive its ticks. Each is accepted
#: only from the topic's publisher node of this graph (the nodes check the publisher's GID).
LOOP_INPUTS: dict[str, tuple[str, ...]] = {
    'plant': ('effort_controller/commands',),
    'ft_sensor': ('contact/wrench',),
    'trajectory': ('/clock',),
    'controller': ('joint_states', 'ft_sensor/wrench', 'reference/trajectory',
                   'reference/wrench'),
}


def loop_inputs(node_name: str) -> tuple[TopicSpec, ...]:
    """The `TopicSpec` of each loop input of a node (none for a node outside the loop)."""
    return tuple(topic(name) for name in LOOP_INPUTS.get(node_name, ()))


def topic_in(name: str, namespace: str = '/') -> TopicSpec:
    """The `TopicSpec` of a topic named as a node in ``namespace`` sees it (fully qualified,
    e.g. '/robot1/joint_states'), or relative, or as `ros_name` gives it.

    Raises
    ------
    KeyError
        If the graph has no such topic.
    """
    if name in _BY_NAME:
        return _BY_NAME[name]
    for spec in TOPIC_SPECS:
        if resolve(spec.name, namespace) == name:
            return spec
    return topic(name)  # raises the KeyError that names the topic


def consumers(name: str) -> tuple[str, ...]:
    """The nodes that take topic ``name`` (relative or ROS name) as a loop input."""
    spec = topic(name)
    return tuple(n for n, inputs in LOOP_INPUTS.items() if spec.name in inputs)


def ros_name(name: str) -> str:
    """The ROS name of a graph topic as the nodes use it: relative (resolved in the node's
    namespace), absolute only where ROS fixes it (``/clock``, ``/diagnostics``)."""
    return name if name.startswith('/') else name.lstrip('~')


def normalize_namespace(namespace: str | None) -> str:
    """``'robot1'``, ``'/robot1/'`` ... -> ``'/robot1'``; empty or None -> ``'/'``.

    Raises
    ------
    ValueError
        If a token of the namespace is not a valid ROS name token (letters, digits and
        underscores, not starting with a digit).
    """
    tokens = [t for t in (namespace or '').split('/') if t]
    for t in tokens:
        if not (t.replace('_', 'a').isalnum() and t.isascii() and not t[0].isdigit()):
            raise ValueError(
                f'namespace {namespace!r}: {t!r} is not a valid ROS name token (use letters, '
                'digits and underscores, not starting with a digit).')
    return '/' + '/'.join(tokens)


def resolve(name: str, namespace: str | None = '/') -> str:
    """The fully-qualified name of a graph topic in ``namespace`` (the name a log holds).

    Relative names and the graph's ``/clock`` (remapped into the namespace by the launcher)
    are prefixed with the namespace; `GLOBAL_TOPICS` stay as they are.
    """
    ns = normalize_namespace(namespace)
    if name in GLOBAL_TOPICS or (name.startswith('/') and name != '/clock'):
        return name
    base = name.lstrip('/')
    return f'/{base}' if ns == '/' else f'{ns}/{base}'


#: Every topic by its relative, its ROS and its fully-qualified (root namespace) name.
_BY_NAME: dict[str, TopicSpec] = {
    **{t.name: t for t in TOPIC_SPECS}, **{resolve(t.name): t for t in TOPIC_SPECS}}


def topic(name: str) -> TopicSpec:
    """The `TopicSpec` of a topic, given relative, as `ros_name` or `resolve` gives it.

    Raises
    ------
    KeyError
        If the graph has no such topic.
    """
    try:
        return _BY_NAME[name]
    except KeyError:
        raise KeyError(
            f'the graph has no topic {name!r}; see puma_force_ros.graph.TOPIC_SPECS.'
        ) from None


def node(name: str) -> NodeSpec:
    """The `NodeSpec` of a node.

    Raises
    ------
    KeyError
        If the graph has no such node.
    """
    for spec in NODES:
        if spec.name == name:
            return spec
    raise KeyError(f'the graph has no node {name!r}; known nodes: {list(node_names())}.')


def node_names(*, in_loop: bool | None = None) -> tuple[str, ...]:
    """Node names in `NODES` order (only those with ``in_loop`` equal to it, when given)."""
    return tuple(n.name for n in NODES if in_loop is None or n.in_loop == in_loop)


def start_order() -> tuple[str, ...]:
    """Node names in the order the launcher starts them."""
    return tuple(n.name for n in sorted(NODES, key=lambda n: n.start_order))


def tick_topics() -> tuple[TopicSpec, ...]:
    """The topics carrying one message per tick, in the order of one lockstep tick."""
    return tuple(t for t in TOPIC_SPECS if t.per_tick)


def topic_types(namespace: str | None = '/') -> dict[str, str]:
    """{fully-qualified name in ``namespace`` (`resolve`): message type} of every topic."""
    return {resolve(t.name, namespace): t.type_name for t in TOPIC_SPECS}


def controller_signals() -> dict[str, str]:
    """{fully-qualified name of the topic: field of ``ControllerOutput``} of the controller
    signals."""
    return {resolve(s.topic): s.field for s in CONTROLLER_SIGNAL_SPECS}


def carrier(signal: str) -> TopicSpec:
    """The topic a signal comes from: the one carrying it, else the one it is derived from.

    Raises
    ------
    KeyError
        If no topic carries the signal and it is not derived.
    """
    for spec in TOPIC_SPECS:
        if signal in spec.signals:
            return spec
    for s in SIGNALS:
        if s.name == signal and s.derived_from is not None:
            return topic(s.derived_from)
    raise KeyError(f'no topic carries signal {signal!r}; see puma_force_ros.graph.SIGNALS.')
