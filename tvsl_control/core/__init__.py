"""Pure numerical core: numpy and Pinocchio only, never rclpy."""
