// Runs the page's recogniser (js/recogniser.js) on the golden input of tests/test_web_recogniser.py:
// samples in 20 ms blocks through NetAnalyzer (features and log-posteriors kept), the decoder alone on
// Python's log-posteriors, and the sender's FU stream over the events. Evaluated in the page (Chromium)
// or in Node (tests/recogniser_node.mjs sets `location` and a file `fetch` first). Returns plain data.
async (input) => {
  const base = new URL(input.pageBase ?? "./", location.href);
  const rec = await import(new URL("js/recogniser.js", base).href);
  const { Model } = await import(new URL("js/model.js", base).href);
  const { SenderCore } = await import(new URL("js/sender.js", base).href);
  const { description, floats } = await rec.fetchRecogniser(new URL(input.recogniser, base));
  const model = new rec.RecogniserModel(description, floats);
  const settings = { ...model.settings, ...(input.decoder ?? {}) };

  const samples = Int16Array.from(input.samples);
  const block = input.block;
  const simd = input.simd ?? true;
  const analyzer = new rec.NetAnalyzer(model, settings, { simd });
  analyzer.logp = [];
  const features = [];
  const feed = analyzer.features.feed.bind(analyzer.features);
  analyzer.features.feed = (x) => { const out = feed(x); features.push(...out); return out; };
  const sender = new SenderCore();
  sender.makeFus(new Model(input.inventory), { blinks: false });
  const perBlock = [], records = [];
  const t0 = performance.now();
  for (let s = 0; s < samples.length; s += block) {
    const events = analyzer.feed(samples.subarray(s, Math.min(s + block, samples.length)), s);
    perBlock.push(events);
    sender.mediaTime = Math.min(s + block, samples.length) / 16000;
    const msg = sender.fus(events);
    records.push(msg ? msg.records : []);
  }
  const ms = performance.now() - t0;
  const finish = analyzer.finish();
  const finishRecords = sender.fus(finish);
  const close = sender.closeStream();

  // The decoder alone on Python's rows: the same FU for every frame?
  const decoder = new rec.FixedLagDecoder(model, settings);
  const decoded = [];
  for (const row of input.python_logp.slice(model.net.lookahead)) decoded.push(...decoder.feed(Float32Array.from(row)));
  decoded.push(...decoder.finish());

  // Streaming speed on its own: the network and features for every frame, as the worker runs them.
  let speed = null;
  if (input.speed_seconds) {
    const fresh = new rec.NetAnalyzer(model, model.settings, { simd });
    const n = Math.round(input.speed_seconds * 16000);
    const t1 = performance.now();
    for (let s = 0; s < n; s += block) fresh.feed(samples.subarray(s % samples.length, Math.min(s % samples.length + block, samples.length)), s);
    speed = { seconds: fresh.now, ms: performance.now() - t1 };
  }
  return {
    simd: analyzer.stream.simd,
    features: features.map((f) => Array.from(f)),
    logp: analyzer.logp.map((r) => Array.from(r)),
    per_block: perBlock,
    finish,
    records,
    finish_records: finishRecords ? finishRecords.records : [],
    close_records: close ? close.records : [],
    decoded,
    states: decoder.states,
    seconds: samples.length / 16000,
    ms,
    speed,
  };
}
