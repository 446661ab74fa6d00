"""Steps the New England 39-bus plant (ANDES nonlinear or full-order linear) in lock-step and publishes /clock and PMU frames."""
