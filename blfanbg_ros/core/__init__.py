"""ROS-free core: arms, drive, plant, controllers, references, constraints, metrics, simulation (numpy only)."""
