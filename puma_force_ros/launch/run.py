"""One run of the graph: the plan, the children, the monitor, signals and the report.

`Launcher` composes the launch package: `puma_force_ros.launch.plan` (configuration),
`puma_force_ros.launch.supervisor` (child processes), `puma_force_ros.launch.monitor` (the
rclpy observer) and `puma_force_ros.launch.summary` (the report).
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
import contextlib
import os
from pathlib import Path
import signal
import sys
import threading
import time

import yaml

from puma_force_ros import graph
from puma_force_ros.errors import ConfigurationError
from puma_force_ros.launch.monitor import RunMonitor
from puma_force_ros.launch.plan import RunPlan, make_plan
from puma_force_ros.launch.summary import report_run
from puma_force_ros.launch.supervisor import Child, LogSink, describe_status, stop_children

__all__ = ['CONTAINER', 'EXIT_NODE_FAILED', 'EXIT_OK', 'EXIT_USAGE', 'Launcher']

#: The one child of ``--compose``: every node in one process (nodes/container.py).
CONTAINER = 'container'
CONTAINER_MODULE = 'puma_force_ros.nodes.container'
#: Every child runs through it (launch/gate.py): imports first, the node once released.
GATE_MODULE = 'puma_force_ros.launch.gate'

EXIT_OK = 0
EXIT_NODE_FAILED = 1
EXIT_USAGE = 2

#: The variable nodes/runtime.py watch_parent reads (kept literal: no rclpy import here).
PARENT_VARIABLE = 'PUMA_FORCE_ROS_PARENT_PID'

#: ``time.monotonic()`` when this module was imported (a phase of the launcher's start-up).
_IMPORTED_AT = time.monotonic()


def process_started_at() -> float | None:
    """The ``time.monotonic()`` [s] at which this process started (Linux: from
    /proc/self/stat, 10 ms resolution), or None where that cannot be read."""
    try:
        with open('/proc/self/stat', encoding='ascii') as stream:
            fields = stream.read().rsplit(')', 1)[1].split()
        age = time.clock_gettime(time.CLOCK_BOOTTIME) - int(fields[19]) / os.sysconf(
            'SC_CLK_TCK')
    except (OSError, IndexError, ValueError, AttributeError):
        return None
    return time.monotonic() - age


class _StopRequestedError(Exception):
    """Raised in the main loop once the launcher has received SIGINT or SIGTERM."""


class Launcher:
    """One run of the graph: children, monitor, signals and the final report."""

    def __init__(self, args: argparse.Namespace) -> None:
        self.args = args
        self.stop_signal: int | None = None
        self.children: dict[str, Child] = {}
        # The observer follows the plant's status; with signals (not --no-monitor) it is
        # also the monitor of progress and metrics.
        self.observer: RunMonitor | None = None
        self.monitor: RunMonitor | None = None
        self.plant_run_wall_s: float | None = None
        self.failure: str | None = None
        self.complete = False
        self.final_lines: dict[str, str] = {}
        self.extra_logs: list[Path] = []
        self.plant_times: dict[str, float] = {}
        self.tails: dict[str, list[str]] = {}
        self.stalled: str | None = None
        self.wall_start = time.time()
        self.plant_report = ''
        self.plant_health: dict[str, str] = {}
        #: Start-up and end-of-run phases: name -> ``time.monotonic()`` [s] (`phase`).
        self.phases: dict[str, float] = {}
        started = process_started_at()
        if started is not None:
            self.phases['process started'] = started
        self.phases['launcher imported'] = _IMPORTED_AT
        self._lock = threading.Lock()
        colour = (not args.no_colour and sys.stdout.isatty()
                  and os.environ.get('NO_COLOR') is None)
        self.sink = LogSink(sys.stdout, colour=colour, quiet=args.quiet)

    # ----------------------------------------------------------------- set-up

    def configure(self) -> None:
        """Resolve the scenario, validate every parameter, write the overrides file."""
        self.compose = bool(getattr(self.args, 'compose', False))
        if self.compose and self.args.restart.strip():
            raise ConfigurationError(
                '--restart cannot be used with --compose: the composed nodes share one '
                'process, so none can be restarted alone; drop one of the two options.')
        self.plan = make_plan(self.args)
        for name in RunPlan.__dataclass_fields__:
            setattr(self, name, getattr(self.plan, name))

    def _env(self) -> dict[str, str]:
        env = dict(os.environ)
        env['ROS_DOMAIN_ID'] = str(self.args.domain_id)
        env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = self.args.discovery_range
        env['PYTHONUNBUFFERED'] = '1'
        # Each node shuts down when its parent is no longer this process (a SIGKILLed
        # launcher): nodes/runtime.py watch_parent.
        env[PARENT_VARIABLE] = str(os.getpid())
        # One process per node: the launcher's prefix names the node; composed, the line must.
        env.setdefault('RCUTILS_CONSOLE_OUTPUT_FORMAT',
                       '[{severity}] [{time}] [{name}] {message}' if self.compose
                       else '[{severity}] [{time}] {message}')
        env['RCUTILS_COLORIZED_OUTPUT'] = '0'
        # Let the children import this very package, even from an uninstalled checkout.
        root = str(Path(__file__).resolve().parent.parent.parent)
        paths = [p for p in env.get('PYTHONPATH', '').split(os.pathsep) if p]
        if root not in paths:
            env['PYTHONPATH'] = os.pathsep.join([root, *paths])
        return env

    def _argv(self, node: str) -> list[str]:
        if node == CONTAINER:
            module = self.args.node_module.format(node=node, module=CONTAINER_MODULE).split()
            module += ['--nodes', ','.join(self.nodes)]
            warm = [CONTAINER_MODULE, *(graph.node(n).module for n in self.nodes)]
        else:
            module = self.args.node_module.format(
                node=node, module=graph.node(node).module).split()
            warm = [graph.node(node).module]
        # Through the gate: the node imports its code now, joins the graph once released.
        argv = [sys.executable, '-m', GATE_MODULE, ','.join(warm), *module, '--ros-args']
        if self.namespace != '/':
            # The whole graph, its clock included, in the namespace (graph.resolve).
            argv += ['-r', f'__ns:={self.namespace}',
                     '-r', f'/clock:={graph.resolve("/clock", self.namespace)}']
        for f in (*self.files, self.overrides_path):
            argv += ['--params-file', str(f)]
        return argv

    def _on_line(self, name: str, line: str) -> None:
        # Keep the last lines of each node (shown when it dies under --quiet).
        with self._lock:
            self.final_lines[name] = line
            tail = self.tails.setdefault(name, [])
            tail.append(line)
            del tail[:-30]

    def _poll(self) -> None:
        """Take what the observer has received; act on the plant's status messages."""
        if self.observer is None:
            return
        self.observer.poll()
        events, self.observer.plant_events = self.observer.plant_events, []
        for state, text, values, taken in events:
            # The sentence the plant logs, less its leading state words.
            detail = text.split(':', 1)[1].strip() if ':' in text else text
            if state == 'matched':
                self.plant_times.setdefault('matched', taken)
                self.phases.setdefault('tick 0', taken)
                if self.args.quiet:  # else the plant's own line is shown
                    self.sink.info('plant: graph matched, tick 0 is out')
            elif state == 'stalled' and self.stalled is None:
                # The plant keeps waiting for ever; the launcher ends the run instead.
                self.stalled = detail
            elif state == 'complete':
                self.plant_times['complete'] = taken
                self.phases.setdefault('complete', taken)
                self.plant_health = dict(values)
                self.plant_report = detail
                with contextlib.suppress(KeyError, ValueError):
                    self.plant_run_wall_s = float(values['run_wall_s'])
                # The run is over: the plant lingers (still spinning) until it is stopped,
                # so nothing waits for its exit (nodes/plant_node.py COMPLETE_LINGER_S).
                self.complete = True

    def phase(self, name: str) -> None:
        """Note that phase ``name`` is reached now (the first time only)."""
        self.phases.setdefault(name, time.monotonic())

    def _start(self, name: str, extra: Sequence[str] = ()) -> None:
        """(Re)start ``name``'s node now."""
        child = self.children[name]
        child.start(extra)
        self._release(name)

    def _release(self, name: str) -> None:
        """Let the gated process of ``name`` join the graph (its node starts now)."""
        child = self.children[name]
        child.release()
        self.sink.info(f'started {name} pid {child.pid}')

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
        for note in self.metadata.get('warnings', []):
            self.sink.info(f'warning: {note}')
        old = {s: signal.signal(s, self._on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
        self.t_start = time.monotonic()
        exit_code = EXIT_OK
        try:
            try:
                env = self._env()
                # Composed: one child, the container, holding every node (it ends as the
                # plant does); else one child per node. Each process starts now and imports
                # its code while the launcher checks the domain; none joins the graph before
                # it is released (launch/gate.py), so a refused run starts no node.
                for name in ([CONTAINER] if self.compose else self.nodes):
                    self.children[name] = Child(name, self._argv(name), env, self.sink,
                                                on_line=self._on_line, gated=True)
                    self._check_stop()
                    self.children[name].start()
                self.phase('processes spawned')
                # The monitor joins the graph with the children's settings (rmw reads them
                # from the environment when the participant is created).
                os.environ['ROS_DOMAIN_ID'] = str(a.domain_id)
                os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = a.discovery_range
                if not a.no_monitor:
                    # Its status subscription comes once it is matched with every publisher
                    # (_follow_status_when_matched): the plant holds tick 0 until then.
                    self.monitor = RunMonitor(self.scenario, a.domain_id,
                                              namespace=self.namespace, follow_status=False)
                self.observer = self.monitor or RunMonitor(self.scenario, a.domain_id,
                                                           signals=False,
                                                           namespace=self.namespace)
                self.phase('monitor created')
                self._refuse_shared_domain()
                self.phase('domain checked')
                # Every node at once, the plant too: their participants and discovery
                # overlap. The plant holds tick 0 until the launcher's status subscription
                # is matched (its wait_for_status_subscribers), made only once the monitor
                # is matched with every signal publisher, so the metrics hold every tick.
                for name in self.children if self.failure is None else ():
                    self._check_stop()
                    self._release(name)
                self.phase('nodes started')
                if self.failure is None and self._follow_status_when_matched():
                    exit_code = self._watch()
                exit_code = EXIT_NODE_FAILED if self.failure is not None else exit_code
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
        exit_code = self._report(exit_code if self.failure is None else EXIT_NODE_FAILED)
        if self.observer is not None:
            self.observer.close()
        if self._tmp is not None:
            self._tmp.cleanup()
        return exit_code

    def _refuse_shared_domain(self, namespace: str = '/') -> None:
        """Fail the run (before any child starts) when nodes of this graph already run on
        the domain in ``namespace``: two graphs there would drive each other."""
        assert self.observer is not None
        found = self.observer.graph_nodes_running(
            namespace, getattr(self.args, 'discovery_wait', 0.5))
        if found:
            self.failure = (f'nodes of this graph already run on ROS_DOMAIN_ID='
                            f'{self.args.domain_id}: {", ".join(found)}; stop them or pick '
                            'another --domain-id')
            self.sink.info(f'error: {self.failure}')

    def _follow_status_when_matched(self) -> bool:
        """Subscribe the plant's status once the monitor (if any) is matched with every
        non-plant signal publisher, which lets the plant start; False when the run failed
        (or a node ended) first."""
        if self.monitor is not None and not self._wait_for_publishers():
            return False
        assert self.observer is not None
        self.observer.follow_status()
        self.phase('status subscribed')
        return True

    def _wait_for_publishers(self) -> bool:
        """Wait until the monitor is matched, both ways, with every non-plant signal
        publisher (`RunMonitor.unmatched_topics`)."""
        assert self.monitor is not None
        deadline = time.monotonic() + self.args.startup_timeout
        while True:
            self._check_stop()
            if self._check_children():
                return False
            self.monitor.poll()  # the nodes' /diagnostics: unmatched_topics
            # Composed, the publishers share the plant's participant: it holds tick 0 until
            # it knows the status subscription, so until it knows the signal ones.
            missing = self.monitor.unmatched_topics(two_way=not self.compose)
            if not self.monitor.unmatched_topics(two_way=False):
                self.phase('signal publishers seen')
            if not missing:
                return True
            if time.monotonic() > deadline:
                self.failure = (f'the monitor found no publisher of {missing} that knows it '
                                f'(no publisher, or no /diagnostics of its node) within '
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
            self._poll()
            now = time.monotonic()
            if self.complete and self.failure is None:
                self.sink.clear_status()
                self.sink.info('plant: scenario complete (its status received); stopping '
                               'the nodes')
                return EXIT_OK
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
            if name in ('plant', CONTAINER) and code == 0:
                self.complete = True
                self.sink.clear_status()
                self.sink.info(f'{name} exited with status 0: scenario complete')
                return True
            if name in self.restartable and child.restarts < self.args.max_restarts:
                child.join_output(1.0)
                child.restarts += 1
                self.sink.clear_status()
                self.sink.info(f'{name} (pid {child.pid}) exited with {describe_status(code)}; '
                               f'restart {child.restarts} of {self.args.max_restarts}')
                extra: list[str] = []
                if name == 'recorder' and self.mcap_path is not None:
                    try:
                        extra = self._recorder_part(child.restarts + 1)
                    except OSError as exc:
                        self.failure = f'cannot restart the recorder: {exc}'
                        self.sink.info(f'error: {self.failure}; stopping the other nodes')
                        return True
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

    def _recorder_part(self, number: int) -> list[str]:
        """The arguments of a restarted recorder: part ``number`` of the log,
        ``<stem>.part<number>.mcap``, set by one more parameter file (loaded last, so it wins
        over the overrides file's output_path, which a ``-p`` would not)."""
        assert self.mcap_path is not None
        stem = self.mcap_path.stem
        path = self.mcap_path.with_name(f'{stem}.part{number}.mcap')
        params = self.overrides_path.with_name(f'{stem}.part{number}.overrides.yaml')
        doc = {'recorder': {'ros__parameters': {'output_path': str(path)}}}
        with open(params, 'x', encoding='utf-8') as stream:
            stream.write("# Generated by puma_force_ros.bringup: the restarted recorder's part.\n"
                         + yaml.safe_dump(doc))
        self.extra_logs.append(path)
        return ['--params-file', str(params)]

    def _drain(self, quiet_s: float = 0.3, max_s: float = 3.0, whole_s: float = 0.05) -> None:
        """Let the monitor take the last messages in flight: until nothing arrived for
        ``quiet_s`` [s], or, once the monitor holds every signal of every tick of a complete
        run, for ``whole_s`` [s]; at most ``max_s`` [s]."""
        if self.observer is None:
            return
        deadline = time.monotonic() + max_s
        while time.monotonic() < deadline:
            self._poll()
            quiet = time.monotonic() - self.observer.last_message_wall
            if quiet > quiet_s or (quiet > whole_s and self._monitor_whole()):
                break
            time.sleep(0.005)

    def _monitor_whole(self) -> bool:
        """Whether the run is complete and the monitor holds every signal of every tick."""
        return bool(self.complete and self.monitor is not None and self.monitor.seen.all())

    def _shutdown(self) -> None:
        self.t_end = time.monotonic()
        self.phase('run over')
        self._drain()
        self.phase('drained')
        a = self.args
        log = self.sink.info
        others = [c for n, c in self.children.items() if n != 'recorder']
        self.outcomes = stop_children(others, grace_s=a.grace, log=log)
        self.phase('others stopped')
        recorder = self.children.get('recorder')
        if recorder is not None and recorder.running():
            # The recorder goes last, with time to write the chunk index and summary.
            time.sleep(0.2)
            self.outcomes.update(stop_children([recorder], grace_s=max(a.grace, 10.0),
                                               log=log))
            self.phase('recorder stopped')
        for name, child in self.children.items():
            child.join_output(1.0)
            if name not in self.outcomes:
                self.outcomes[name] = f'exited with {describe_status(child.poll())}'
        self.phase('all stopped')
        self._drain(quiet_s=0.05, max_s=0.5)

    # ----------------------------------------------------------------- report

    def _report(self, exit_code: int) -> int:
        return report_run(self, exit_code)
