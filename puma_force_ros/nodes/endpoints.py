"""Endpoints of the control loop: its QoS, publishers and subscriptions with few event
handlers, and the direct take of what is already queued (inputs and the /clock of
use_sim_time) so that one executor wake-up handles a whole tick.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any

from rclpy.event_handler import (
    PublisherEventCallbacks,
    QoSRequestedIncompatibleQoSInfo,
    SubscriptionEventCallbacks,
)
from rclpy.node import Node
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

__all__ = [
    'LOOP_QOS',
    'QUEUED_BATCH',
    'LoopEndpoints',
    'clock_subscription',
    'take_clock',
    'take_queued',
]

#: At most this many queued messages of one topic are taken per executor wake-up.
QUEUED_BATCH = 16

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
