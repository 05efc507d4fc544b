"""Message <-> numpy conversions and input guards for every topic of docs/interfaces.md.

Pure functions: no node, no clock, no rclpy context. Builders (``*_msg``) take a stamp in
integer nanoseconds of simulated time and numpy arrays in SI units (REP-103), frame
``base_link``; given ``out`` (a message the same builder made before) they refill it instead
of making a new one, as a node publishing every tick does (publishing serializes the message
at once, and building a message costs more than the publication). Readers (``*_arrays``,
``*_force``, ...) validate what they read and raise `MessageRejectedError` with a short
``reason`` key (counted by the nodes) and a sentence naming the offending values. Nothing
non-finite ever leaves a reader.

Stamps: tick k of a run with control period T_e [s] is stamped ``tick_ns(k, T_e)``;
``tick_index`` maps a stamp back to k and refuses stamps off the tick grid, so every node
recovers t_k = k T_e exactly as the offline simulator computes it.

`TOPICS` lists the graph: {topic: 'pkg/msg/Type'}.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
import importlib
import math

from builtin_interfaces.msg import Duration, Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import (
    Quaternion,
    Transform,
    Twist,
    Vector3,
    Vector3Stamped,
    WrenchStamped,
)
import numpy as np
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, Header, MultiArrayDimension
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

from puma_force_ros.core.control import ControllerOutput
from puma_force_ros.core.reference import ReferenceSample
from puma_force_ros.errors import MessageRejectedError

__all__ = [
    'BASE_FRAME',
    'CONTROLLER_SIGNALS',
    'MAX_ABS',
    'JOINT_NAMES',
    'REFERENCE_JOINT',
    'REJECTION_REASONS',
    'TOPICS',
    'MessageRejectedError',
    'RejectionCounter',
    'StampGuard',
    'clock_msg',
    'clock_ns',
    'command_array',
    'command_msg',
    'controller_signal_msgs',
    'diagnostic_array_msg',
    'finite_vector3',
    'joint_state_arrays',
    'joint_state_msg',
    'message_class',
    'ns_to_stamp',
    'reference_msgs',
    'reference_sample',
    'stamp_ns',
    'stamp_to_ns',
    'tick_index',
    'tick_ns',
    'vector3_array',
    'vector3_msg',
    'wrench_force',
    'wrench_msg',
]

BASE_FRAME = 'base_link'
JOINT_NAMES: tuple[str, str, str] = ('joint_1', 'joint_2', 'joint_3')
REFERENCE_JOINT = 'wrist_center'
COMMAND_LABEL = 'joints'

#: Every topic of the graph and its type.
TOPICS: dict[str, str] = {
    '/clock': 'rosgraph_msgs/msg/Clock',
    '/joint_states': 'sensor_msgs/msg/JointState',
    '/contact/wrench': 'geometry_msgs/msg/WrenchStamped',
    '/ft_sensor/wrench': 'geometry_msgs/msg/WrenchStamped',
    '/reference/trajectory': 'trajectory_msgs/msg/MultiDOFJointTrajectory',
    '/reference/wrench': 'geometry_msgs/msg/WrenchStamped',
    '/effort_controller/commands': 'std_msgs/msg/Float64MultiArray',
    '/controller/position': 'geometry_msgs/msg/Vector3Stamped',
    '/controller/position_command': 'geometry_msgs/msg/Vector3Stamped',
    '/controller/force_offset': 'geometry_msgs/msg/Vector3Stamped',
    '/controller/force_error': 'geometry_msgs/msg/Vector3Stamped',
    '/controller/disturbance': 'geometry_msgs/msg/Vector3Stamped',
    '/controller/compensation': 'geometry_msgs/msg/Vector3Stamped',
    '/controller/network_weights': 'geometry_msgs/msg/Vector3Stamped',
    '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
}

#: Controller signal topic -> attribute of `ControllerOutput` it carries.
CONTROLLER_SIGNALS: dict[str, str] = {
    '/controller/position': 'x',
    '/controller/position_command': 'x_c',
    '/controller/force_offset': 'dx',
    '/controller/force_error': 'force_error',
    '/controller/disturbance': 'v',
    '/controller/compensation': 'phi',
    '/controller/network_weights': 'weight_norms',
}

#: Reason keys of `MessageRejectedError` (the counters the nodes report on /diagnostics).
REJECTION_REASONS: tuple[str, ...] = (
    'non_finite',
    'out_of_bounds',
    'wrong_length',
    'wrong_names',
    'wrong_frame',
    'bad_stamp',
    'off_grid_stamp',
    'duplicate_stamp',
    'past_stamp',
    'future_stamp',
    'mismatched_stamps',
)

_NS = 1_000_000_000

#: Largest magnitude any input component may have: beyond it a value is a fault, not a
#: measurement, and would overflow the control law's state (SI units: rad, N, m, N m).
MAX_ABS = 1.0e9


def message_class(type_name: str) -> type:
    """The Python class of a message type 'pkg/msg/Type' (e.g. a value of `TOPICS`)."""
    package, kind, name = type_name.split('/')
    return getattr(importlib.import_module(f'{package}.{kind}'), name)


# --------------------------------------------------------------------------- stamps


def ns_to_stamp(ns: int) -> Time:
    """``builtin_interfaces/Time`` of ``ns`` [ns] (>= 0)."""
    ns = int(ns)
    if ns < 0:
        raise ValueError(f'a stamp must be >= 0 ns, got {ns} ns.')
    return Time(sec=ns // _NS, nanosec=ns % _NS)


def stamp_to_ns(stamp: Time) -> int:
    """Integer nanoseconds of a ``builtin_interfaces/Time``; refuses malformed stamps."""
    sec, nanosec = int(stamp.sec), int(stamp.nanosec)
    if sec < 0 or not 0 <= nanosec < _NS:
        raise MessageRejectedError(
            'bad_stamp', f'stamp sec={sec}, nanosec={nanosec} is not a valid time >= 0.'
        )
    return sec * _NS + nanosec


def stamp_ns(msg: object) -> int:
    """The header stamp of a stamped message [ns]."""
    return stamp_to_ns(msg.header.stamp)  # type: ignore[attr-defined]


def tick_ns(k: int, period_s: float) -> int:
    """Stamp of tick ``k`` [ns]: round(k T_e 1e9)."""
    return int(round(k * period_s * _NS))


def tick_index(ns: int, period_s: float, tolerance_ns: int = 1000) -> int:
    """The tick k whose stamp is ``ns`` [ns]; refuses stamps off the tick grid.

    Raises
    ------
    MessageRejectedError
        'off_grid_stamp' when ``ns`` is further than ``tolerance_ns`` from every tick.
    """
    k = int(round(ns / (period_s * _NS)))
    if abs(tick_ns(k, period_s) - ns) > tolerance_ns:
        raise MessageRejectedError(
            'off_grid_stamp',
            f'stamp {ns} ns is not on the tick grid of T_e = {period_s} s '
            f'(nearest tick {k} at {tick_ns(k, period_s)} ns).',
        )
    return k


def _set_time(stamp: Time, ns: int) -> None:
    ns = int(ns)
    if ns < 0:
        raise ValueError(f'a stamp must be >= 0 ns, got {ns} ns.')
    stamp.sec, stamp.nanosec = divmod(ns, _NS)


def _set_header(header: Header, ns: int, frame_id: str) -> None:
    _set_time(header.stamp, ns)
    header.frame_id = frame_id


def _header(ns: int, frame_id: str = BASE_FRAME) -> Header:
    header = Header()
    _set_header(header, ns, frame_id)
    return header


def clock_msg(ns: int, out: Clock | None = None) -> Clock:
    """/clock message at ``ns`` [ns]."""
    msg = Clock() if out is None else out
    _set_time(msg.clock, ns)
    return msg


def clock_ns(msg: Clock) -> int:
    """The time of a /clock message [ns]."""
    return stamp_to_ns(msg.clock)


class StampGuard:
    """Refuses stamps that repeat, go backwards or jump too far ahead of the present.

    Parameters
    ----------
    period_s : float
        Control period T_e [s]; stamps must lie on its grid.
    future_horizon_ns : int
        How far a stamp may lie ahead of ``now`` [ns]; ``now`` is the later of the node's
        clock and the last accepted stamp (the node's clock may lag the data: /clock and
        the data are separate topics).
    what : str
        Name of the input, for the messages.
    """

    def __init__(self, period_s: float, future_horizon_ns: int, what: str = 'message') -> None:
        self.period_s = period_s
        self.future_horizon_ns = int(future_horizon_ns)
        self.what = what
        self.last_ns: int | None = None
        self.last_tick: int | None = None

    def check(self, ns: int, now_ns: int) -> int:
        """Return the tick index of ``ns`` if it is acceptable, else raise `MessageRejectedError`.

        Does not record ``ns``; call `accept` once the whole message has been validated.
        """
        k = tick_index(ns, self.period_s)
        last = self.last_tick
        if last is not None and k == last:
            raise MessageRejectedError(
                'duplicate_stamp',
                f'{self.what} stamp {ns} ns repeats tick {k}, the last accepted one.',
            )
        if last is not None and k < last:
            raise MessageRejectedError(
                'past_stamp',
                f'{self.what} stamp {ns} ns (tick {k}) is older than the last accepted '
                f'tick {last}.',
            )
        present = max(now_ns, self.last_ns if self.last_ns is not None else 0)
        if ns > present + self.future_horizon_ns:
            raise MessageRejectedError(
                'future_stamp',
                f'{self.what} stamp {ns} ns lies more than {self.future_horizon_ns} ns ahead '
                f'of the present ({present} ns).',
            )
        return k

    def accept(self, ns: int) -> None:
        """Record ``ns`` (on the grid) as the last accepted stamp."""
        self.last_ns = ns
        self.last_tick = tick_index(ns, self.period_s)

    def reset(self) -> None:
        """Forget the last stamp (time jumped back, e.g. a new run)."""
        self.last_ns = None
        self.last_tick = None


class RejectionCounter:
    """Counts rejected inputs per reason (every reason listed, zeros included)."""

    def __init__(self) -> None:
        self.counts: dict[str, int] = dict.fromkeys(REJECTION_REASONS, 0)

    def add(self, reason: str) -> None:
        """Count one rejection."""
        self.counts[reason] = self.counts.get(reason, 0) + 1

    @property
    def total(self) -> int:
        """All rejections."""
        return sum(self.counts.values())


# --------------------------------------------------------------------------- vectors


def finite_vector3(values: Iterable[float], what: str) -> np.ndarray:
    """``values`` as a finite float array of shape (3,), or `MessageRejectedError`."""
    try:
        arr = np.array(list(values), dtype=float)
    except (TypeError, ValueError) as exc:
        raise MessageRejectedError(
            'wrong_length', f'{what} is not a list of numbers: {exc}.'
        ) from exc
    if arr.shape != (3,):
        raise MessageRejectedError(
            'wrong_length', f'{what} must hold 3 numbers, got {arr.size}: {arr.tolist()}.'
        )
    if not np.isfinite(arr).all():
        raise MessageRejectedError('non_finite', f'{what} must be finite, got {arr.tolist()}.')
    if np.abs(arr).max() > MAX_ABS:
        raise MessageRejectedError(
            'out_of_bounds', f'{what} must stay within +-{MAX_ABS:g}, got {arr.tolist()}.'
        )
    return arr


def _floats(v: Iterable[float]) -> list[float]:
    """``v`` as a list of Python floats (numpy's ``tolist`` when it is an array)."""
    if isinstance(v, np.ndarray):
        return v.astype(float, copy=False).tolist()
    return [float(c) for c in v]


def _set_vector3(msg: Vector3, v: np.ndarray) -> None:
    msg.x, msg.y, msg.z = _floats(v)


def _xyz(v: Vector3) -> tuple[float, float, float]:
    return (v.x, v.y, v.z)


def _check_frame(frame_id: str, what: str) -> None:
    if frame_id != BASE_FRAME:
        raise MessageRejectedError(
            'wrong_frame', f'{what} frame_id must be {BASE_FRAME!r}, got {frame_id!r}.'
        )


def vector3_msg(ns: int, v: np.ndarray, frame_id: str = BASE_FRAME,
                out: Vector3Stamped | None = None) -> Vector3Stamped:
    """Vector3Stamped of ``v`` (3,) stamped ``ns`` [ns]."""
    msg = Vector3Stamped() if out is None else out
    _set_header(msg.header, ns, frame_id)
    _set_vector3(msg.vector, v)
    return msg


def vector3_array(msg: Vector3Stamped) -> np.ndarray:
    """The (3,) vector of a Vector3Stamped, validated."""
    _check_frame(msg.header.frame_id, 'vector')
    return finite_vector3(_xyz(msg.vector), 'vector')


# --------------------------------------------------------------------------- joint state


def joint_state_msg(
    ns: int, q: np.ndarray, qd: np.ndarray, effort: np.ndarray | None = None,
    out: JointState | None = None,
) -> JointState:
    """/joint_states: q (3,) [rad], qd (3,) [rad/s], effort (3,) [N m] (None: zeros)."""
    msg = JointState() if out is None else out
    _set_header(msg.header, ns, BASE_FRAME)
    msg.name = list(JOINT_NAMES)
    msg.position = _floats(q)
    msg.velocity = _floats(qd)
    msg.effort = [0.0, 0.0, 0.0] if effort is None else _floats(effort)
    return msg


def joint_state_arrays(msg: JointState) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(q, qd, effort), each (3,), ordered joint_1..joint_3; validated.

    The names may come in any order (as JointState allows) but must be exactly the three
    joints; effort may be empty (zeros).
    """
    names = list(msg.name)
    if sorted(names) != sorted(JOINT_NAMES):
        raise MessageRejectedError(
            'wrong_names', f'joint names must be {list(JOINT_NAMES)} in any order, got {names}.'
        )
    if len(msg.position) != 3 or len(msg.velocity) != 3 or len(msg.effort) not in (0, 3):
        raise MessageRejectedError(
            'wrong_length',
            f'joint state must hold 3 positions, 3 velocities and 0 or 3 efforts, got '
            f'{len(msg.position)}, {len(msg.velocity)} and {len(msg.effort)}.',
        )
    order = [names.index(n) for n in JOINT_NAMES]
    q = finite_vector3((msg.position[i] for i in order), 'joint position')
    qd = finite_vector3((msg.velocity[i] for i in order), 'joint velocity')
    if len(msg.effort):
        effort = finite_vector3((msg.effort[i] for i in order), 'joint effort')
    else:
        effort = np.zeros(3)
    return q, qd, effort


# --------------------------------------------------------------------------- wrench


def wrench_msg(ns: int, force: np.ndarray, frame_id: str = BASE_FRAME,
               out: WrenchStamped | None = None) -> WrenchStamped:
    """WrenchStamped with ``force`` (3,) [N] and zero torque, stamped ``ns`` [ns]."""
    msg = WrenchStamped() if out is None else out
    _set_header(msg.header, ns, frame_id)
    _set_vector3(msg.wrench.force, force)
    if out is not None:
        torque = msg.wrench.torque
        torque.x = torque.y = torque.z = 0.0
    return msg


def wrench_force(msg: WrenchStamped) -> np.ndarray:
    """The force (3,) [N] of a WrenchStamped, validated (torque must be finite too)."""
    _check_frame(msg.header.frame_id, 'wrench')
    finite_vector3(_xyz(msg.wrench.torque), 'wrench torque')
    return finite_vector3(_xyz(msg.wrench.force), 'wrench force')


# --------------------------------------------------------------------------- reference


def reference_msgs(
    ns: int, sample: ReferenceSample,
    out: tuple[MultiDOFJointTrajectory, WrenchStamped] | None = None,
) -> tuple[MultiDOFJointTrajectory, WrenchStamped]:
    """/reference/trajectory and /reference/wrench of ``sample``, both stamped ``ns``."""
    if out is None:
        point = MultiDOFJointTrajectoryPoint(
            transforms=[Transform(translation=Vector3(), rotation=Quaternion())],
            velocities=[Twist()],
            accelerations=[Twist()],
            time_from_start=Duration(sec=0, nanosec=0),
        )
        traj = MultiDOFJointTrajectory(joint_names=[REFERENCE_JOINT], points=[point])
        wrench = None
    else:
        traj, wrench = out
        point = traj.points[0]
    _set_header(traj.header, ns, BASE_FRAME)
    _set_vector3(point.transforms[0].translation, sample.x_d)
    _set_vector3(point.velocities[0].linear, sample.xd_d)
    _set_vector3(point.accelerations[0].linear, sample.xdd_d)
    return traj, wrench_msg(ns, sample.f_d, out=wrench)


def reference_sample(
    traj: MultiDOFJointTrajectory, wrench: WrenchStamped, period_s: float | None = None
) -> ReferenceSample:
    """The `ReferenceSample` carried by a matching pair of reference messages; validated.

    ``t_s`` is k T_e when ``period_s`` is given (the exact tick time), else the stamp [s].
    """
    _check_frame(traj.header.frame_id, 'reference trajectory')
    ns = stamp_to_ns(traj.header.stamp)
    wrench_ns = stamp_to_ns(wrench.header.stamp)
    if ns != wrench_ns:
        raise MessageRejectedError(
            'mismatched_stamps',
            f'reference trajectory stamp {ns} ns differs from reference wrench stamp '
            f'{wrench_ns} ns.',
        )
    if list(traj.joint_names) != [REFERENCE_JOINT]:
        raise MessageRejectedError(
            'wrong_names',
            f'reference joint_names must be [{REFERENCE_JOINT!r}], got {list(traj.joint_names)}.',
        )
    if len(traj.points) != 1:
        raise MessageRejectedError(
            'wrong_length', f'reference must hold exactly 1 point, got {len(traj.points)}.'
        )
    point = traj.points[0]
    if len(point.transforms) != 1 or len(point.velocities) != 1 or len(point.accelerations) != 1:
        raise MessageRejectedError(
            'wrong_length',
            f'reference point must hold 1 transform, 1 velocity and 1 acceleration, got '
            f'{len(point.transforms)}, {len(point.velocities)} and {len(point.accelerations)}.',
        )
    x_d = finite_vector3(_xyz(point.transforms[0].translation), 'X_d')
    xd_d = finite_vector3(_xyz(point.velocities[0].linear), 'Xdot_d')
    xdd_d = finite_vector3(_xyz(point.accelerations[0].linear), 'Xddot_d')
    f_d = wrench_force(wrench)
    t_s = tick_index(ns, period_s) * period_s if period_s is not None else ns / _NS
    return ReferenceSample(t_s, x_d, xd_d, xdd_d, f_d)


# --------------------------------------------------------------------------- command


def command_msg(tau: np.ndarray, out: Float64MultiArray | None = None) -> Float64MultiArray:
    """/effort_controller/commands: tau (3,) [N m], layout [joints, 3, 3]."""
    if out is None:
        msg = Float64MultiArray()
        msg.layout.dim = [MultiArrayDimension(label=COMMAND_LABEL, size=3, stride=3)]
    else:
        msg = out
    msg.data = _floats(tau)
    return msg


def command_array(msg: Float64MultiArray) -> np.ndarray:
    """tau (3,) [N m] of a command, validated (an empty layout is accepted)."""
    return finite_vector3(msg.data, 'joint torque command')


# --------------------------------------------------------------------------- controller


def controller_signal_msgs(
    ns: int, output: ControllerOutput, out: Mapping[str, Vector3Stamped] | None = None
) -> dict[str, Vector3Stamped]:
    """{topic: Vector3Stamped} of the controller's internal signals, stamped ``ns``."""
    return {
        topic: vector3_msg(ns, getattr(output, name), out=None if out is None else out[topic])
        for topic, name in CONTROLLER_SIGNALS.items()
    }


# --------------------------------------------------------------------------- diagnostics


def diagnostic_array_msg(
    ns: int,
    node_name: str,
    values: Mapping[str, object],
    level: bytes = DiagnosticStatus.OK,
    message: str = 'ok',
    hardware_id: str = 'puma_force_ros',
) -> DiagnosticArray:
    """/diagnostics with one status '<node>: health' holding ``values`` as key/values."""
    status = DiagnosticStatus(
        level=level,
        name=f'{node_name}: health',
        message=message,
        hardware_id=hardware_id,
        values=[KeyValue(key=str(k), value=_text(v)) for k, v in values.items()],
    )
    return DiagnosticArray(header=Header(stamp=ns_to_stamp(ns)), status=[status])


def _text(value: object) -> str:
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else str(value)
    if isinstance(value, Sequence) and not isinstance(value, str):
        return ' '.join(_text(v) for v in value)
    return str(value)
