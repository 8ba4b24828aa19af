"""A local camera for real hardware: OpenCV VideoCapture (a device or a video file) as frames
for the same vision front end that the MAVLink image stream feeds.

Each :meth:`VideoCaptureSource.read` gives a :class:`companion.vision.GreyFrame` stamped on
the autopilot clock: for a live device, ``clock()`` (the daemon's estimate of the autopilot
time, e.g. from the latest ATTITUDE) when the frame is delivered minus ``exposure_offset_s`` (the camera's
exposure-to-delivery latency); for a file, ``start_t_s`` plus the frame's own timestamp in the
file. The intrinsics of a local camera are not on the wire: give them in
``[companion.vision.intrinsics]``. :func:`pump` feeds one frame to a ``VisionFrontEnd``.
"""

from __future__ import annotations

from collections.abc import Callable

import cv2

from companion.measurements import VisionFix
from companion.vision import GreyFrame, VisionFrontEnd


class CameraSourceError(RuntimeError):
    """The camera or video file cannot be opened or read."""


class VideoCaptureSource:
    """Frames from ``cv2.VideoCapture(source)``; see the module docstring for the time stamps."""

    def __init__(
        self,
        source: int | str,
        clock: Callable[[], float] | None = None,
        exposure_offset_s: float = 0.0,
        start_t_s: float = 0.0,
    ) -> None:
        self.source = source
        self.clock = clock
        self.exposure_offset_s = exposure_offset_s
        self.start_t_s = start_t_s
        self._cap = cv2.VideoCapture(source)
        if not self._cap.isOpened():
            self._cap.release()
            raise CameraSourceError(
                f"cannot open camera source {source!r}: check the device index or the video file path"
            )
        fps = self._cap.get(cv2.CAP_PROP_FPS)
        self.fps = fps if fps and fps > 0 else 30.0
        self.frames_read = 0

    def read(self) -> GreyFrame | None:
        """The next frame as grey, or None at the end of a file (or a failed grab)."""
        ok, img = self._cap.read()  # blocks until a live camera delivers the next frame
        if not ok or img is None:
            return None
        grab_t = self.clock() if self.clock is not None else None
        if img.ndim == 3:
            img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        seq = self.frames_read
        self.frames_read += 1
        if grab_t is not None:
            t_s = grab_t - self.exposure_offset_s
        else:
            pos_ms = self._cap.get(cv2.CAP_PROP_POS_MSEC)
            t_s = self.start_t_s + (pos_ms / 1000.0 if pos_ms > 0 or seq == 0 else seq / self.fps)
        return GreyFrame(seq, t_s, img)

    def close(self) -> None:
        self._cap.release()

    def __enter__(self) -> VideoCaptureSource:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def pump(source: VideoCaptureSource, front_end: VisionFrontEnd) -> tuple[bool, VisionFix | None]:
    """Read one frame into the front end: (a frame was read, the fix if one came out now)."""
    frame = source.read()
    if frame is None:
        return False, None
    return True, front_end.on_grey_frame(frame)
