"""ROS 2 nodes of the graph (plant, ft_sensor, trajectory, controller, recorder): thin wrappers.

Each ``*_node`` module holds one ``Node`` subclass and its console-script ``main``;
`puma_force_ros.nodes.conversions` re-exports the message layer (`puma_force_ros.messages`),
every message <-> numpy conversion. What the nodes
share, by job: `puma_force_ros.nodes.node_parameters` declares and guards the parameters of
the schema in `puma_force_ros.parameters`; `puma_force_ros.nodes.endpoints` makes the loop's
publishers and subscriptions (its QoS, the direct take of queued messages);
`puma_force_ros.nodes.runtime` runs a node (executor, ``run_node``, /diagnostics, steady
timers, rejection counts). Importing this package imports neither rclpy nor messages.
"""
