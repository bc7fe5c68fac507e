"""ROS 2 layer of the eye-orbit model (nodes, message conversion); added later."""
