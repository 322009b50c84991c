"""The MP4 check streams: its memory does not grow with the recording's length."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lipsynch.client.measurement.mouth_pixels import mouth_opening_px, mouth_window
from lipsynch.client.measurement.sync_check import scan_mp4
from lipsynch.client.video import Mp4Writer

WIDTH, HEIGHT, FPS = 320, 240, 30.0
SKIN = (200, 150, 130)


def talking_mp4(path: Path, seconds: float) -> Path:
    """A skin-coloured frame with a dark mouth opening and closing at 2 Hz, over silence."""
    win = mouth_window(WIDTH, HEIGHT)
    x0, x1 = int(win.centre_x - 0.6 * win.half_width), int(win.centre_x + 0.6 * win.half_width)
    tallest = 0.8 * (win.y1 - win.y0)
    per_frame = int(16000 / FPS)
    with Mp4Writer(path, fps=FPS, width=WIDTH, height=HEIGHT) as writer:
        for k in range(int(seconds * FPS)):
            frame = np.empty((HEIGHT, WIDTH, 3), np.uint8)
            frame[:] = SKIN
            half = 0.5 * tallest * 0.5 * (1 - np.cos(2 * np.pi * 2.0 * k / FPS))
            frame[int(win.centre_y - half) : int(win.centre_y + half) + 1, x0:x1] = 10
            writer.write_frame(frame)
            writer.write_audio(np.zeros(per_frame, np.int16))
    return path


#: Checks each file named in argv in turn and prints the process's peak resident set (kB) after each.
PEAKS = """
import resource, sys
from lipsynch.client.measurement.sync_check import check_recording
for path in sys.argv[1:]:
    check_recording(path)
    print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
"""


@pytest.mark.slow
@pytest.mark.skipif(sys.platform != "linux", reason="ru_maxrss is in kB on Linux")
def test_the_check_memory_does_not_grow_with_the_recording(tmp_path: Path) -> None:
    short = talking_mp4(tmp_path / "short.mp4", 5.0)
    long = talking_mp4(tmp_path / "long.mp4", 20.0)
    openings, fps, audio, rate = scan_mp4(short, mouth_opening_px)
    assert fps == FPS and len(openings) == 150 and len(audio) / rate == pytest.approx(5.0, abs=0.1)
    assert min(openings) <= 1.0 and max(openings) >= 20.0  # the measure sees the mouth move
    # A process of its own, whose high-water mark no other test has raised. The first check loads
    # the recogniser's models; the peak after the second is the baseline the third must not exceed
    # by much.
    run = subprocess.run(
        [sys.executable, "-c", PEAKS, str(short), str(short), str(long)],
        capture_output=True,
        text=True,
        timeout=180,
        check=True,
    )
    _, baseline, after_long = (int(line) for line in run.stdout.split())
    grown_mb = (after_long - baseline) / 1000
    # The 450 frames more, kept, would be 450 * 230 kB = 104 MB. What 15 s more does cost: 0.5 MB of
    # int16 audio, and about 12 MB in the recogniser's offline pass over it.
    assert grown_mb < 25, f"checking 15 s more raised the peak by {grown_mb:.0f} MB"


def test_long_audio_is_cut_in_its_quiet_moments() -> None:
    from lipsynch.client.measurement.sync_check import quiet_cuts

    rate = 16000
    rng = np.random.default_rng(2)
    loud = (rng.normal(0, 3000, 100 * rate)).astype(np.int16)
    loud[int(31.2 * rate) : int(31.5 * rate)] = 0  # a pause near the first nominal cut
    cuts = quiet_cuts(loud, rate)
    assert cuts[0] == 0 and cuts[-1] == len(loud) and len(cuts) == 4  # three pieces of about 30 s
    assert 31.2 * rate <= cuts[1] <= 31.5 * rate  # cut in the pause, not at 30.0 s
    assert quiet_cuts(loud[: 40 * rate], rate) == [0, 40 * rate]  # under 45 s: one piece, as before
