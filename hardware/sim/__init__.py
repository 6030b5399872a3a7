"""The simulated rig: a PyBullet world with an iiwa 7 R800, the probe/camera/needle-guide tool
and a compliant mannequin phantom, plus the simulated sensors and their error model."""
