"""A Python SITL that behaves on the wire like PX4 SITL: airframe, autopilot, camera, platform."""
