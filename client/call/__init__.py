"""One participant of a call, as asyncio and device adapters around the pure cores.

`participant.Participant` runs the tasks: `link` (the reconnecting websocket),
`sender` (blocks to messages), the receive loop feeding
`lipsynch.client.receiver.core.ReceiverCore`, `playout_loop.PlayoutLoop`
(the audio clock and display slots in real time), `audio_out` (the sound
card), `sinks` and `render_process` (where the face is drawn, recorded or
shown), `expression_sources` and `face_transfer` (the face model sent and
received). The pure halves live in `lipsynch.client.media` and
`lipsynch.client.receiver`.
"""
