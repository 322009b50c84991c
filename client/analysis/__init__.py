"""Phoneme analysis for the sender: PocketSphinx searches turned into FU events.

`StreamingAnalyzer` (pure, block by block), `AnalysisWorker` (its asyncio
adapter, a worker thread), `analyze_offline` (whole-file decoding, for
comparison), `load_reference` and the measures of DESIGN.md section 5.
"""

from .offline import analyze_offline
from .reference import load_reference
from .streaming import AnalyzerConfig, StreamingAnalyzer
from .track import FuTrack, Proposal, is_retired

__all__ = [
    "AnalyzerConfig",
    "FuTrack",
    "Proposal",
    "StreamingAnalyzer",
    "analyze_offline",
    "is_retired",
    "load_reference",
]
