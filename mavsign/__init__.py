"""MAVLink 2 signing done right, shared by the SITL and the companion (docs/SIGNING.md).

:mod:`mavsign.core` is the pure check (signature first, then the timestamp; only a frame that
passes both may be recorded); :mod:`mavsign.guard` the shell (one stream table per key across
links, initialised from the clock, persisted in a state file, plugged into pymavlink).
"""

from mavsign.core import Verdict, key_id, timestamp_at, verdict
from mavsign.guard import SigningGuard, SigningStateError, load_key_file, write_key_file

__all__ = [
    "SigningGuard",
    "SigningStateError",
    "Verdict",
    "key_id",
    "load_key_file",
    "timestamp_at",
    "verdict",
    "write_key_file",
]
