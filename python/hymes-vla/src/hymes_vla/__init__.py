"""hymes-vla: LeRobot's pi0, pi0.5 and SmolVLA served over hymes-velocity/1, one Euler step at a
time (host/policy/VELOCITY_PROTOCOL.md)."""

__version__ = "0.1.0"
