"""ROS 2 adapters: the nodes, their runtime and parameters."""
