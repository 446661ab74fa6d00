"""EV defender: u = K x_hat with engagement threshold, saturation and safe hold/ramp fallbacks."""
