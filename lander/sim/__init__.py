"""The simulation: equations 15-24 (dynamics) and the Mars lander environment."""
