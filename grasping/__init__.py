"""Closed-loop grasping with a Franka Panda, driven by pose estimates."""
