"""Pure algorithms and the world model: numpy, OpenCV, torch, filterpy; never rclpy."""
