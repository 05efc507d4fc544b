"""Replay a run log: republish its messages, raw, with their original relative timing.

    python -m puma_force_ros.replay runs/wall_step.mcap
    python -m puma_force_ros.replay run.mcap --rate 4 --loop --topics '/controller/.*'
    python -m puma_force_ros.replay run.mcap --clock --clock-rate 200 --wait-for-subscribers 1
    python -m puma_force_ros.replay some_rosbag2_dir/ --start-paused

Messages are published as their recorded CDR bytes (``Publisher.publish(bytes)``: nothing is
deserialized), in log-time order, message i at ``(log_time_i - log_time_0) / rate`` after the
start. Any ``.mcap`` file or rosbag2 directory `puma_force_ros.io.McapLogReader` reads can be
replayed (our logs, ``ros2 bag`` bags, bags written with the ``rosbags`` library).

Options
-------
``--rate R``
    Speed factor (2 = twice as fast).
``--loop``
    Start again from the beginning at the end.
``--topics RE [RE ...]``
    Only topics matching one of the regular expressions (``re.fullmatch``).
``--start-offset S``
    Skip the first S seconds of the log.
``--clock``
    Publish /clock (rosgraph_msgs/Clock) holding the playback time, i.e. the log time being
    played (as ``ros2 bag play --clock``), ``--clock-rate`` times per second of wall time
    (0: once before every message). The recorded /clock topic is then not replayed.
``--start-paused``
    Wait for a step or resume before publishing anything.
``--wait-for-subscribers N``
    Start once the replay publishers have N matched subscriptions in total (summed over
    topics), or fail after ``--wait-timeout`` seconds (0: wait forever).

Pausing and stepping
--------------------
- topic ``/replay/pause`` (std_msgs/Bool): true pauses, false resumes;
- topic ``/replay/step`` (std_msgs/Empty): while paused, publish the next message;
- on an interactive terminal, stdin lines: Enter or ``s`` steps, ``p`` toggles pause,
  ``q`` quits.

After a pause or a step the timing continues from the message last published.

Exit status: 0 after the log was played or on Ctrl-C / SIGTERM, 1 when waiting for
subscribers timed out, 2 on a bad file or option (one ``error:`` line on stderr).
"""

from __future__ import annotations

import argparse
from collections.abc import Iterator, Sequence
import re
import sys
import threading
import time
from typing import Any
import warnings

import yaml

from puma_force_ros.errors import MessageDefinitionError, PumaForceError
from puma_force_ros.io.mcap_log import McapLogReader, RawMessage
from puma_force_ros.io.offline import PUBLISHER_DEPTH
from puma_force_ros.messages.common import message_class

__all__ = ['Player', 'main']

_NS = 1_000_000_000
_MAX_SLEEP_S = 0.02


class _StopPlaybackError(Exception):
    """Playback ends (Ctrl-C, SIGTERM, 'q')."""


def _qos_for(channel_metadata: dict[str, str]) -> Any:
    """Reliable keep-last QoS, best effort / transient local when every recorded offer was."""
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    profiles: list[dict[str, Any]] = []
    try:
        loaded = yaml.safe_load(channel_metadata.get('offered_qos_profiles', '') or '[]')
        if isinstance(loaded, list):
            profiles = [p for p in loaded if isinstance(p, dict)]
    except yaml.YAMLError:
        pass
    qos = QoSProfile(depth=PUBLISHER_DEPTH)
    if profiles and all(p.get('reliability') == 'best_effort' for p in profiles):
        qos.reliability = ReliabilityPolicy.BEST_EFFORT
    if profiles and all(p.get('durability') == 'transient_local' for p in profiles):
        qos.durability = DurabilityPolicy.TRANSIENT_LOCAL
    return qos


class Player:
    """Publishes the messages of a log with their relative timing.

    Parameters
    ----------
    reader : McapLogReader
        The open log.
    node : rclpy.node.Node
        Node to create the publishers and the pause/step subscriptions on.
    topics : sequence of str
        Regular expressions of the topics to replay (empty: all).
    rate : float
        Speed factor (> 0).
    start_offset_s : float
        Seconds of log time skipped at the start (>= 0).
    clock_rate_hz : float or None
        None: no /clock; 0: /clock before every message; > 0: /clock at that rate [Hz].
    start_paused : bool
        Begin paused.
    idle : callable, optional
        ``idle(seconds)`` waits at most that long while handling the node's callbacks (e.g.
        an executor's ``spin_once``); by default ``time.sleep``.

    Raises
    ------
    PumaForceError
        If no topic matches or a message type is not installed.
    """

    def __init__(
        self,
        reader: McapLogReader,
        node: Any,
        topics: Sequence[str] = (),
        rate: float = 1.0,
        start_offset_s: float = 0.0,
        clock_rate_hz: float | None = None,
        start_paused: bool = False,
        idle: Any = None,
    ) -> None:
        from std_msgs.msg import Bool, Empty

        self._reader = reader
        self._node = node
        self._rate = rate
        self._clock_rate = clock_rate_hz
        patterns = [re.compile(p) for p in topics]
        available = reader.topics()
        selected = {
            t: ty for t, ty in available.items()
            if (not patterns or any(p.fullmatch(t) for p in patterns))
            and not (clock_rate_hz is not None and t == '/clock')
        }
        if not selected:
            raise PumaForceError(
                f'No topic of {reader.path} matches {list(topics)}; its topics are '
                f'{sorted(available)}.'
            )
        # Topics of a type with no Python module here (the /tf and /tf_static a log carries
        # for 3D viewers: tf2_msgs has no PyPI wheel) are left out, with a warning.
        classes: dict[str, type] = {}
        for topic, type_name in sorted(selected.items()):
            try:
                classes[topic] = message_class(type_name)
            except MessageDefinitionError as exc:
                node.get_logger().warning(f'not replaying {topic}: {exc}')
        if not classes:
            raise PumaForceError(
                f'No topic of {reader.path} selected by {list(topics)} has an installed '
                f'message type; its topics are {sorted(available)}.'
            )
        metadata = reader.channel_metadata()
        self.publishers = {
            topic: node.create_publisher(cls, topic, _qos_for(metadata.get(topic, {})))
            for topic, cls in classes.items()
        }
        self._clock_pub = None
        if clock_rate_hz is not None:
            from rosgraph_msgs.msg import Clock

            self._clock_pub = node.create_publisher(Clock, '/clock', PUBLISHER_DEPTH)
        first = next(iter(reader.messages()), None)
        self._log_start_ns = first.log_time_ns if first is not None else 0
        self._start_ns = self._log_start_ns + int(round(start_offset_s * _NS))
        self._idle = idle if idle is not None else time.sleep
        self._lock = threading.Lock()
        self._paused = start_paused
        self._steps = 0
        self._quit = False
        node.create_subscription(Empty, '/replay/step', lambda _m: self.step(), 10)
        node.create_subscription(Bool, '/replay/pause', lambda m: self.set_paused(m.data), 10)
        self.published = 0

    # ------------------------------------------------------------------ control

    def step(self) -> None:
        """Publish one message while paused."""
        with self._lock:
            self._steps += 1

    def set_paused(self, paused: bool) -> None:
        """Pause or resume."""
        with self._lock:
            self._paused = bool(paused)

    def toggle_pause(self) -> None:
        """Pause when playing, resume when paused."""
        with self._lock:
            self._paused = not self._paused

    def quit(self) -> None:
        """Stop playback."""
        with self._lock:
            self._quit = True

    # ------------------------------------------------------------------ playback

    def subscription_count(self) -> int:
        """Matched subscriptions summed over the replay publishers (and /clock)."""
        publishers = [*self.publishers.values(), self._clock_pub]
        return sum(p.get_subscription_count() for p in publishers if p is not None)

    def _messages(self) -> Iterator[RawMessage]:
        return self._reader.messages(sorted(self.publishers), start_ns=self._start_ns)

    def _publish_clock(self, log_ns: int) -> None:
        from puma_force_ros.messages.encode import clock_msg

        assert self._clock_pub is not None
        self._clock_pub.publish(clock_msg(max(0, log_ns)))

    def play(self, loop: bool = False, ok: Any = lambda: True) -> int:
        """Play the log (again and again with ``loop``); return the messages published."""
        while True:
            self._play_once(ok)
            if not loop or self._quit or not ok():
                return self.published

    def _play_once(self, ok: Any) -> None:
        anchor_wall: int | None = None  # wall time [ns] at which anchor_log is due
        anchor_log = 0
        next_clock = time.monotonic_ns()
        clock_period = (
            int(_NS / self._clock_rate) if self._clock_rate else 0
        )
        for message in self._messages():
            if anchor_wall is None:
                anchor_wall, anchor_log = time.monotonic_ns(), message.log_time_ns
            while True:
                if self._quit or not ok():
                    raise _StopPlaybackError
                if self._paused:
                    with self._lock:
                        stepping = self._steps > 0
                        if stepping:
                            self._steps -= 1
                    # Timing resumes from this message, not from the wall clock.
                    anchor_wall = time.monotonic_ns()
                    anchor_log = message.log_time_ns
                    if stepping:
                        break
                    self._idle(_MAX_SLEEP_S)
                    continue
                now = time.monotonic_ns()
                due = anchor_wall + int((message.log_time_ns - anchor_log) / self._rate)
                if clock_period and now >= next_clock:
                    self._publish_clock(anchor_log + int((now - anchor_wall) * self._rate))
                    next_clock = now + clock_period
                if now >= due:
                    break
                wake = min(due, next_clock) if clock_period else due
                self._idle(min(_MAX_SLEEP_S, max(0, wake - now) / _NS))
            if self._clock_pub is not None and not clock_period:
                self._publish_clock(message.log_time_ns)
            self.publishers[message.topic].publish(message.data)
            self.published += 1


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog='python -m puma_force_ros.replay',
        description='Republish a recorded run (MCAP file or rosbag2 directory) with its '
        'original timing.',
    )
    p.add_argument('file', help='.mcap file or rosbag2 directory')
    p.add_argument('--rate', type=float, default=1.0, help='speed factor (default 1)')
    p.add_argument('--loop', action='store_true', help='replay again at the end')
    p.add_argument('--topics', nargs='+', default=[], metavar='RE',
                   help='only topics matching these regular expressions')
    p.add_argument('--start-offset', type=float, default=0.0, metavar='S',
                   help='skip the first S seconds of the log')
    p.add_argument('--clock', action='store_true',
                   help='publish /clock from the log time (the recorded /clock is dropped)')
    p.add_argument('--clock-rate', type=float, default=100.0, metavar='HZ',
                   help='/clock rate [Hz] of wall time; 0 = before every message (default 100)')
    p.add_argument('--start-paused', action='store_true',
                   help='start paused (step: /replay/step or Enter; resume: /replay/pause false'
                   ' or p)')
    p.add_argument('--wait-for-subscribers', type=int, default=0, metavar='N',
                   help='start once N subscriptions are matched in total')
    p.add_argument('--wait-timeout', type=float, default=0.0, metavar='S',
                   help='give up waiting for subscribers after S seconds (0: never)')
    p.add_argument('--quiet', action='store_true', help='no summary line')
    return p


def _check_args(p: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    if not args.rate > 0.0:
        p.error(f'--rate must be positive, got {args.rate}')
    if not args.start_offset >= 0.0:
        p.error(f'--start-offset must be >= 0, got {args.start_offset}')
    if not args.clock_rate >= 0.0:
        p.error(f'--clock-rate must be >= 0, got {args.clock_rate}')
    if args.wait_for_subscribers < 0 or args.wait_timeout < 0.0:
        p.error('--wait-for-subscribers and --wait-timeout must be >= 0')
    for pattern in args.topics:
        try:
            re.compile(pattern)
        except re.error as exc:
            p.error(f'--topics {pattern!r} is not a regular expression: {exc}')


def _stdin_commands(player: Player) -> None:
    for line in sys.stdin:
        command = line.strip().lower()
        if command in ('', 's'):
            player.step()
        elif command == 'p':
            player.toggle_pause()
        elif command == 'q':
            player.quit()
            return


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    from rclpy.utilities import remove_ros_args

    raw_args = list(sys.argv[1:] if argv is None else argv)
    parser = _parser()
    args = parser.parse_args(remove_ros_args(['replay', *raw_args])[1:])
    _check_args(parser, args)
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter('always')
            reader = McapLogReader(args.file, parts=True)
        for warning in caught:
            print(f'warning: {warning.message}', file=sys.stderr)
    except PumaForceError as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 2
    with reader:
        return _run(args, raw_args, reader)


def _run(args: argparse.Namespace, raw_args: list[str], reader: McapLogReader) -> int:
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    rclpy.init(args=['replay', *raw_args])
    node = None
    executor = None
    try:
        node = rclpy.create_node('replay')
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        try:
            player = Player(
                reader, node, args.topics, args.rate, args.start_offset,
                args.clock_rate if args.clock else None, args.start_paused,
                idle=lambda seconds: executor.spin_once(timeout_sec=seconds),
            )
        except PumaForceError as exc:
            print(f'error: {exc}', file=sys.stderr)
            return 2
        if sys.stdin is not None and sys.stdin.isatty():
            threading.Thread(target=_stdin_commands, args=(player,), daemon=True).start()
            print('replay: Enter/s = step (when paused), p = pause/resume, q = quit',
                  file=sys.stderr)
        if args.wait_for_subscribers:
            deadline = time.monotonic() + args.wait_timeout if args.wait_timeout else None
            while player.subscription_count() < args.wait_for_subscribers:
                if not rclpy.ok():
                    return 0
                if deadline is not None and time.monotonic() > deadline:
                    print(
                        f'error: only {player.subscription_count()} of '
                        f'{args.wait_for_subscribers} subscriptions matched within '
                        f'{args.wait_timeout:g} s.', file=sys.stderr)
                    return 1
                executor.spin_once(timeout_sec=0.01)
        start = time.monotonic()
        try:
            player.play(args.loop, ok=rclpy.ok)
        except _StopPlaybackError:
            pass
        if not args.quiet:
            print(
                f'replay: published {player.published} messages on {len(player.publishers)} '
                f'topics in {time.monotonic() - start:.2f} s', file=sys.stderr)
        _wait_delivered(player)
        return 0
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    except PumaForceError as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 2
    finally:
        if executor is not None:
            executor.shutdown(timeout_sec=1.0)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


def _wait_delivered(player: Player, timeout_s: float = 5.0) -> None:
    """Give reliable publishers a moment to hand over what they still hold."""
    for publisher in player.publishers.values():
        wait = getattr(publisher, 'wait_for_all_acked', None)
        if wait is None:
            return
        from rclpy.duration import Duration

        try:
            wait(Duration(seconds=timeout_s))
        except Exception:  # noqa: BLE001 - best effort publishers, shut-down context
            return


if __name__ == '__main__':
    sys.exit(main())
