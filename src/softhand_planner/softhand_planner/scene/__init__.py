"""Scene-specific rules: the approach the task flies and the online scene filter of stored grasps."""
