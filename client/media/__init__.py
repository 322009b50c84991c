"""The receiver's media path: Opus on the wire, the jitter buffer and the audio clock.

Everything here except the Opus codec and the device clock is pure and
synchronous: `JitterBuffer` and `VirtualAudioClock` are driven by the times
they are given, so the same objects run a simulation as fast as possible, a
loopback call paced in real time, or a test with a manual clock.
"""
