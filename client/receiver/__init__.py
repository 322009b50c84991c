"""The receiving half of a participant, free of sockets and devices.

`core.ReceiverCore` takes every message, dispatches it once by its type and
reports what its caller must act on (a reply, a peer joined or left, a face
chunk, a relay error); `latency.LatencyLog` holds its stage stamps and
`settings.CALL_JITTER` the call's jitter settings.
`scheduler.LookAheadScheduler` turns FU and expression events into the
pose for any media time (eqs. 1-4, the max rule, late events eased in);
`playout.ReceiverPlayout` joins it to the jitter buffer, the Opus decoder
and the audio clock; `pacing` and `render_scale` decide which display slot
to draw next and how large. With `lipsynch.client.media` this is the
sans-I/O pair; `lipsynch.client.call` holds the asyncio adapters. The
simulator that runs a whole call through it in one process is measurement
(`lipsynch.client.measurement.simulate`).
"""
