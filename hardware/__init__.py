"""Devices: the PyBullet rig and the real adapters (KST iiwa, Dynamixel guide, PLUS/OpenIGTLink
ultrasound, RealSense). Never imports ``autobiopsy.plugins``."""
