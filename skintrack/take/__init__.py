"""Multi-view takes: layout (take.json or EasyMocap), init.json, streamed synchronised frames, writers."""

from skintrack.camera.formats.easymocap import write_easymocap_calibration
from skintrack.take.init import Placement, read_init, write_init
from skintrack.take.take import Take, TakeFrame, open_take
from skintrack.take.video import VideoWriter

__all__ = [
    "Placement",
    "Take",
    "TakeFrame",
    "VideoWriter",
    "open_take",
    "read_init",
    "write_easymocap_calibration",
    "write_init",
]
