"""Phoneme analysis for the sender: PocketSphinx searches turned into FU events.

`StreamingAnalyzer` (pure, block by block), `AnalysisWorker` (its asyncio
adapter, a worker thread), `analyze_offline` (whole-file decoding, for
comparison). Reference alignments, noise mixing and the measures of
docs/design.md section 5.1 are in `lipsynch.client.measurement`; training the
recogniser in `lipsynch.client.training`.
"""

from .offline import analyze_offline
from .streaming import AnalyzerConfig, StreamingAnalyzer
from .track import FuTrack, Proposal, is_retired

__all__ = [
    "AnalyzerConfig",
    "FuTrack",
    "Proposal",
    "StreamingAnalyzer",
    "analyze_offline",
    "is_retired",
]
