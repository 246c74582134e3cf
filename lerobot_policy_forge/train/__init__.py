"""Training with LeRobot's own loop, fed from memory: `forge-train` (same flags as lerobot-train)."""
