"""Typed reading of mission files (TOML).

A mission file is one TOML document whose top-level tables belong to the
packages that read them: the SITL reads ``[vehicle]``, ``[platform]``,
``[disturbances]``, ``[sensors]``, ``[battery]``, ``[camera]``, ``[link]``, ``[autopilot]``;
the companion reads ``[companion]`` and its sub-tables; the missions runner
reads ``[mission]``.  Each package binds its own tables into its own frozen
dataclasses with :func:`bind`, so no package imports another to read a
mission.  This module knows nothing about any of them: it only turns TOML
tables into typed, validated configs and refuses bad input with the file,
the dotted key and the reason, and carries a config's fields into narrower
dataclasses by name (:func:`fields_from`).
"""

from missionfile.binding import Mission, MissionFileError, bind, load, loads
from missionfile.fields import fields_from

__all__ = ["Mission", "MissionFileError", "bind", "fields_from", "load", "loads"]
