"""The receiving half of a participant, free of sockets and devices.

`scheduler.LookAheadScheduler` turns FU and expression events into the
pose for any media time (eqs. 1-4, the max rule, late events eased in);
`playout.ReceiverPlayout` joins it to the jitter buffer, the Opus decoder
and the audio clock. The simulator that runs a whole call through both in
one process is measurement (`lipsynch.client.measurement.simulate`).
"""
