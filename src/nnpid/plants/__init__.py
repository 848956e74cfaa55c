"""Plants: what the controller's commands act on (kinematic model now, physics engines later)."""
