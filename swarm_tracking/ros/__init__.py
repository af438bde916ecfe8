"""The thin rclpy shell shared by the nodes: QoS, message conversion, parameters."""
