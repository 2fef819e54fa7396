"""blfanbg_ros: BLF-ANBG manipulator control (Yang et al., Actuators 2022, 11, 127) for ROS 2 Jazzy.

The core (models, plant, gains, barrier, rbf, controllers, references,
integrator, simulation, metrics, schema) imports numpy and PyYAML only; the
``*_node`` modules are the thin rclpy adapters.
"""

__version__ = "0.1.0"
