"""Profiles: YAML files that select a plugin and its parameters for every slot."""

from autobiopsy.profiles.loader import find_profile, load_profile, load_raw, validate_files
from autobiopsy.profiles.schema import CameraView, Devices, Profile, Slot, Stages, Workflow

__all__ = [
    "CameraView",
    "Devices",
    "Profile",
    "Slot",
    "Stages",
    "Workflow",
    "find_profile",
    "load_profile",
    "load_raw",
    "validate_files",
]
