"""One thin rclpy node per file: parse messages, call swarm_tracking.core, publish."""
