"""What peers.py and canopy_peers.py share: the size of a pair of frames, read off frame A.

Imported from bench/, where run_peers.sh and run_canopy_peers.sh run both scripts.
"""

from __future__ import annotations


class FrameSize:
    """`height` and `width`, px, of frame A (`self.a`, an array of rows), for the dataclass of a
    pair of frames to inherit."""

    @property
    def height(self) -> int:
        return self.a.shape[0]

    @property
    def width(self) -> int:
        return self.a.shape[1]
