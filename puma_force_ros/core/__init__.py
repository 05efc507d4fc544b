"""ROS-free numpy core: model, environments, references, control laws, network, simulator."""
