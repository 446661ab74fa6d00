"""Discrete state observer on PMU frames: publishes the state estimate x_hat."""
