"""`identify`: measure the rig (experiments with the pendulum hanging, then a fit of the model)."""
