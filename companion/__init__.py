"""The companion computer: vision, observer, guidance, homing control and the landing supervisor.

Talks MAVLink to a PX4-style autopilot; never imports ``sitl``.
"""
