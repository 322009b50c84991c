"""Whisper's words for the settling pass: the real model from its wheel, on real speech in noise."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from lipsynch.client.analysis.recognizer import SearchSettings
from lipsynch.client.analysis.streaming import AnalyzerConfig
from lipsynch.client.analysis.transcriber import WhisperTranscriber, dictionary_words
from lipsynch.client.analysis.utterances import UtteranceDecoder, UtteranceJob
from lipsynch.client.audio import read_audio_file
from lipsynch.client.measurement.evaluation import NoiseSpec, stream_events
from lipsynch.client.measurement.reference import load_reference
from lipsynch.client.measurement.scores import closure_counts, final_spans, trajectory_error

DATA = Path(__file__).parent / "data" / "librivox"
CLIP = DATA / "sense_and_sensibility_01_austen_64kb-0920"


def test_whisper_text_becomes_dictionary_words() -> None:
    known = {"mister", "dashwood", "had", "twenty", "one", "cold", "hearted", "men", "don't"}.__contains__
    unknown: list[str] = []
    words = dictionary_words("Mr. Dashwood had 21 cold-hearted, old-sposed men. Don't!", known, unknown)
    assert words == ["mister", "dashwood", "had", "twenty", "one", "cold", "hearted", "men", "don't"]
    assert unknown == ["old", "sposed"]


def test_the_bundled_model_hears_the_words() -> None:
    samples = read_audio_file(CLIP.with_suffix(".wav"))
    transcriber = WhisperTranscriber()
    text = transcriber.text(samples).lower()
    assert "amiable woman" in text and "respectable" in text
    assert transcriber.cpu_seconds >= 0.0


def test_whisper_words_are_aligned_with_their_phones() -> None:
    samples = read_audio_file(CLIP.with_suffix(".wav"))
    decoder = UtteranceDecoder(SearchSettings(words="whisper"))
    result = decoder.decode(UtteranceJob(1.0, samples, 1.0 + len(samples) / 16000))
    assert "amiable" in result.words and decoder.whisper_fallbacks == 0
    assert result.phones[0].start >= 1.0  # on the job's media time
    assert {"M", "B"} <= {p.name for p in result.phones}


@pytest.mark.slow
def test_in_noise_whisper_words_keep_the_closures_pocketsphinx_words_lose() -> None:
    samples = NoiseSpec(10.0, "pink").apply(CLIP.name, read_audio_file(CLIP.with_suffix(".wav")))
    reference = load_reference(CLIP.with_suffix(".phone.json"))
    duration = len(samples) / 16000
    scores = {}
    for words in ("whisper", "pocketsphinx"):
        config = AnalyzerConfig()
        config = replace(config, settings=replace(config.settings, words=words))
        events, cpu = stream_events(samples, config)
        spans = final_spans(events)
        scores[words] = (closure_counts(spans, reference), trajectory_error(spans, reference, duration), cpu)
    whisper, pocketsphinx = scores["whisper"], scores["pocketsphinx"]
    assert whisper[0].found >= 0.75 * whisper[0].reference
    assert whisper[0].found > pocketsphinx[0].found
    assert whisper[1].jaw_rmse < pocketsphinx[1].jaw_rmse
    # Whisper's own threads counted: it keeps up with real time (its RTF is the analysis benchmark's)
    assert whisper[2] / duration < 1.0
