"""ROS 2 nodes of the graph (plant, ft_sensor, trajectory, controller): thin rclpy wrappers.

Each ``*_node`` module holds one ``Node`` subclass and its console-script ``main``;
`puma_force_ros.nodes.conversions` re-exports the message layer (`puma_force_ros.messages`), and
`puma_force_ros.nodes.node_parameters` declares the parameters of the schema in
`puma_force_ros.parameters`. Importing this package imports neither rclpy nor messages.
"""
