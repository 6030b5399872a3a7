"""Algorithms: registration, planning, control, detection, clustering, needle planning and
evaluation. Never imports ``autobiopsy.hardware``: devices are reached through their ports."""
