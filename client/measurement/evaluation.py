"""Score the analysis of recordings against their reference alignments.

One `ClipScore` per clip (streaming and offline), and `total()` pools them:
RMSEs pooled over every 100 Hz sample of every clip, closures and latencies
pooled over every clip, the real-time factor as total CPU over total audio.
Pooled per speaker too: a folder's `speakers.tsv` names each clip's speaker
(and where its reference came from); without one, the folder is one speaker.
With a `NoiseSpec`, seeded noise is mixed into every clip before analysis.
"""

from __future__ import annotations

import csv
import math
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from lipsynch.client.analysis.frontend import FrontEnd
from lipsynch.client.analysis.offline import analyze_offline
from lipsynch.client.analysis.streaming import AnalyzerConfig, make_analyzer
from lipsynch.client.analysis.track import RETIRED_S
from lipsynch.client.audio.blocks import RATE, blocks_of
from lipsynch.client.audio.files import read_audio_file
from lipsynch.client.receiver.latency import percentile
from lipsynch.common.errors import InvalidInput
from lipsynch.common.events import FuEvent
from lipsynch.common.fu import FOLLOWING_FU

from .noise import mix_at_snr, noise_signal, seed_for
from .reference import load_reference
from .scores import (
    closure_counts,
    emit_latencies,
    final_spans,
    trajectory,
    trajectory_error,
    vowels_closed,
)

REFERENCE_SUFFIX = ".phone.json"
LAB_SUFFIX = ".lab"  # festival labels, as CMU ARCTIC ships them
SPEAKERS_FILE = "speakers.tsv"


@dataclass(frozen=True)
class Clip:
    name: str
    audio: Path
    reference: Path
    speaker: str = ""  # who speaks (the folder's name when no speakers.tsv says)
    labels: str = ""  # where the reference came from, e.g. "pocketsphinx" or "human"


@dataclass(frozen=True)
class NoiseSpec:
    """Noise mixed into every clip: `kind` (see `noise.NOISE_KINDS`) or a recording, at `snr_db`."""

    snr_db: float
    kind: str = "pink"
    file_samples: np.ndarray | None = field(default=None, repr=False)
    seed: int = 0

    def apply(self, name: str, samples: np.ndarray, babble: Sequence[np.ndarray] = ()) -> np.ndarray:
        noise = noise_signal(self.kind, len(samples), seed_for(name, self.seed), babble, self.file_samples)
        return mix_at_snr(samples, noise, self.snr_db)


@dataclass
class ClipScore:
    """The measures of docs/design.md section 5.1 for one clip (or pooled, see `total`)."""

    name: str
    mode: str  # "streaming" or "offline"
    duration: float
    jaw_rmse: float
    lip_rmse: float
    closures: int
    closures_found: int
    closures_analysed: int
    closures_confirmed: int
    latency_p50: float
    latency_p95: float
    rtf: float
    fus: int  # final FUs, retired occurrences left out
    events: int  # every event sent, revisions included
    cpu: float
    samples: int = 0
    latencies: list[float] = field(default_factory=list, repr=False)
    #: The face as a viewer sees it (streaming only; `shown`): against the reference,
    #: and its jaw against the settled answer (the newest revisions known in advance).
    shown_jaw_rmse: float = math.nan
    shown_lip_rmse: float = math.nan
    shown_vs_settled_jaw_rmse: float = math.nan
    speaker: str = ""
    labels: str = ""  # where the reference came from (see `Clip.labels`)
    #: reference vowel samples (open mouth) and how many of them the face showed closed (`scores`)
    vowel_samples: int = 0
    vowels_shown_closed: int = 0

    @property
    def vowels_closed_share(self) -> float:
        return self.vowels_shown_closed / self.vowel_samples if self.vowel_samples else math.nan

    @property
    def closure_recall(self) -> float:
        return self.closures_found / self.closures if self.closures else math.nan

    @property
    def closure_precision(self) -> float:
        return self.closures_confirmed / self.closures_analysed if self.closures_analysed else math.nan

    def as_json(self) -> dict[str, object]:
        d = asdict(self)
        d.pop("latencies")
        d["closure_recall"] = self.closure_recall
        d["closure_precision"] = self.closure_precision
        d["vowels_closed_share"] = self.vowels_closed_share
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in d.items()}


def find_clips(paths: Iterable[str | Path], audio_dirs: Sequence[str | Path] = ()) -> list[Clip]:
    """Clips from files or folders: every audio file with a `*.phone.json` beside it.

    A reference whose recording is not beside it is looked for in `audio_dirs`
    (and their `flac/` folders), e.g. labels `lipsynch label` wrote elsewhere.
    """
    clips: list[Clip] = []
    dirs = [Path(d) for d in audio_dirs]
    for raw in paths:
        path = Path(raw)
        if path.is_dir():
            refs = sorted([*path.glob(f"*{REFERENCE_SUFFIX}"), *path.glob(f"*{LAB_SUFFIX}")])
            if not refs:
                raise InvalidInput(
                    f"{path}: no reference alignments (*{REFERENCE_SUFFIX} or *{LAB_SUFFIX}) in this folder"
                )
            for ref in refs:
                clips.append(_clip_for_reference(ref, dirs))
        elif path.name.endswith((REFERENCE_SUFFIX, LAB_SUFFIX)):
            clips.append(_clip_for_reference(path, dirs))
        elif path.exists():
            ref = path.with_name(path.stem + REFERENCE_SUFFIX)
            if not ref.exists():
                ref = path.with_name(path.stem + LAB_SUFFIX)
            if not ref.exists():
                raise InvalidInput(
                    f"{path}: no reference alignment {path.stem}{REFERENCE_SUFFIX} "
                    f"(or {LAB_SUFFIX}) beside it"
                )
            clips.append(Clip(path.stem, path, ref))
        else:
            raise InvalidInput(f"{path}: no such file or folder")
    speakers: dict[Path, dict[str, tuple[str, str]]] = {}
    return [_with_speaker(c, speakers) for c in clips]


def read_speakers(folder: Path) -> dict[str, tuple[str, str]]:
    """clip id -> (speaker, labels) from the folder's speakers.tsv (columns: clip, speaker, labels)."""
    path = folder / SPEAKERS_FILE
    if not path.exists():
        return {}
    out: dict[str, tuple[str, str]] = {}
    try:
        with path.open(encoding="utf-8", newline="") as f:
            for row in csv.DictReader(f, delimiter="\t"):
                clip, speaker = (row.get("clip") or "").strip(), (row.get("speaker") or "").strip()
                if clip and speaker:
                    out[clip] = (speaker, (row.get("labels") or "").strip())
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise InvalidInput(f"{path}: cannot read it ({exc})") from None
    return out


def _with_speaker(clip: Clip, cache: dict[Path, dict[str, tuple[str, str]]]) -> Clip:
    folder = clip.reference.parent
    if folder not in cache:
        cache[folder] = read_speakers(folder)
    speaker, labels = cache[folder].get(clip.name, (folder.name, ""))
    return Clip(clip.name, clip.audio, clip.reference, speaker, labels)


def _clip_for_reference(ref: Path, audio_dirs: Sequence[Path] = ()) -> Clip:
    stem = ref.name[: -len(REFERENCE_SUFFIX if ref.name.endswith(REFERENCE_SUFFIX) else LAB_SUFFIX)]
    for folder in (ref.parent, *audio_dirs, *(d / "flac" for d in audio_dirs)):
        for ext in (".wav", ".flac", ".mp3", ".ogg", ".opus", ".m4a"):
            audio = folder / (stem + ext)
            if audio.exists():
                return Clip(stem, audio, ref)
    where = " or in --audio folders" if audio_dirs else ""
    raise InvalidInput(f"{ref}: no audio file {stem}.wav (or .flac, .mp3, ...) beside it{where}")


def stream_events(
    samples: np.ndarray, config: AnalyzerConfig | None = None, block_samples: int = 320
) -> tuple[list[FuEvent], float]:
    """Every event a streaming analysis of `samples` emits, and its CPU seconds."""
    analyzer = make_analyzer(config)
    events: list[FuEvent] = []
    for block in blocks_of(samples, block_samples):
        events += analyzer.feed(block)
    events += analyzer.finish()
    return events, analyzer.cpu_seconds


def score(
    name: str,
    mode: str,
    events: Sequence[FuEvent],
    reference_path: Path,
    duration: float,
    cpu: float,
    fps: float = 30.0,
) -> ClipScore:
    reference = load_reference(reference_path)
    spans = final_spans(events)
    err = trajectory_error(spans, reference, duration, fps)
    cc = closure_counts(spans, reference, fps)
    lat = emit_latencies(events) if mode == "streaming" else []
    result = ClipScore(
        name,
        mode,
        duration,
        err.jaw_rmse,
        err.lip_rmse,
        cc.reference,
        cc.found,
        cc.analysed,
        cc.confirmed,
        percentile(lat, 50),
        percentile(lat, 95),
        cpu / duration,
        sum(not (sp.fu == FOLLOWING_FU and sp.duration <= RETIRED_S * 1.5) for sp in spans),
        len(events),
        cpu,
        err.samples,
        lat,
    )
    if mode == "streaming":
        from .shown import mouth_error, shown_trajectory

        shown = shown_trajectory(events, duration, fps=fps)
        ref_traj = trajectory(reference, duration, fps)
        vs_reference = mouth_error(shown, ref_traj)
        result.vowels_shown_closed, result.vowel_samples = vowels_closed(shown, ref_traj, reference)
        result.shown_jaw_rmse, result.shown_lip_rmse = vs_reference.jaw_rmse, vs_reference.lip_rmse
        result.shown_vs_settled_jaw_rmse = mouth_error(shown, trajectory(spans, duration, fps)).jaw_rmse
    return result


def evaluate_clip(
    clip: Clip,
    config: AnalyzerConfig | None = None,
    offline: bool = True,
    fps: float = 30.0,
    noise: NoiseSpec | None = None,
    babble: Sequence[np.ndarray] = (),
) -> list[ClipScore]:
    config = config or AnalyzerConfig()
    samples = read_audio_file(clip.audio)
    if noise is not None:
        samples = noise.apply(clip.name, samples, babble or [samples])
    duration = len(samples) / RATE
    events, cpu = stream_events(samples, config)
    out = [score(clip.name, "streaming", events, clip.reference, duration, cpu, fps)]
    if offline and config.search != "model":  # the recogniser has no whole-file mode: it is the stream
        t0 = time.process_time()
        front = FrontEnd(config.frontend)  # as the settling pass hears it
        gated = front.process(samples)
        parts = [gated if config.frontend.gate_settling else front.ungated]
        gated = front.finish()
        parts.append(gated if config.frontend.gate_settling else front.ungated)
        cleaned = np.concatenate(parts)
        off = analyze_offline(cleaned, RATE, search=config.search, settings=config.settings)
        out.append(score(clip.name, "offline", off, clip.reference, duration, time.process_time() - t0, fps))
    for s in out:
        s.speaker, s.labels = clip.speaker, clip.labels
    return out


def total(scores: Sequence[ClipScore], name: str = "total") -> ClipScore:
    """Pool clip scores of one mode."""
    if not scores:
        raise InvalidInput("nothing to pool")
    n = sum(s.samples for s in scores)
    jaw = math.sqrt(sum(s.jaw_rmse**2 * s.samples for s in scores) / n)
    lip = math.sqrt(sum(s.lip_rmse**2 * s.samples for s in scores) / n)
    lat = [x for s in scores for x in s.latencies]
    duration = sum(s.duration for s in scores)
    cpu = sum(s.cpu for s in scores)
    pooled = ClipScore(
        name,
        scores[0].mode,
        duration,
        jaw,
        lip,
        sum(s.closures for s in scores),
        sum(s.closures_found for s in scores),
        sum(s.closures_analysed for s in scores),
        sum(s.closures_confirmed for s in scores),
        percentile(lat, 50),
        percentile(lat, 95),
        cpu / duration,
        sum(s.fus for s in scores),
        sum(s.events for s in scores),
        cpu,
        n,
        lat,
    )
    for attr in ("shown_jaw_rmse", "shown_lip_rmse", "shown_vs_settled_jaw_rmse"):
        setattr(pooled, attr, math.sqrt(sum(getattr(s, attr) ** 2 * s.samples for s in scores) / n))
    pooled.vowel_samples = sum(s.vowel_samples for s in scores)
    pooled.vowels_shown_closed = sum(s.vowels_shown_closed for s in scores)
    return pooled


def evaluate(
    clips: Sequence[Clip],
    config: AnalyzerConfig | None = None,
    offline: bool = True,
    progress: Callable[[int, int, str], None] | None = None,
    noise: NoiseSpec | None = None,
) -> list[ClipScore]:
    """Per-clip scores (streaming, then offline if asked) followed by the totals."""
    babble = [read_audio_file(c.audio) for c in clips] if noise is not None and noise.kind == "babble" else []
    scores: list[ClipScore] = []
    for i, clip in enumerate(clips):
        if progress:
            progress(i, len(clips), clip.name)
        scores += evaluate_clip(clip, config, offline, noise=noise, babble=babble)
    out = list(scores)
    for mode in ("streaming", "offline"):
        of_mode = [s for s in scores if s.mode == mode]
        if of_mode:
            out.append(total(of_mode))
    return out


def speaker_totals(scores: Sequence[ClipScore], by: str = "speaker") -> list[ClipScore]:
    """Per speaker (or, with by="labels", per source of the references) and mode, the clips pooled."""
    clips = [s for s in scores if s.name != "total"]
    out: list[ClipScore] = []
    for mode in ("streaming", "offline"):
        for key in sorted({getattr(s, by) for s in clips if s.mode == mode}):
            pooled = total([s for s in clips if s.mode == mode and getattr(s, by) == key], key or "-")
            setattr(pooled, by, key)
            out.append(pooled)
    return out
