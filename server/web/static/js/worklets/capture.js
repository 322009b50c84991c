// The microphone's samples in 20 ms blocks, each with the index of its first sample: the
// sender's media time is that sample count over the rate (docs/design.md section 2.1). Given a port
// ({type: "analysis", port}), a copy of each block goes there too (the page's recogniser).

class LipsynchCapture extends AudioWorkletProcessor {
  constructor(options) {
    super();
    this.blockSamples = (options.processorOptions && options.processorOptions.blockSamples) || 320;
    this.block = new Float32Array(this.blockSamples);
    this.fill = 0;
    this.count = 0; // samples captured so far
    this.analysis = null;
    this.port.onmessage = (e) => { if (e.data && e.data.type === "analysis") this.analysis = e.data.port; };
  }

  process(inputs) {
    const input = inputs[0] && inputs[0][0];
    if (!input) return true;
    for (let i = 0; i < input.length; i++) {
      this.block[this.fill++] = input[i];
      if (this.fill === this.blockSamples) {
        const start = this.count - this.blockSamples + 1;
        if (this.analysis) {
          const copy = this.block.slice();
          this.analysis.postMessage({ samples: copy, start }, [copy.buffer]);
        }
        this.port.postMessage({ samples: this.block, start, at: (currentFrame + i + 1) / sampleRate }, [this.block.buffer]);
        this.block = new Float32Array(this.blockSamples);
        this.fill = 0;
      }
      this.count++;
    }
    return true;
  }
}

registerProcessor("lipsynch-capture", LipsynchCapture);
