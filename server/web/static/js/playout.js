// One received stream kept in step (lipsynch.client.receiver.playout.ReceiverPlayout): jitter
// buffer, audio clock and scheduler, with the rule that ties the audio to the face: the audio
// buffer's delay never goes below the scheduler's look-ahead (playout delay - one frame), nor
// below the floor it was built with; the face is posed for the media time the clock reports.

import { VirtualAudioClock } from "./clock.js";
import { JitterBuffer } from "./jitter.js";
import { LookAheadScheduler } from "./scheduler.js";

export const FRAME_DURATION = 0.02;
/** The audio buffer's floor and ceiling in a call (client/receiver/settings.py: CALL_JITTER.min_delay, .max_delay). */
export const AUDIO_FLOOR = 0.10;
export const MAX_AUDIO_DELAY = 0.30;

export class ReceiverPlayout {
  constructor(model, now, { scheduler = null, jitterBuffer = null, frameDuration = FRAME_DURATION, onFrame = null, start = null } = {}) {
    this.frameDuration = frameDuration;
    this.scheduler = scheduler ?? new LookAheadScheduler(model);
    this.jitterBuffer = jitterBuffer ?? new JitterBuffer(frameDuration);
    this.audioFloor = this.jitterBuffer.minDelay;
    this.onFrame = onFrame;
    this.clock = new VirtualAudioClock(this.jitterBuffer, now, { frameDuration, start, onFrame: (item) => this.onFrame && this.onFrame(item) });
    this.syncDelay();
  }

  syncDelay() {
    this.scheduler.networkJitter = this.jitterBuffer.jitter;
    const lookAhead = this.scheduler.playoutDelay - this.frameDuration;
    this.jitterBuffer.minDelay = Math.max(this.audioFloor, lookAhead);
  }

  onAudioPacket(packet, arrival) {
    this.clock.advance(arrival);
    this.jitterBuffer.add(packet, arrival);
    if (packet.seq % 25 === 0) this.syncDelay(); // the network's jitter moves slowly
  }
  onFu(event, arrival) { this.clock.advance(arrival); this.scheduler.addFu(event, arrival); this.syncDelay(); }
  onExpression(event, arrival) { this.clock.advance(arrival); this.scheduler.addExpression(event, arrival); }
  advance(until = null) { return this.clock.advance(until); }
  mediaTime() { return this.clock.mediaTime(); }
  pose() { return this.scheduler.pose(this.clock.mediaTime()); }
  get playoutDelay() { return this.scheduler.playoutDelay; }
}

/** The receiving side of a call as the Python participant builds it (`ReceiverCore`). */
export function callPlayout(model, now, { fps = 30, onFrame = null } = {}) {
  return new ReceiverPlayout(model, now, {
    scheduler: new LookAheadScheduler(model, fps),
    jitterBuffer: new JitterBuffer(FRAME_DURATION, { minDelay: AUDIO_FLOOR, maxDelay: MAX_AUDIO_DELAY }),
    onFrame,
  });
}
