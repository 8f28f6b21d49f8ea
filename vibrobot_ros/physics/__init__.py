"""ROS-free physics of the platform: actuation, contact, friction, motor, integration."""
