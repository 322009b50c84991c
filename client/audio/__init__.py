"""Audio sources for the sender: files and the microphone, in stamped blocks."""

from .blocks import RATE, AudioBlock, blocks_of

__all__ = ["RATE", "AudioBlock", "blocks_of"]
