"""EV-Shield offline numerics (no ROS import anywhere in this package).

Modules
-------
linear      LinearModel: x' = Ax + Bu + Bd w, y = Cx + Du + Dd w, with units.
grid        GridCase: the New England 39-bus ANDES case, stepped and linearized.
modes       Modal analysis of a LinearModel.
reduction   Hankel singular values and balanced truncation.
observer    Riccati observer gain L, continuous and discrete.
lmi         H2 / Hinf / mixed state-feedback synthesis by LMIs.
verify      Independent verification of a gain.
margins     Disk margins at the plant input.
gainfile    Versioned gain files (arrays + JSON sidecar).
"""

__version__ = "0.1.0"
