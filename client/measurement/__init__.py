"""Measuring the call, off line: what is neither run time nor command line.

A call never imports anything here; the `lipsynch` commands and the tests
and scripts do. This wing may use every run-time folder (and the relay, to
run a loopback call); the run-time folders never use it.

- `simulate`: sender, lossy link and receiver in one process, faster than
  real time; `golden`: the receiver's golden vectors for the web participant;
  `shown`: the face the receiver shows, replayed on the audio clock.
- `evaluation`, `scores` (the measures of docs/design.md section 5.1), `reference`
  (reference alignments), `noise` (seeded noise mixed at an SNR): scoring the
  phoneme analysis against references.
- `loopback`: a two-party call through a local relay, recorded;
  `sync_check`: lip sync read from an MP4 alone; `latency_plot` and
  `bitrate`: the latency figure and the bit-rate report of a call.
- `mouth_pixels`: pixel measures of the mouth on rendered frames;
  `render_benchmark`: the face's render rate.
"""
