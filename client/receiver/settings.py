"""The call's jitter settings, defined once.

The receiving core builds its jitter buffer from `CALL_JITTER`, and the
golden vectors record the same settings for the web participant
(`server/web/static/js/playout.js` keeps the floor and ceiling in step).
"""

from __future__ import annotations

from dataclasses import dataclass

from lipsynch.client.media.jitter import JitterBuffer
from lipsynch.client.media.opus import FRAME_DURATION


@dataclass(frozen=True)
class JitterSettings:
    """How a received audio stream is buffered against jitter."""

    #: seconds of audio per packet
    frame: float
    #: the floor of the buffer's target delay (s); the scheduler's look-ahead raises it (`ReceiverPlayout`)
    min_delay: float
    #: the most audio buffered (s): beyond it a late packet is concealed, so a machine or network
    #: too slow to keep up costs glitches, never a delay that keeps growing
    max_delay: float

    def buffer(self) -> JitterBuffer:
        """A jitter buffer with these settings."""
        return JitterBuffer(self.frame, min_delay=self.min_delay, max_delay=self.max_delay)


#: The settings of a call's receiving side.
CALL_JITTER = JitterSettings(frame=FRAME_DURATION, min_delay=0.10, max_delay=0.30)
