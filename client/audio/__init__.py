"""Audio sources for the sender: files and the microphone, in stamped blocks."""

from .blocks import RATE, AudioBlock, blocks_of
from .files import read_audio_file
from .sources import FileAudioSource, MicrophoneSource, MonotonicClock, list_devices

__all__ = [
    "RATE",
    "AudioBlock",
    "FileAudioSource",
    "MicrophoneSource",
    "MonotonicClock",
    "blocks_of",
    "list_devices",
    "read_audio_file",
]
