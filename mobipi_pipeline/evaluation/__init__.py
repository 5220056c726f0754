"""Policy evaluation: rollouts from any base pose in any scene, and spatial feasibility."""
