"""Audio files and sources: conversion, bad input, media-time stamping, pacing."""

from __future__ import annotations

import asyncio
import shutil
import subprocess
import wave
from pathlib import Path

import numpy as np
import pytest

from lipsynch.client.audio import (
    AudioBlock,
    FileAudioSource,
    MicrophoneSource,
    blocks_of,
    list_devices,
    read_audio_file,
)
from lipsynch.common.errors import AudioFormatError, DeviceError

CLIP = Path(__file__).parent / "data" / "librivox" / "sense_and_sensibility_01_austen_64kb-0880.wav"


def write_wav(path: Path, samples: np.ndarray, rate: int, width: int = 2) -> Path:
    with wave.open(str(path), "wb") as w:
        w.setnchannels(1 if samples.ndim == 1 else samples.shape[1])
        w.setsampwidth(width)
        w.setframerate(rate)
        w.writeframes(samples.tobytes())
    return path


def tone(rate: int, seconds: float, freq: float = 440.0) -> np.ndarray:
    t = np.arange(int(rate * seconds)) / rate
    return (8000 * np.sin(2 * np.pi * freq * t)).astype(np.int16)


def test_reads_the_bundled_clip_as_is() -> None:
    samples = read_audio_file(CLIP)
    with wave.open(str(CLIP)) as w:
        assert len(samples) == w.getnframes()
    assert samples.dtype == np.int16 and samples.ndim == 1


@pytest.mark.parametrize("rate", [8000, 48000, 44100])
def test_other_rates_are_resampled_to_16k(tmp_path: Path, rate: int) -> None:
    path = write_wav(tmp_path / "t.wav", tone(rate, 1.0), rate)
    samples = read_audio_file(path)
    assert abs(len(samples) - 16000) <= 160
    spectrum = np.abs(np.fft.rfft(samples.astype(float)))
    peak_hz = np.argmax(spectrum) * 16000 / len(samples)
    assert abs(peak_hz - 440) < 5


def test_stereo_is_mixed_to_mono(tmp_path: Path) -> None:
    left = tone(16000, 0.5)
    stereo = np.stack([left, left], axis=1)
    samples = read_audio_file(write_wav(tmp_path / "s.wav", stereo, 16000))
    assert samples.ndim == 1 and abs(len(samples) - 8000) <= 160
    assert np.max(np.abs(samples)) > 4000


@pytest.mark.parametrize(
    "content, problem",
    [(b"", "is empty"), (b"this is not audio at all" * 20, "not a readable audio file")],
)
def test_bad_files_give_one_line_errors(tmp_path: Path, content: bytes, problem: str) -> None:
    path = tmp_path / "bad.wav"
    path.write_bytes(content)
    with pytest.raises(AudioFormatError, match=problem) as info:
        read_audio_file(path)
    assert "\n" not in str(info.value)


def test_missing_and_folder(tmp_path: Path) -> None:
    with pytest.raises(AudioFormatError, match="no such file"):
        read_audio_file(tmp_path / "nope.wav")
    with pytest.raises(AudioFormatError, match="folder"):
        read_audio_file(tmp_path)


def test_truncated_wav_keeps_what_is_there(tmp_path: Path) -> None:
    whole = CLIP.read_bytes()
    path = tmp_path / "cut.wav"
    path.write_bytes(whole[: len(whole) // 2])
    samples = read_audio_file(path)
    assert 0 < len(samples) < len(read_audio_file(CLIP))


def test_header_only_wav_has_no_samples(tmp_path: Path) -> None:
    path = write_wav(tmp_path / "h.wav", np.zeros(0, dtype=np.int16), 16000)
    with pytest.raises(AudioFormatError):
        read_audio_file(path)


@pytest.mark.skipif(shutil.which("sox") is None, reason="sox not installed")
def test_unusual_sample_format_is_converted(tmp_path: Path) -> None:
    src = write_wav(tmp_path / "a.wav", tone(16000, 0.5), 16000)
    dst = tmp_path / "f32.wav"
    subprocess.run(["sox", str(src), "-e", "floating-point", "-b", "32", "-r", "22050", str(dst)], check=True)
    samples = read_audio_file(dst)
    assert abs(len(samples) - 8000) <= 160 and np.max(np.abs(samples)) > 4000


def test_blocks_carry_media_time() -> None:
    blocks = blocks_of(np.zeros(1000, dtype=np.int16), 320)
    assert [b.start_sample for b in blocks] == [0, 320, 640, 960]
    assert blocks[1].start == pytest.approx(0.02) and blocks[-1].duration == pytest.approx(40 / 16000)
    with pytest.raises(AudioFormatError):
        AudioBlock(np.zeros(10, dtype=np.float32), 0)


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0
        self.waits: list[float] = []

    def now(self) -> float:
        return self.t

    async def sleep_until(self, t: float) -> None:
        self.waits.append(t)
        self.t = max(self.t, t)


async def test_file_source_paces_from_its_start_time() -> None:
    clock = FakeClock()
    source = FileAudioSource(CLIP, block_samples=1600, realtime=True, clock=clock)
    blocks = [b async for b in source]
    assert sum(len(b.samples) for b in blocks) == len(source.samples)
    assert clock.waits[0] == pytest.approx(100.1)
    assert clock.waits[-1] == pytest.approx(100.0 + source.duration)


async def test_microphone_without_device_names_the_devices_command() -> None:
    def no_device(**kwargs: object) -> object:
        raise ValueError("No input device matching 7")

    mic = MicrophoneSource(device=7, stream_factory=no_device)
    with pytest.raises(DeviceError, match="lipsynch devices"):
        async for _ in mic:
            pass


async def test_microphone_callback_blocks_are_stamped_in_order() -> None:
    class FakeStream:
        def __init__(self, callback: object, blocksize: int, **kwargs: object) -> None:
            self.callback, self.blocksize = callback, blocksize

        def start(self) -> None:
            for k in range(3):
                data = np.full((self.blocksize, 1), k, dtype=np.int16)
                self.callback(data, self.blocksize, None, None)  # type: ignore[operator]

        def stop(self) -> None: ...

        def close(self) -> None: ...

    mic = MicrophoneSource(block_samples=160, stream_factory=FakeStream)
    got = []
    async for block in mic:
        got.append(block)
        if len(got) == 3:
            break
    await asyncio.sleep(0)
    assert [b.start_sample for b in got] == [0, 160, 320]
    assert [int(b.samples[0]) for b in got] == [0, 1, 2]


@pytest.mark.skipif(bool(list_devices()), reason="this machine has audio devices")
async def test_no_microphone_at_all_is_a_device_error() -> None:
    with pytest.raises(DeviceError, match="lipsynch devices"):
        async for _ in MicrophoneSource():
            pass


def test_devices_command_without_devices(capsys: pytest.CaptureFixture[str]) -> None:
    from lipsynch.client.cli import main

    code = main(["devices"])
    out = capsys.readouterr().out
    if list_devices():
        assert code == 0 and "name" in out
    else:
        assert code == 1 and "no audio devices" in out
