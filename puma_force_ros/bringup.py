"""Start the whole node graph, watch it, and report the run's metrics.

    python -m puma_force_ros.bringup        # tilted_circle_robust, neural, lockstep
    python -m puma_force_ros.bringup --scenario wall_step --controller classical
    python -m puma_force_ros.bringup --mode realtime --param control_period_s=0.001
    python -m puma_force_ros.bringup --list

Every node (plant, ft_sensor, trajectory, controller and, unless ``--no-record``, recorder)
runs as its own process::

    python -m puma_force_ros.nodes.<x>_node --ros-args --params-file config/defaults.yaml \\
        --params-file config/scenarios/<scenario>.yaml --params-file <run>.overrides.yaml

where the generated overrides file holds the command-line choices (controller ``kind``, plant
``mode``, ``duration_s``, ``--param`` values, ``use_sim_time: true`` for every node but the
plant, and the recorder's ``output_path`` and ``run_metadata_json``). Children run in their
own process groups with a private ``ROS_DOMAIN_ID`` and ``ROS_AUTOMATIC_DISCOVERY_RANGE``;
their output is printed line by line behind the node name.

An in-process monitor node follows /clock and the controller's signals to show progress (sim
time, real-time factor, |F_d - F_e|) and collects F_e, F_d, X, X_d and v per tick to print the
metrics table at the end. The run ends when the plant exits with status 0 (scenario complete);
the other nodes are then stopped (SIGINT, SIGTERM after a grace period, SIGKILL), the recorder
last so that it closes its file. Ctrl-C or SIGTERM to the launcher stops everything the same
way. If a node dies unexpectedly the launcher names it, stops the others and exits with
status 1 (nodes listed in ``--restart`` are restarted instead, at most ``--max-restarts``
times). Unknown scenarios and bad parameter files give one error line and exit status 2.
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping, Sequence
import contextlib
import datetime
import json
import math
import os
from pathlib import Path
import signal
import sys
import tempfile
import threading
import time
from typing import TYPE_CHECKING, Any

import numpy as np
import yaml

from puma_force_ros.errors import ConfigurationError, PumaForceError
from puma_force_ros.launch_support import Child, LogSink, describe_status, stop_children
from puma_force_ros.parameters import (
    NODE_NAMES,
    SCHEMA,
    SHARED,
    list_scenarios,
    load_parameter_files,
    node_specs,
    scenario_files,
    validate_node_parameters,
)

if TYPE_CHECKING:
    from puma_force_ros.core.scenario import Scenario

__all__ = ['RunMonitor', 'build_overrides', 'main']

DEFAULT_SCENARIO = 'tilted_circle_robust'
DEFAULT_DOMAIN_ID = 42
DISCOVERY_RANGES = ('LOCALHOST', 'SUBNET', 'OFF', 'SYSTEM_DEFAULT')
RESTARTABLE = ('recorder', 'ft_sensor')

EXIT_OK = 0
EXIT_NODE_FAILED = 1
EXIT_USAGE = 2

#: Start order: the recorder first so it sees the first tick, the plant (which drives the
#: ticks) last.
START_ORDER = ('recorder', 'ft_sensor', 'trajectory', 'controller', 'plant')


# --------------------------------------------------------------------------- configuration


def _parse_param(text: str) -> tuple[str | None, str, Any]:
    """``[node:]name=value`` -> (node or None, name, YAML-parsed value)."""
    if '=' not in text:
        raise ConfigurationError(f'--param {text!r} must look like [node:]name=value.')
    key, raw = text.split('=', 1)
    node, _, name = key.rpartition(':')
    try:
        value = yaml.safe_load(raw) if raw.strip() else ''
    except yaml.YAMLError as exc:
        raise ConfigurationError(f'--param {text!r}: {raw!r} is not a YAML value.') from exc
    node = node.strip() or None
    if node is not None and node not in NODE_NAMES:
        raise ConfigurationError(
            f'--param {text!r} names unknown node {node!r}; known nodes: {list(NODE_NAMES)}.'
        )
    return node, name.strip(), value


def build_overrides(
    base: Mapping[str, Mapping[str, Any]],
    *,
    controller: str | None,
    mode: str | None,
    duration_s: float | None,
    params: Sequence[str],
    nodes: Sequence[str],
) -> dict[str, dict[str, Any]]:
    """The command-line choices as {node: {parameter: value}}, validated against the schema.

    ``base`` is every node's validated parameters from the scenario files; the result holds
    only what the command line changes (shared parameters repeated under each node, so that a
    node-specific entry of an earlier file cannot shadow them).
    """
    chosen: dict[str, dict[str, Any]] = {n: {} for n in NODE_NAMES}
    shared_names = {s.name for s in SCHEMA[SHARED]}
    if duration_s is not None:
        for n in NODE_NAMES:
            chosen[n]['duration_s'] = float(duration_s)
    if controller is not None:
        chosen['controller']['kind'] = controller
    if mode is not None:
        chosen['plant']['mode'] = mode
    for text in params:
        node, name, value = _parse_param(text)
        if node is None:
            if name in shared_names:
                targets = list(NODE_NAMES)
            else:
                targets = [n for n in NODE_NAMES
                           if name in {s.name for s in node_specs(n)}]
                if not targets:
                    raise ConfigurationError(
                        f'--param {text!r}: no node has a parameter {name!r}.'
                    )
        else:
            targets = [node]
        for n in targets:
            chosen[n][name] = value
    # Validate the merged result exactly as the nodes will see it.
    for n in NODE_NAMES:
        if chosen[n]:
            validate_node_parameters(n, {**base[n], **chosen[n]})
    return {n: chosen[n] for n in nodes}


def _validated(base: Mapping[str, Mapping[str, Any]],
               overrides: Mapping[str, Mapping[str, Any]]) -> dict[str, dict[str, Any]]:
    return {n: validate_node_parameters(n, {**base[n], **overrides.get(n, {})})
            for n in NODE_NAMES}


def _overrides_yaml(overrides: Mapping[str, Mapping[str, Any]]) -> str:
    doc = {n: {'ros__parameters': dict(v)} for n, v in overrides.items()}
    header = ('# Generated by puma_force_ros.bringup: the command-line choices of this run,\n'
              '# loaded after config/defaults.yaml and the scenario file.\n')
    return header + yaml.safe_dump(doc, sort_keys=False, default_flow_style=False, width=1000)


# --------------------------------------------------------------------------- the monitor


class RunMonitor:
    """An in-process observer of the graph: progress and the signals of the metrics.

    It owns one rclpy node on its own context. Instead of an executor it drains its
    subscriptions with ``take_message`` every few milliseconds (what an executor does per
    ready subscription, without building a wait set per message), which keeps the
    launcher's CPU share small while the graph runs thousands of ticks per second.

    Parameters
    ----------
    scenario : Scenario
        The run (period, number of ticks, surface for the contact normal, metrics settings).
    domain_id : int
        The graph's ROS domain id.
    """

    #: topic -> (signal name, reader); the readers come from nodes/conversions.py.
    SIGNAL_TOPICS = {
        '/contact/wrench': 'f_e',
        '/reference/wrench': 'f_d',
        '/controller/position': 'x',
        '/reference/trajectory': 'x_d',
        '/controller/disturbance': 'v',
        '/controller/force_error': 'force_error',
    }

    def __init__(self, scenario: Scenario, domain_id: int) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rclpy.signals import SignalHandlerOptions

        from puma_force_ros.nodes import conversions as cv

        self._cv = cv
        self.scenario = scenario
        self.period_s = scenario.control_period_s
        self.n_ticks = scenario.ticks
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id,
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node('bringup_monitor', context=self.context,
                                      start_parameter_services=False)
        n = max(self.n_ticks, 1)
        self.data = {name: np.full((n, 3), np.nan) for name in self.SIGNAL_TOPICS.values()}
        self.seen = np.zeros((n, len(self.SIGNAL_TOPICS)), dtype=bool)
        self._column = {name: i for i, name in enumerate(self.SIGNAL_TOPICS.values())}
        self.sim_time_s = 0.0
        self.last_force_error_n = math.nan
        self.first_clock_wall: float | None = None
        self.first_clock_sim = 0.0
        self.last_clock_wall: float | None = None
        self.messages = 0
        self.last_message_wall = time.monotonic()
        self.diagnostics: dict[str, dict[str, str]] = {}
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import Vector3Stamped, WrenchStamped
        from rosgraph_msgs.msg import Clock
        from trajectory_msgs.msg import MultiDOFJointTrajectory

        types = {
            '/contact/wrench': WrenchStamped,
            '/reference/wrench': WrenchStamped,
            '/controller/position': Vector3Stamped,
            '/reference/trajectory': MultiDOFJointTrajectory,
            '/controller/disturbance': Vector3Stamped,
            '/controller/force_error': Vector3Stamped,
        }
        # Deep reliable queues: the monitor drains in batches and must not lose ticks.
        deep = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)
        noop = lambda msg: None  # noqa: E731 - drained by take_message, never called
        self._subs = [
            (topic, self.node.create_subscription(types[topic], topic, noop, deep))
            for topic in self.SIGNAL_TOPICS
        ]
        # /clock and /joint_states reliable as well: the plant counts reliable subscribers of
        # its three topics before tick 0 (its wait_for_subscribers), so the monitor sees tick 0.
        self._clock_sub = self.node.create_subscription(Clock, '/clock', noop, deep)
        from sensor_msgs.msg import JointState

        self._joint_sub = self.node.create_subscription(JointState, '/joint_states', noop,
                                                        deep, raw=True)
        self._diag_sub = self.node.create_subscription(DiagnosticArray, '/diagnostics', noop,
                                                       QoSProfile(depth=100))

    @staticmethod
    def _take(sub: Any) -> Any:
        with sub.handle:
            got = sub.handle.take_message(sub.msg_type, sub.raw)
        return None if got is None else got[0]

    def _tick(self, stamp_ns: int) -> int | None:
        try:
            k = self._cv.tick_index(stamp_ns, self.period_s)
        except Exception:  # noqa: BLE001 - off-grid stamps are simply not ticks
            return None
        return k if 0 <= k < self.n_ticks else None

    def poll(self) -> int:
        """Take every queued message; return how many were taken."""
        cv = self._cv
        count = 0
        while (msg := self._take(self._clock_sub)) is not None:
            count += 1
            now = time.monotonic()
            self.sim_time_s = cv.clock_ns(msg) * 1e-9
            if self.first_clock_wall is None:
                self.first_clock_wall, self.first_clock_sim = now, self.sim_time_s
            self.last_clock_wall = now
        for topic, sub in self._subs:
            name = self.SIGNAL_TOPICS[topic]
            col = self._column[name]
            while (msg := self._take(sub)) is not None:
                count += 1
                try:
                    if topic == '/reference/trajectory':
                        k = self._tick(cv.stamp_to_ns(msg.header.stamp))
                        t = msg.points[0].transforms[0].translation
                        value = np.array([t.x, t.y, t.z])
                    elif name in ('f_e', 'f_d'):
                        k = self._tick(cv.stamp_ns(msg))
                        value = cv.wrench_force(msg)
                    else:
                        k = self._tick(cv.stamp_ns(msg))
                        value = cv.vector3_array(msg)
                except (PumaForceError, IndexError, ValueError):
                    continue
                if name == 'force_error':
                    self.last_force_error_n = float(np.linalg.norm(value))
                if k is not None:
                    self.data[name][k] = value
                    self.seen[k, col] = True
        while self._take(self._joint_sub) is not None:
            count += 1  # only taken so that its queue stays short
        while (msg := self._take(self._diag_sub)) is not None:
            count += 1
            for status in msg.status:
                self.diagnostics[status.name] = {kv.key: kv.value for kv in status.values}
        if count:
            self.messages += count
            self.last_message_wall = time.monotonic()
        return count

    #: Signal topics published by other nodes than the plant.
    NON_PLANT_TOPICS = ('/reference/wrench', '/controller/position', '/reference/trajectory',
                        '/controller/disturbance', '/controller/force_error')

    def unmatched_topics(self) -> list[str]:
        """The non-plant signal topics whose publisher the monitor is not matched with yet."""
        return [topic for topic, sub in self._subs
                if topic in self.NON_PLANT_TOPICS and sub.get_publisher_count() < 1]

    def real_time_factor(self) -> float:
        """Simulated over wall time since the first /clock (nan before two samples)."""
        if self.first_clock_wall is None or self.last_clock_wall is None:
            return math.nan
        wall = self.last_clock_wall - self.first_clock_wall
        return (self.sim_time_s - self.first_clock_sim) / wall if wall > 0 else math.nan

    def complete_ticks(self) -> np.ndarray:
        """Indices of the ticks for which every signal arrived."""
        return np.flatnonzero(self.seen.all(axis=1))

    def metrics(self) -> dict[str, Any] | None:
        """The run's metrics over the complete ticks (None when there are fewer than two)."""
        from puma_force_ros.core.metrics import metrics_from_signals

        ticks = self.complete_ticks()
        if ticks.size < 2:
            return None
        surface = self.scenario.environment.surface
        signals = {name: self.data[name][ticks] for name in ('f_e', 'f_d', 'x', 'x_d', 'v')}
        signals['normal'] = np.array([surface.penetration(x)[1] for x in signals['x']])
        sc = self.scenario
        m = metrics_from_signals(ticks * self.period_s, signals, sc.event_times(),
                                 sc.metrics.force_band_n, sc.metrics.settle_window_s,
                                 sc.metrics.free_axis)
        m['scenario'] = sc.name
        m['controller'] = sc.controller.kind
        m['saturations'] = _plant_counter(self.diagnostics, ('saturations', 'torque_saturations'))
        m['ticks_observed'] = int(ticks.size)
        m['ticks_expected'] = int(self.n_ticks)
        return m

    def close(self) -> None:
        """Destroy the node and shut its context down."""
        import rclpy

        with contextlib.suppress(Exception):
            self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def _plant_counter(diagnostics: Mapping[str, Mapping[str, str]],
                   keys: Sequence[str]) -> int | float:
    """A counter from the plant's last /diagnostics status (nan when it never reported)."""
    for name, values in diagnostics.items():
        if 'plant' not in name:
            continue
        for key in keys:
            if key in values:
                try:
                    return int(float(values[key]))
                except ValueError:
                    pass
    return math.nan


# --------------------------------------------------------------------------- the run


class _StopRequestedError(Exception):
    """Raised in the main loop once the launcher has received SIGINT or SIGTERM."""


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog='python -m puma_force_ros.bringup',
        description='Start the puma_force_ros node graph (one process per node), show its '
                    'progress and print the metrics of the run.',
    )
    p.add_argument('--scenario', default=DEFAULT_SCENARIO,
                   help='scenario name (see --list) or path of a scenario .yaml file '
                        f'(default: {DEFAULT_SCENARIO})')
    p.add_argument('--controller', choices=('classical', 'neural'), default=None,
                   help="control law (default: the scenario's, neural for the shipped ones)")
    p.add_argument('--mode', choices=('lockstep', 'realtime'), default=None,
                   help="plant clock mode (default: the scenario's, lockstep)")
    p.add_argument('--duration', type=float, default=None, metavar='S',
                   help="simulated duration [s] (default: the scenario's)")
    p.add_argument('--param', action='append', default=[], metavar='[NODE:]NAME=VALUE',
                   help='set any declared parameter (YAML value); without NODE every node '
                        'declaring NAME gets it; repeatable')
    p.add_argument('--list', action='store_true', help='list the shipped scenarios and exit')
    env_domain = os.environ.get('ROS_DOMAIN_ID', '')
    p.add_argument('--domain-id', type=int,
                   default=int(env_domain) if env_domain.isdigit() else DEFAULT_DOMAIN_ID,
                   help='ROS_DOMAIN_ID of the graph (default: $ROS_DOMAIN_ID, else '
                        f'{DEFAULT_DOMAIN_ID})')
    p.add_argument('--discovery-range', choices=DISCOVERY_RANGES, default='LOCALHOST',
                   help='ROS_AUTOMATIC_DISCOVERY_RANGE of the graph (default: LOCALHOST)')
    rec = p.add_mutually_exclusive_group()
    rec.add_argument('--record', type=Path, default=None, metavar='PATH',
                     help='MCAP file to write (default: '
                          'runs/<YYYYmmdd-HHMMSS>_<scenario>_<controller>.mcap)')
    rec.add_argument('--no-record', action='store_true', help='do not start the recorder')
    p.add_argument('--run-dir', type=Path, default=Path('runs'), metavar='DIR',
                   help='folder of the default recording and the generated overrides file '
                        '(default: runs)')
    p.add_argument('--restart', default='', metavar='NODES',
                   help=f'comma-separated nodes to restart if they die ({", ".join(RESTARTABLE)})')
    p.add_argument('--max-restarts', type=int, default=3, metavar='N',
                   help='restarts allowed per node (default: 3)')
    p.add_argument('--grace', type=float, default=5.0, metavar='S',
                   help='seconds between SIGINT and SIGTERM when stopping nodes (default: 5)')
    p.add_argument('--startup-timeout', type=float, default=30.0, metavar='S',
                   help='fail when the graph has not started S seconds after launch '
                        '(default: 30)')
    p.add_argument('--wait-for-subscribers', type=int, default=0, metavar='N',
                   help='further subscribers (e.g. a ros2 topic echo) of /clock, '
                        '/joint_states and /contact/wrench the plant waits for before tick 0')
    p.add_argument('--no-monitor', action='store_true',
                   help='do not join the graph (no progress, no metrics table)')
    p.add_argument('--summary-json', type=Path, default=None, metavar='FILE',
                   help='also write the metrics, timings and node outcomes as JSON')
    p.add_argument('--quiet', action='store_true',
                   help="hide the nodes' output and the progress line")
    p.add_argument('--no-colour', '--no-color', action='store_true', help='plain output')
    # For tests and profiling: what follows 'python -m' for each node, '{node}' replaced and
    # split on spaces, e.g. 'cProfile -o /tmp/{node}.prof -m puma_force_ros.nodes.{node}_node'.
    p.add_argument('--node-module', default='puma_force_ros.nodes.{node}_node',
                   help=argparse.SUPPRESS)
    return p


class Launcher:
    """One run of the graph: children, monitor, signals and the final report."""

    def __init__(self, args: argparse.Namespace) -> None:
        self.args = args
        self.stop_signal: int | None = None
        self.children: dict[str, Child] = {}
        self.monitor: RunMonitor | None = None
        self.failure: str | None = None
        self.complete = False
        self.final_lines: dict[str, str] = {}
        self.extra_logs: list[Path] = []
        self.plant_times: dict[str, float] = {}
        self.tails: dict[str, list[str]] = {}
        self.stalled: str | None = None
        self.wall_start = time.time()
        self.plant_report = ''
        self._lock = threading.Lock()
        colour = (not args.no_colour and sys.stdout.isatty()
                  and os.environ.get('NO_COLOR') is None)
        self.sink = LogSink(sys.stdout, colour=colour, quiet=args.quiet)

    # ----------------------------------------------------------------- set-up

    def configure(self) -> None:
        """Resolve the scenario, validate every parameter, write the overrides file."""
        a = self.args
        self.files = [Path(f).resolve() for f in scenario_files(a.scenario)]
        base = load_parameter_files(self.files)
        self.nodes = [n for n in START_ORDER if not (a.no_record and n == 'recorder')]
        self.restartable = {n.strip() for n in a.restart.split(',') if n.strip()}
        bad = self.restartable - set(RESTARTABLE)
        if bad:
            raise ConfigurationError(
                f'--restart accepts only {list(RESTARTABLE)}, got {sorted(bad)}.'
            )
        if a.max_restarts < 0:
            raise ConfigurationError(f'--max-restarts must be >= 0, got {a.max_restarts}.')
        overrides = build_overrides(base, controller=a.controller, mode=a.mode,
                                    duration_s=a.duration, params=a.param, nodes=NODE_NAMES)
        self.parameters = _validated(base, overrides)
        self.scenario_name = str(self.parameters['plant']['scenario_name'])
        if Path(a.scenario).suffix not in ('.yaml', '.yml'):
            self.scenario_name = a.scenario
        self.kind = str(self.parameters['controller']['kind'])
        self.mode = str(self.parameters['plant']['mode'])
        stamp = datetime.datetime.now().strftime('%Y%m%d-%H%M%S')
        stem = f'{stamp}_{self.scenario_name}_{self.kind}'
        self._tmp: tempfile.TemporaryDirectory[str] | None = None
        if a.no_record:
            self.mcap_path: Path | None = None
            self._tmp = tempfile.TemporaryDirectory(prefix='puma_bringup_')
            run_dir = Path(self._tmp.name)
        elif a.record is not None:
            self.mcap_path = a.record.resolve()
            run_dir = self.mcap_path.parent
            stem = self.mcap_path.stem
        else:
            run_dir = a.run_dir.resolve()
            self.mcap_path = run_dir / f'{stem}.mcap'
        if self.mcap_path is not None and self.mcap_path.exists():
            raise ConfigurationError(
                f'the recording {str(self.mcap_path)!r} already exists; give another --record '
                'path or remove it.'
            )
        try:
            run_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ConfigurationError(f'cannot create the run folder {str(run_dir)!r}: '
                                     f'{exc.strerror}.') from exc
        for n in NODE_NAMES:
            if n != 'plant':
                overrides[n]['use_sim_time'] = True
        # Observers the plant waits for before tick 0 (nodes/plant_node.py), so that the
        # recording and the metrics hold the whole run.
        overrides['plant']['wait_for_subscribers'] = (
            int('recorder' in self.nodes) + int(not a.no_monitor) + a.wait_for_subscribers)
        if self.mcap_path is not None:
            overrides['recorder']['output_path'] = str(self.mcap_path)
            self.parameters['recorder']['output_path'] = str(self.mcap_path)
        self.metadata = {
            'scenario': self.scenario_name,
            'controller': self.kind,
            'mode': self.mode,
            'started': datetime.datetime.now().isoformat(timespec='seconds'),
            'command': ['python', '-m', 'puma_force_ros.bringup', *sys.argv[1:]],
            'parameter_files': [str(f) for f in self.files],
            'overrides_file': '',
            'domain_id': a.domain_id,
        }
        # The recorder's contract (nodes/recorder_node.py): {node: {parameter: value}} of
        # every node, written as the log's 'parameters' record so the run can be rebuilt.
        run_parameters = {n: self.parameters[n] for n in NODE_NAMES}
        overrides['recorder']['run_metadata_json'] = json.dumps(run_parameters,
                                                                sort_keys=True)
        self.overrides_path = run_dir / f'{stem}.overrides.yaml'
        self.metadata['overrides_file'] = str(self.overrides_path)
        try:
            self.overrides_path.write_text(
                _overrides_yaml({n: overrides[n] for n in self.nodes}))
        except OSError as exc:
            raise ConfigurationError(f'cannot write {str(self.overrides_path)!r}: '
                                     f'{exc.strerror}.') from exc
        from puma_force_ros.core.scenario import build_scenario

        self.scenario = build_scenario(self.parameters)

    def _env(self) -> dict[str, str]:
        env = dict(os.environ)
        env['ROS_DOMAIN_ID'] = str(self.args.domain_id)
        env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = self.args.discovery_range
        env['PYTHONUNBUFFERED'] = '1'
        env.setdefault('RCUTILS_CONSOLE_OUTPUT_FORMAT', '[{severity}] [{time}] {message}')
        env['RCUTILS_COLORIZED_OUTPUT'] = '0'
        # Let the children import this very package, even from an uninstalled checkout.
        root = str(Path(__file__).resolve().parent.parent)
        paths = [p for p in env.get('PYTHONPATH', '').split(os.pathsep) if p]
        if root not in paths:
            env['PYTHONPATH'] = os.pathsep.join([root, *paths])
        return env

    def _argv(self, node: str) -> list[str]:
        module = self.args.node_module.format(node=node).split()
        argv = [sys.executable, '-m', *module, '--ros-args']
        for f in (*self.files, self.overrides_path):
            argv += ['--params-file', str(f)]
        return argv

    def _on_line(self, name: str, line: str) -> None:
        # Keep the last line of each node, and time the plant's run from its own words
        # ('graph matched' at tick 0, 'scenario complete' at the end; nodes/plant_node.py).
        now = time.monotonic()
        with self._lock:
            self.final_lines[name] = line
            tail = self.tails.setdefault(name, [])
            tail.append(line)
            del tail[:-30]
            if name == 'plant':
                if 'graph matched' in line:
                    self.plant_times['matched'] = now
                    if self.args.quiet:  # else the plant's own line is shown
                        self.sink.info('plant: graph matched, tick 0 is out')
                elif 'lockstep stalled' in line and self.stalled is None:
                    # The plant keeps waiting for ever; the launcher ends the run instead.
                    self.stalled = line.split('lockstep stalled', 1)[1].lstrip(': ')
                elif 'scenario complete' in line:
                    self.plant_times['complete'] = now
                    self.plant_report = line.split('scenario complete', 1)[1].lstrip(': ')

    def _start(self, name: str, extra: Sequence[str] = ()) -> None:
        child = self.children[name]
        pid = child.start(extra)
        self.sink.info(f'started {name} pid {pid}')

    # ----------------------------------------------------------------- signals

    def _on_signal(self, signum: int, frame: object) -> None:
        # Only a flag: the main loop looks at it every few milliseconds, so a signal never
        # interrupts a half-done Popen or message take.
        if self.stop_signal is None:
            self.stop_signal = signum

    def _check_stop(self) -> None:
        if self.stop_signal is not None:
            raise _StopRequestedError()

    # ----------------------------------------------------------------- main loop

    def run(self) -> int:
        a = self.args
        self.sink.info(
            f'scenario {self.scenario_name} ({self.scenario.duration_s:g} s, '
            f'T_e = {1e3 * self.scenario.control_period_s:g} ms), controller {self.kind}, '
            f'mode {self.mode}; ROS_DOMAIN_ID={a.domain_id}, '
            f'ROS_AUTOMATIC_DISCOVERY_RANGE={a.discovery_range} '
            f'(export both to join with the ros2 tools)')
        self.sink.info(f'parameters: {" + ".join(str(f) for f in self.files)} + '
                       f'{self.overrides_path}')
        old = {s: signal.signal(s, self._on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
        self.t_start = time.monotonic()
        exit_code = EXIT_OK
        try:
            try:
                # The monitor joins the graph with the children's settings (rmw reads them
                # from the environment when the participant is created).
                os.environ['ROS_DOMAIN_ID'] = str(a.domain_id)
                os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = a.discovery_range
                if not a.no_monitor:
                    self.monitor = RunMonitor(self.scenario, a.domain_id)
                env = self._env()
                for name in self.nodes:
                    self.children[name] = Child(name, self._argv(name), env, self.sink,
                                                on_line=self._on_line)
                for name in self.nodes:
                    if name == 'plant' and self.monitor is not None:
                        # The plant waits for the monitor's subscriptions of its own topics
                        # (wait_for_subscribers), but the other nodes publish as soon as
                        # tick 0 reaches them: start the plant once the monitor is matched
                        # with their publishers too, so the metrics hold every tick.
                        if not self._wait_for_publishers():
                            break
                    self._check_stop()
                    self._start(name)
                exit_code = (self._watch() if self.failure is None else EXIT_NODE_FAILED)
            except _StopRequestedError:
                exit_code = 128 + (self.stop_signal or signal.SIGINT)
                self.sink.clear_status()
                name = signal.Signals(self.stop_signal or signal.SIGINT).name
                self.sink.info(f'{name} received: stopping the nodes')
            # Further signals during the stop sequence only hurry it along.
            for s in old:
                signal.signal(s, signal.SIG_IGN)
            self._shutdown()
        finally:
            for s, handler in old.items():
                signal.signal(s, handler)
        self._report(exit_code)
        if self.monitor is not None:
            self.monitor.close()
        if self._tmp is not None:
            self._tmp.cleanup()
        return exit_code if self.failure is None else EXIT_NODE_FAILED

    def _wait_for_publishers(self) -> bool:
        """Wait until the monitor is matched with every non-plant signal publisher."""
        assert self.monitor is not None
        deadline = time.monotonic() + self.args.startup_timeout
        while True:
            self._check_stop()
            if self._check_children():
                return False
            missing = self.monitor.unmatched_topics()
            if not missing:
                return True
            if time.monotonic() > deadline:
                self.failure = (f'the monitor found no publisher of {missing} within '
                                f'{self.args.startup_timeout:g} s; is the graph discovering '
                                '(domain id, discovery range)?')
                self.sink.info(f'error: {self.failure}')
                return False
            time.sleep(0.02)

    def _watch(self) -> int:
        a = self.args
        last_status = 0.0
        last_plain = time.monotonic()
        while True:
            self._check_stop()
            if self.monitor is not None:
                self.monitor.poll()
            now = time.monotonic()
            if self._check_children():
                return EXIT_OK if self.failure is None else EXIT_NODE_FAILED
            if self.monitor is not None:
                if (self.monitor.first_clock_wall is None
                        and now - self.t_start > a.startup_timeout):
                    self.failure = (f'no tick on /clock within {a.startup_timeout:g} s of the '
                                    'start; is the graph discovering (domain id, discovery '
                                    'range)?')
                    self.sink.info(f'error: {self.failure}')
                    return EXIT_NODE_FAILED
                if not a.quiet and now - last_status > 0.2:
                    last_status = now
                    text = self._progress_text()
                    if sys.stdout.isatty():
                        self.sink.status(text)
                    elif now - last_plain > 2.0:
                        last_plain = now
                        self.sink.info(text)
            time.sleep(0.005)

    def _progress_text(self) -> str:
        m = self.monitor
        assert m is not None
        total = self.scenario.duration_s
        rtf = m.real_time_factor()
        err = m.last_force_error_n
        return (f't = {m.sim_time_s:7.3f} / {total:g} s  ({100 * m.sim_time_s / total:5.1f} %)  '
                f'RTF {rtf:6.2f}x  |F_d - F_e| = {err:.3f} N')

    def _check_children(self) -> bool:
        """React to exited children; True when the run is over (complete or failed)."""
        if self.stalled is not None and self.failure is None:
            self.failure = f'lockstep stalled: {self.stalled}'
            self.sink.clear_status()
            self.sink.info(f'error: {self.failure}; stopping the nodes')
            return True
        for name, child in self.children.items():
            code = child.poll()
            if code is None:
                continue
            if name == 'plant' and code == 0:
                self.complete = True
                self.sink.clear_status()
                self.sink.info('plant exited with status 0: scenario complete')
                return True
            if name in self.restartable and child.restarts < self.args.max_restarts:
                child.join_output(1.0)
                child.restarts += 1
                self.sink.clear_status()
                self.sink.info(f'{name} (pid {child.pid}) exited with {describe_status(code)}; '
                               f'restart {child.restarts} of {self.args.max_restarts}')
                extra: list[str] = []
                if name == 'recorder' and self.mcap_path is not None:
                    # A restarted recorder must not overwrite the first part of the log.
                    path = self.mcap_path.with_name(
                        f'{self.mcap_path.stem}.part{child.restarts + 1}.mcap')
                    extra = ['-p', f'output_path:={path}']
                    self.extra_logs.append(path)
                self._start(name, extra)
                continue
            child.join_output(1.0)
            self.failure = (f'node {name!r} (pid {child.pid}) exited unexpectedly with '
                            f'{describe_status(code)}')
            self.sink.clear_status()
            self.sink.info(f'error: {self.failure}; stopping the other nodes')
            if self.args.quiet:  # its last words were not shown: show them now
                with self._lock:
                    tail = list(self.tails.get(name, []))
                for line in tail:
                    self.sink.info(line, name=name)
            return True
        return False

    def _drain(self, quiet_s: float = 0.3, max_s: float = 3.0) -> None:
        """Let the monitor take the last messages in flight."""
        if self.monitor is None:
            return
        deadline = time.monotonic() + max_s
        while time.monotonic() < deadline:
            self.monitor.poll()
            if time.monotonic() - self.monitor.last_message_wall > quiet_s:
                break
            time.sleep(0.01)

    def _shutdown(self) -> None:
        self.t_end = time.monotonic()
        self._drain()
        a = self.args
        log = self.sink.info
        others = [c for n, c in self.children.items() if n != 'recorder']
        self.outcomes = stop_children(others, grace_s=a.grace, log=log)
        recorder = self.children.get('recorder')
        if recorder is not None and recorder.running():
            # The recorder goes last, with time to write the chunk index and summary.
            time.sleep(0.2)
            self.outcomes.update(stop_children([recorder], grace_s=max(a.grace, 10.0),
                                               log=log))
        for name, child in self.children.items():
            child.join_output(1.0)
            if name not in self.outcomes:
                self.outcomes[name] = f'exited with {describe_status(child.poll())}'
        self._drain(quiet_s=0.05, max_s=0.5)

    # ----------------------------------------------------------------- report

    def _report(self, exit_code: int) -> None:
        self.sink.clear_status()
        wall = getattr(self, 't_end', time.monotonic()) - self.t_start
        metrics = self.monitor.metrics() if self.monitor is not None else None
        summary: dict[str, Any] = {
            'run': self.metadata,
            'scenario': self.scenario_name, 'controller': self.kind, 'mode': self.mode,
            'duration_s': self.scenario.duration_s,
            'control_period_s': self.scenario.control_period_s,
            'complete': self.complete, 'failure': self.failure, 'exit_code': exit_code,
            'wall_s': wall, 'nodes': getattr(self, 'outcomes', {}),
            'pids': {n: c.pid for n, c in self.children.items()},
            'restarts': {n: c.restarts for n, c in self.children.items()},
            'final_lines': dict(self.final_lines), 'metrics': metrics,
            'mcap': str(self.mcap_path) if self.mcap_path is not None else None,
        }
        if self.monitor is not None:
            m = self.monitor
            summary['diagnostics'] = m.diagnostics
            summary['ticks_observed_per_signal'] = {
                name: int(m.seen[:, col].sum()) for name, col in m._column.items()}
            summary['real_time_factor'] = m.real_time_factor()
            if m.first_clock_wall is not None and m.last_clock_wall is not None:
                summary['ticking_wall_s'] = m.last_clock_wall - m.first_clock_wall
                summary['ticks_seen_on_clock'] = int(round(
                    (m.sim_time_s - m.first_clock_sim) / self.scenario.control_period_s)) + 1
        if 'matched' in self.plant_times:
            summary['startup_s'] = self.plant_times['matched'] - self.t_start
        if {'matched', 'complete'} <= set(self.plant_times):
            run_s = self.plant_times['complete'] - self.plant_times['matched']
            ticks = self.scenario.ticks
            summary['plant_run_wall_s'] = run_s
            summary['ticks_per_s'] = ticks / run_s if run_s > 0 else math.nan
        summary['plant_report'] = self.plant_report
        for name, how in summary['nodes'].items():
            if 'SIGTERM' in how or 'SIGKILL' in how:
                self.sink.info(f'warning: {name} did not stop on SIGINT ({how})')
        if metrics is not None:
            from puma_force_ros.simulate import format_metrics_table

            print(format_metrics_table([metrics]), flush=True)
            if metrics['ticks_observed'] < metrics['ticks_expected']:
                self.sink.info(f"metrics over {metrics['ticks_observed']} of "
                               f"{metrics['ticks_expected']} ticks (the others were not "
                               'observed completely)')
        elif self.monitor is not None:
            self.sink.info('no metrics: fewer than two complete ticks were observed')
        if self.plant_report:
            self.sink.info(f'plant: {self.plant_report}')
        timing = f'wall time {wall:.2f} s'
        if 'startup_s' in summary:
            timing += f" (graph matched after {summary['startup_s']:.2f} s)"
        if 'ticks_per_s' in summary:
            rtf = self.scenario.control_period_s * summary['ticks_per_s']
            timing += (f", {summary['ticks_per_s']:.0f} control cycles/s, real-time factor "
                       f'{rtf:.2f}x')
        self.sink.info(timing)
        if self.mcap_path is not None:
            logs = [self.mcap_path, *self.extra_logs]
            for path in logs:
                fresh = path.exists() and path.stat().st_mtime >= self.wall_start - 1.0
                state = 'written' if fresh else ('not written (older file)' if path.exists()
                                                 else 'missing')
                self.sink.info(f'recording {state}: {path}')
        if self.args.summary_json is not None:
            self.args.summary_json.parent.mkdir(parents=True, exist_ok=True)
            self.args.summary_json.write_text(
                json.dumps(summary, indent=2, default=_json_default) + '\n')


def _json_default(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    return str(value)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the process exit status."""
    args = _parser().parse_args(argv)
    if args.list:
        for name in list_scenarios():
            print(name)
        return EXIT_OK
    launcher = Launcher(args)
    try:
        launcher.configure()
    except PumaForceError as exc:
        # One line, even when the cause (a YAML parser message) spans several.
        print('error: ' + ' '.join(str(exc).split()), file=sys.stderr)
        return EXIT_USAGE
    return launcher.run()


if __name__ == '__main__':
    sys.exit(main())
