"""One participant of a call, as asyncio tasks around the sender and receiver cores.

    link (websocket, reconnecting) <- sender: source -> SenderCore -> Audio, Ping, Expr
                                   <- analysis worker thread -> SenderCore.fus -> Fu, Expr
                                   -> receiver: ReceiverCore (jitter buffer, scheduler)
                                      -> PlayoutLoop (audio clock, display slots) -> sink

Every message received goes to `ReceiverCore.on_message`, which dispatches it
by type; this loop acts only on what the core reports (a reply to send, the
peer joining or leaving, a chunk of the peer's face, the relay's errors).

When it ends: sending is done when the source is exhausted and the last
FUs are out (a microphone never is); receiving is done when the peer has
left (said bye, or went away and did not come back within `peer_return`
seconds: it may be reconnecting through another relay), or its stream has
ended (its last FU came with its end, which a sender sends once its source
is exhausted) and nothing more came for `idle_end` seconds, and everything
received has been played. A live link that merely goes silent (a stalled
TCP connection, a peer starved of CPU) never ends the call: the silence
alone cannot tell a stall from an end. A participant with a source
waits for its peer up to `wait_peer` seconds before it starts sending, so
nothing it says is lost to an empty room. Ctrl-C, or closing the window,
ends the call at once, with a bye.

The caller's own face (a `.face` file) goes to each peer as it joins,
before any audio. The peer's face is built as soon as its last chunk is in
(in the render process, when the sink has one), and the start of playout
waits for it: from its first chunk until it is shown, at most `face_wait`
(`FACE_WAIT`, 1 s) past the moment playout would have started, so the first frame of
the call shows the peer's own face. Once playout has started nothing waits
(a peer that comes back mid-call is shown with the default head until its
face is built); a face that cannot be built, or is not ready in time, leaves
the default head, and the participant says so.

With `self_view`, a participant that sends also shows its own face as the
peer sees it, small in a corner of its window or recording (`SelfView`,
fed with every FU, expression and head message as it goes, and with each
block's capture); "self-view" from the window's key V hides and shows it.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import AsyncIterable, Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal

from lipsynch.client.audio.blocks import AudioBlock
from lipsynch.client.receiver.core import (
    FaceChunkArrived,
    PeerArrived,
    PeerGone,
    PeerMuted,
    ReceiverCore,
    Reply,
    Report,
    ServerError,
    Welcomed,
)
from lipsynch.client.receiver.latency import LatencyLog
from lipsynch.common import wire
from lipsynch.common.errors import CallError, InvalidField, PeerLeft
from lipsynch.common.events import ExpressionEvent, FuEvent
from lipsynch.common.head_pose import Sample

from .face_transfer import FaceAssembler, PeerFace, load_peer_face
from .head_pose_sender import HeadScript
from .link import CallLink, LinkClosed
from .playout_loop import AudioOut, FrameSink, PlayoutLoop
from .self_view import SelfView
from .sender import Analysis, SenderCore

if TYPE_CHECKING:
    from lipsynch.client.camera.source import CameraFeed

log = logging.getLogger("lipsynch.call")

#: "head": this party turns its peer's head (`wire.HeadPose` goes only to a peer that says so);
#: "face_params": it reads a camera's frames as `wire.FaceParams` (others get `expr` and `head`).
CAPABILITIES = ("audio:opus", "fu", "expr", "probe", "head", "face_params")
#: The hello's face of a caller that sends its `.face` file (the peer gets ready for its chunks).
FITTED_FACE = "fitted"
#: How the relay words a peer that went away without a bye (it may come back, through another relay).
_ABRUPT = ("peer disconnected", "peer's relay")
#: The shortest time between two FU batches (two or three analysis steps).
FU_BATCH_GAP = 0.05
#: How long past its time the start of playout waits for the peer's face being built (never mid-call).
FACE_WAIT = 1.0
#: How long after the last audio of a peer that left its face stays (the frames of that audio).
FACE_AFTER_LAST_WORD = 0.25
#: How long a recording as the camera (`--video`) waits for its face tracker before the audio starts
#: (0.9 s on a quiet machine; up to 10 s measured under load).
TRACKER_WAIT_S = 20.0


@dataclass
class ParticipantOptions:
    #: The relay, or several relays sharing rooms (tried in turn when one fails).
    server: str | Sequence[str]
    room: str
    token: str
    party: str = "lipsynch"
    fps: float = 30.0
    auto_expressions: bool = True
    script: Sequence[ExpressionEvent] = ()
    #: key poses of a scripted head (`HeadScript`; none: the head moves only as a tracker says)
    head_script: Sequence[Sample] = ()
    wait_peer: float = 30.0
    idle_end: float = 1.5
    #: A peer whose connection broke (not a bye) may come back through another relay this long.
    peer_return: float = 5.0
    reconnect_give_up: float = 30.0
    seed: int = 7
    probe_every: int = 5
    #: How long past its time the start of playout may wait for the peer's face (`FACE_WAIT`).
    face_wait: float = FACE_WAIT
    #: Show this party's own face as the peer sees it, small in a corner (needs a source and a sink
    #: that draws it: `render_process.ProcessSink`).
    self_view: bool = False


@dataclass
class ParticipantResult:
    sent_blocks: int = 0
    received_audio: int = 0
    frames_shown: int = 0
    reconnects: int = 0
    peer_left: str | None = None
    bytes_sent: dict[str, int] = field(default_factory=dict)
    messages_sent: dict[str, int] = field(default_factory=dict)
    bytes_received: dict[str, int] = field(default_factory=dict)
    media_seconds_sent: float = 0.0
    ended_by: str = ""
    #: bytes of the face model the peer sent (0: none came)
    peer_face_bytes: int = 0
    #: seconds from the start of `run` until the last chunk of the peer's face was in
    peer_face_arrived_after: float | None = None
    #: seconds from the start of `run` until the peer's face was built and handed to the sink
    peer_face_ready_after: float | None = None
    #: seconds the build of the peer's face took where it was built (the render process, or a worker)
    peer_face_build_s: float | None = None
    #: whether the peer's face was shown before playout started (None: no face was built)
    peer_face_from_start: bool | None = None
    #: seconds from the start of `run` until the first audio of the peer was played (None: none was)
    first_audio_after: float | None = None
    #: how long the start of playout waited for the peer's face past its time
    start_held_s: float = 0.0


class Participant:
    """Runs one party: connects, sends its source (if any), plays and shows the peer (if a sink)."""

    def __init__(
        self,
        options: ParticipantOptions,
        *,
        source: AsyncIterable[AudioBlock] | None,
        analysis: Callable[[], Analysis] | None = None,
        sink: FrameSink | None = None,
        latency: LatencyLog | None = None,
        receive: bool = True,
        audio_out: AudioOut | None = None,
        on_state: Callable[[str], None] | None = None,
        now: Callable[[], float] = time.monotonic,
        wall: Callable[[], float] = time.time,
        own_face: bytes | None = None,
        camera: CameraFeed | None = None,
    ) -> None:
        self.options = options
        #: the caller's camera (expressions and head pose from the face; no picture is sent)
        self.camera = camera
        #: whether the peer turns a head (its hello's capabilities said "head")
        self._peer_turns_head = False
        #: whether the peer reads the camera's frames as `face_params` (its hello said so)
        self._peer_reads_params = False
        self.source = source
        self.analysis_factory = analysis
        self.sink = sink
        self.receive = receive
        self.latency = latency or LatencyLog()
        self.now = now
        self.wall = wall
        self.on_state = on_state or (lambda s: None)
        # a face other than "default": its chunks will follow, and the peer may get ready for them
        face = FITTED_FACE if own_face else "default"
        hello = wire.Hello(options.room, options.token, options.party, capabilities=CAPABILITIES, face=face)
        self.link = CallLink(
            options.server, hello, give_up_after=options.reconnect_give_up, on_state=self._link_state
        )
        self.sender = (
            SenderCore(
                auto_expressions=options.auto_expressions,
                script=options.script,
                seed=options.seed,
                head_script=HeadScript(list(options.head_script)) if options.head_script else None,
                probe_every=options.probe_every,
            )
            if source is not None
            else None
        )
        if camera is not None and self.sender is not None and camera.on_pose is None:
            camera.on_pose = self.sender.head.put  # from the camera's thread; the send loop takes them
        self.receiver = ReceiverCore(self.latency, fps=options.fps, now=now)
        self.playout = (
            PlayoutLoop(
                self.receiver,
                sink,
                fps=options.fps,
                now=now,
                audio_out=audio_out,
                on_warning=lambda text: self.on_state(f"warning: {text}"),
            )
            if receive
            else None
        )
        self.result = ParticipantResult()
        self._peer_present = asyncio.Event()
        self._sending_done = asyncio.Event()
        self._stop = asyncio.Event()
        self._peer_left_at = 0.0
        self._keys: asyncio.Queue[str] = asyncio.Queue()
        #: the microphone muted (`toggle_mute`): no audio, probes, expressions or FUs go, the peer is told
        self.muted = False
        self._mute_media = 0.0  # the media time the last mute or unmute took effect
        self._resumed_at = 0.0  # the unmute's: blocks and FUs from before it stay unsent
        self._newest_block_end = 0.0
        self._sends: set[asyncio.Task[None]] = set()
        self._loop: asyncio.AbstractEventLoop | None = None
        #: the caller's `.face` file, sent once to each peer that joins
        self.own_face = own_face
        self._face_chunks = wire.face_chunks(own_face) if own_face else []
        self._face_sent_to: str | None = None
        self._face_in = FaceAssembler()
        self.peer_face: PeerFace | None = None
        self._face_tasks: set[asyncio.Task[None]] = set()
        self._face_epoch = 0  # a face started to arrive (a later one replaces the default head's return)
        self._run_started = now()
        #: this party's own face as its peer sees it (None: no self-view)
        self.self_view: SelfView | None = None
        shows_self = getattr(sink, "set_self_view", None)
        if options.self_view and source is not None and shows_self is not None:
            view = self.self_view = SelfView(options.fps)
            shows_self(lambda: view.pose(self.now()), own_face)

    def _link_state(self, state: str) -> None:
        if state == "connected" and self.link.reconnects:
            self.receiver.restart_stream()
            if self.sender is not None:
                self.sender.restart_stream()
            if self.muted:  # the peer saw this party leave and come back: it forgot
                self._tell_mute()
        self.on_state(state)

    def press_key(self, key: str) -> None:
        """A key of the live window (1-6, or the expression it asks for; "mute" for M, "self-view" for
        V); from any thread."""
        if key == "mute":
            self.toggle_mute()
        elif key == "self-view":
            if self.self_view is not None:
                shown = self.self_view.toggle()
                self.on_state("self-view shown" if shown else "self-view hidden")
        elif self._loop is not None:
            self._loop.call_soon_threadsafe(self._keys.put_nowait, key)

    def toggle_mute(self) -> None:
        """Mute or unmute this party's microphone; from any thread."""
        if self._loop is not None:
            self._loop.call_soon_threadsafe(self.set_muted, not self.muted)

    def set_muted(self, muted: bool) -> None:
        """From the event loop: while muted nothing of the source is sent; the peer is told once."""
        if muted == self.muted or self.sender is None:
            return
        self.muted = muted
        # muted: from the end of the last block sent; unmuted: from the next block
        self._mute_media = self.result.media_seconds_sent if muted else self._newest_block_end
        if not muted:
            self._resumed_at = self._mute_media
        self.on_state("microphone muted: the peer hears nothing" if muted else "microphone on again")
        self._tell_mute()

    def _tell_mute(self) -> None:
        task = asyncio.create_task(self.link.send(wire.Mute(self.muted, self._mute_media)))
        self._sends.add(task)
        task.add_done_callback(self._sends.discard)

    def _sends_block(self, start: float) -> bool:
        return not self.muted and start >= self._resumed_at - 1e-9

    def hang_up(self) -> None:
        """End the call now (the window was closed); from any thread."""
        if self._loop is not None:
            self._loop.call_soon_threadsafe(self._hang_up)

    def _hang_up(self) -> None:
        self.result.ended_by = "hung up"
        self._stop.set()

    # -- tasks -----------------------------------------------------------------------

    async def _receive_loop(self) -> None:
        while True:
            try:
                msg = await self.link.recv()
            except LinkClosed:
                return
            arrival = self.now()
            if isinstance(msg, wire.PeerJoined):
                self._peer_turns_head = "head" in msg.capabilities
                self._peer_reads_params = "face_params" in msg.capabilities
                expect = getattr(self.sink, "expect_face", None)  # (a render process makes room to build it)
                if expect is not None and self.receive:
                    expect(msg.face == FITTED_FACE)
            for report in self.receiver.on_message(msg, arrival):
                await self._act(report, arrival)

    async def _act(self, report: Report, arrival: float) -> None:
        """Do what the receiving core reported."""
        match report:
            case Reply(message):
                await self.link.send(message)
            case Welcomed(peer_present):
                if peer_present and not self._face_chunks:  # with a face: once it is sent (PeerArrived)
                    self._peer_present.set()
            case PeerArrived(party_id):
                if self._face_chunks and self._face_sent_to != party_id:
                    self._face_sent_to = party_id
                    for chunk in self._face_chunks:  # before any audio or FU reaches this peer
                        await self.link.send(chunk)
                self._peer_present.set()
                if self.sender is not None:  # a peer that (re)joined knows nothing of earlier FUs
                    self.sender.restart_stream()
                if self.camera is not None:  # nor of the camera's channels
                    self.camera.envelopes.restart()
                if self.muted:
                    self._tell_mute()
            case PeerGone(reason):
                self.on_state(f"peer left ({reason})")
                self._mark(None)
                self._peer_present.clear()
                self.result.peer_left = reason
                self._peer_left_at = arrival
                self._face_in.reset()
                self._cancel_face_builds()
                if self.receiver.drained:
                    self._show_peer_face(None)
                else:  # what it said last is still to be heard: its face stays until then
                    self._face_tasks.add(
                        asyncio.create_task(self._default_head_once_played(self._face_epoch))
                    )
            case PeerMuted(muted, media_time):
                # said as the window's title says it (the recording shows the closed mouth only)
                said = "muted" if muted else "unmuted"
                self.on_state(f"peer {said} its microphone (at {media_time:.2f} s)")
                self._mark("microphone muted" if muted else None)
            case FaceChunkArrived(chunk):
                self._face_chunk(chunk)
            case ServerError(code, reason):
                log.warning("server: %s (%s)", reason, code)

    @property
    def _shows_faces(self) -> bool:
        return self.receive and (hasattr(self.sink, "load_face") or hasattr(self.sink, "set_face"))

    async def _default_head_once_played(self, epoch: int) -> None:
        """Back to the default head once the peer that left has been heard to the end (unless its
        face, or another, started to arrive meanwhile)."""
        while not self.receiver.drained and not self._stop.is_set():
            await asyncio.sleep(0.02)
        await asyncio.sleep(FACE_AFTER_LAST_WORD)  # the frames of what was heard last are drawn first
        if epoch == self._face_epoch:
            self._show_peer_face(None)

    def _face_chunk(self, chunk: wire.FaceChunk) -> None:
        if self._face_in.empty:
            self._face_epoch += 1
        if self._shows_faces and self._face_in.empty:
            self.receiver.jitter.hold_start(self.options.face_wait)  # a face is coming: playout waits
        try:
            data = self._face_in.add(chunk)
        except InvalidField as exc:
            self._face_failed(f"the peer's face model: {exc}")
            return
        if data is None:
            return
        self.result.peer_face_bytes = len(data)
        self.result.peer_face_arrived_after = round(self.now() - self._run_started, 3)
        if not self._shows_faces:
            return  # nothing here draws the peer
        # built beside the call: the receive loop goes on reading the peer's audio meanwhile
        self._face_tasks.add(asyncio.create_task(self._build_peer_face(data)))

    async def _build_peer_face(self, data: bytes) -> None:
        watch = asyncio.create_task(self._say_when_the_wait_runs_out())
        try:
            await self._build_and_show(data)
        finally:
            watch.cancel()

    async def _say_when_the_wait_runs_out(self) -> None:
        """The start stopped waiting for the peer's face: say that the default head is shown."""
        jitter = self.receiver.jitter
        while not (jitter.started and jitter.stats.hold_expired):
            if jitter.started:
                return  # it did not wait (mid-call), or the face was there in time
            await asyncio.sleep(0.02)
        self._face_warning(
            f"the peer's face was not built within {self.options.face_wait:g} s of its first audio; "
            "showing the default head until it is"
        )

    async def _build_and_show(self, data: bytes) -> None:
        loader = getattr(self.sink, "load_face", None)
        began = self.now()
        if loader is not None:  # built and shown by the render process
            loop = asyncio.get_running_loop()
            built: asyncio.Future[tuple[str | None, float]] = loop.create_future()

            def arrived(answer: tuple[str | None, float]) -> None:
                if not built.done():  # not cancelled meanwhile
                    built.set_result(answer)

            def done(failure: str | None, seconds: float) -> None:
                loop.call_soon_threadsafe(arrived, (failure, seconds))

            loader(data, done)
            failure, seconds = await built
        else:
            face = await load_peer_face(data)  # logs why, when it cannot be built
            failure, seconds = (None, self.now() - began) if face is not None else ("", 0.0)
            if face is not None:
                self._show_peer_face(face)
        if failure is not None:
            self._face_failed(failure)
            return
        self.result.peer_face_ready_after = round(self.now() - self._run_started, 3)
        self.result.peer_face_build_s = round(seconds, 3)
        jitter = self.receiver.jitter
        self.result.peer_face_from_start = not jitter.started
        if jitter.started and jitter.stats.hold_expired:
            self._face_warning(f"the peer's face is shown from now (it took {self.now() - began:.1f} s)")
        jitter.release_start()

    def _face_failed(self, reason: str) -> None:
        """The peer's face cannot be shown: the default head stays, and playout need not wait."""
        if reason:
            self._face_warning(f"{reason}; showing the default head")
        self._face_in.reset()
        self.receiver.jitter.release_start()

    def _face_warning(self, text: str) -> None:
        log.warning("%s", text)
        self.on_state(f"warning: {text}")

    def _cancel_face_builds(self) -> None:
        for task in self._face_tasks:
            task.cancel()
        self.receiver.jitter.release_start()

    def _mark(self, mark: str | None) -> None:
        setter = getattr(self.sink, "set_mark", None)
        if setter is not None:
            setter(mark)

    def _show_peer_face(self, face: PeerFace | None) -> None:
        self.peer_face = face
        setter = getattr(self.sink, "set_face", None)
        if setter is not None:
            setter(face)

    async def _wait_for_recording_tracker(self) -> None:
        """A recording's frames are paced by the call's media time from the first audio, and those that
        come before the face tracker has loaded are skipped as late (and its calibration with them):
        so a recording waits for the tracker, up to `TRACKER_WAIT_S`. A live camera does not: the call
        never waits for the camera, which joins in when it is ready."""
        camera = self.camera
        if camera is None or camera.spec.live or camera.ready.is_set():
            return
        self.on_state("waiting for the face tracker before the recording starts")
        if not await asyncio.to_thread(camera.ready.wait, TRACKER_WAIT_S):
            self.on_state(
                f"warning: the face tracker is not ready after {TRACKER_WAIT_S:.0f} s; "
                "the recording starts without it, and its first frames are skipped"
            )

    async def _send_loop(self) -> None:
        assert self.source is not None and self.sender is not None
        sender = self.sender
        worker = await asyncio.to_thread(self._start_analysis)  # models load before audio flows
        await self._wait_for_recording_tracker()
        if not self._peer_present.is_set():
            self.on_state("waiting for the peer")
            try:
                await asyncio.wait_for(self._peer_present.wait(), self.options.wait_peer)
            except TimeoutError:
                raise CallError(
                    f"no peer joined room {self.options.room!r} within {self.options.wait_peer:.0f} s"
                ) from None
        self.on_state("in call")
        fu_task = asyncio.create_task(self._fu_loop(worker)) if worker is not None else None
        try:
            async for block in self.source:
                self._newest_block_end = block.end
                if not self._sends_block(block.start):  # muted: only the analysis hears it
                    if worker is not None:
                        await worker.put(block)
                    continue
                # The capture and send stamps travel in the probe: this party's latency log
                # holds the peer's packets only (the two streams number their packets alike).
                captured = self.wall()
                seq, audio = sender.audio(block)
                await self.link.send(audio)
                sent = self.wall()
                probe = sender.probe(seq, captured, sent)
                if probe is not None:
                    await self.link.send(probe)
                if self.self_view is not None:
                    self.self_view.captured(block.end, self.now())
                for msg in sender.due_expressions():
                    await self._send_drawn(msg)
                # never waits: takes what the camera's thread has; an old peer gets expr and head
                # messages, one that turns no head no head pose
                updates = self.camera.advance(block.end) if self.camera is not None else []
                seen = self.camera.latest if self.camera is not None else None
                if seen is not None and seen.face:
                    sender.camera_sees_face(seen.t)
                params, head = self._peer_reads_params, self._peer_turns_head
                for msg in sender.camera(updates, params=params, head=head):
                    await self._send_drawn(msg)
                while not self._keys.empty():
                    for msg in sender.key(self._keys.get_nowait()):
                        await self._send_drawn(msg)
                if worker is not None:
                    await worker.put(block)
                self.result.sent_blocks += 1
                self.result.media_seconds_sent = block.end
        finally:
            if worker is not None:
                await worker.close()
            if fu_task is not None:
                await fu_task
        if fu_task is None:  # no analysis: the end of the stream goes all the same (a rest)
            for msg in sender.close_stream():
                await self._send_drawn(msg)
        self._sending_done.set()

    async def _send_drawn(self, msg: wire.Message) -> None:
        """Send a message the peer's face is drawn from; the self-view reads it as the peer does."""
        await self.link.send(msg)
        if self.self_view is not None:
            self.self_view.sent(msg, self.now())

    def _start_analysis(self) -> Analysis | None:
        return self.analysis_factory() if self.analysis_factory is not None else None

    async def _fu_loop(self, worker: Analysis) -> None:
        """Send the analysis's events, one message per analysis step (they arrive together)."""
        assert self.sender is not None
        pending: list[FuEvent] = []
        wake = asyncio.Event()

        async def read() -> None:
            try:
                async for event in worker:
                    pending.append(event)
                    wake.set()
            finally:
                wake.set()

        reader = asyncio.create_task(read())
        loop = asyncio.get_running_loop()
        last_sent = -1.0
        while True:
            await wake.wait()
            wake.clear()
            # At most one batch per FU_BATCH_GAP: the events of steps in between ride along,
            # which saves a message envelope each at no cost to the first FU of a pause.
            await asyncio.sleep(max(0.0, last_sent + FU_BATCH_GAP - loop.time()))
            last_sent = loop.time()
            batch = [e for e in pending if self._sends_block(e.start)]  # none while muted
            pending.clear()
            for msg in self.sender.fus(batch):
                await self._send_drawn(msg)
            if reader.done() and not pending:
                reader.result()
                break
        for msg in self.sender.close_stream():
            await self._send_drawn(msg)

    async def _end_watch(self) -> None:
        """Set `_stop` once both halves are done (see the module docstring)."""
        while True:
            await asyncio.sleep(0.05)
            sending_done = self.source is None or self._sending_done.is_set()
            if not sending_done:
                continue
            if not self.receive:
                self.result.ended_by = "sent everything"
                break
            core = self.receiver
            left = (
                core.stats.peer_left is not None
                and not self._peer_present.is_set()
                and (
                    not core.stats.peer_left.startswith(_ABRUPT)
                    or self.now() - self._peer_left_at > self.options.peer_return
                )
            )
            last_audio = core.last_audio_arrival
            # Silence ends the call only after the peer said its stream ended (its last FU came
            # with its end): a live link silent for longer than `idle_end` is stalled, not over.
            idle = (
                last_audio is not None
                and core.stream_end is not None
                and self.link.connected
                and self._peer_present.is_set()
                and not core.peer_mute.muted  # silent on purpose: the call goes on
                and self.now() - last_audio > self.options.idle_end
            )
            nobody = last_audio is None and self.source is not None
            if (left or idle or nobody) and core.drained:
                self.result.ended_by = "peer left" if left else "peer stream ended"
                break
        self._stop.set()

    # -- the whole call ----------------------------------------------------------------

    async def run(self) -> ParticipantResult:
        self._loop = asyncio.get_running_loop()
        self._run_started = self.now()
        if self.camera is not None and self.source is not None:
            self.camera.start()  # its model loads while the call connects; frames wait for the audio
        if self.playout is not None:
            await self.playout.prepare()
        welcome = await self.link.connect()
        if welcome.peer_present and not self._face_chunks:  # with a face: once it is sent (PeerArrived)
            self._peer_present.set()
        self.on_state("connected")
        tasks = [
            asyncio.create_task(self._receive_loop(), name="receive"),
            asyncio.create_task(self._end_watch(), name="end"),
        ]
        if self.source is not None:
            tasks.append(asyncio.create_task(self._send_loop(), name="send"))
        if self.playout is not None:
            tasks.append(asyncio.create_task(self.playout.run(self._stop), name="playout"))
        stopper = asyncio.create_task(self._stop.wait())
        try:
            pending: set[asyncio.Task[None] | asyncio.Task[Literal[True]]] = {*tasks}
            while not self._stop.is_set():
                done, pending = await asyncio.wait(pending | {stopper}, return_when=asyncio.FIRST_COMPLETED)
                for task in done:
                    if task is stopper:
                        continue
                    exc = task.exception()
                    if exc is not None:
                        raise exc
                    if task.get_name() == "receive" and not self._stop.is_set():
                        raise PeerLeft("the connection closed")
                pending.discard(stopper)
        finally:
            self._stop.set()
            if self.camera is not None:
                self.camera.close()
            for task in tasks:
                if task.get_name() != "playout":
                    task.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)
            stopper.cancel()
            self._cancel_face_builds()
            await asyncio.gather(*self._face_tasks, return_exceptions=True)
            await self.link.close("call ended")
            self._collect()
        return self.result

    def _collect(self) -> None:
        r = self.result
        r.received_audio = self.receiver.stats.audio
        r.frames_shown = self.receiver.stats.frames_shown
        r.reconnects = self.link.reconnects
        if self.playout is not None and self.playout.t0 is not None:
            r.first_audio_after = round(self.playout.t0 - self._run_started, 3)
        r.start_held_s = round(self.receiver.jitter.stats.start_held, 3)
        r.bytes_sent = dict(self.link.bytes_sent)
        r.messages_sent = dict(self.link.messages_sent)
        r.bytes_received = dict(self.link.bytes_received)
