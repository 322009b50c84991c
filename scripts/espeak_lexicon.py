"""ARPAbet pronunciations from espeak-ng for words the CMU dictionary lacks.

  python scripts/espeak_lexicon.py WORD ... > lexicon.txt
  python scripts/espeak_lexicon.py --text TRANSCRIPTS.tsv > lexicon.txt

A transcript is force-aligned only if every word has phones; LibriSpeech's
transcripts hold names and old spellings (villefort, receiv'd) that the
CMU dictionary does not. espeak-ng's US English letter-to-sound rules give
a pronunciation, mapped here from its IPA to the 39 ARPAbet phones, in the
`WORD PH PH ...` form `lipsynch label --lexicon` reads. With --text, the
words of a transcript file (`clip<TAB>text` lines) that the dictionary
lacks are the ones written.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import unicodedata
from pathlib import Path

# longest first: diphthongs and r-coloured vowels before their parts
_IPA = sorted(
    {
        "aɪ": ["AY"], "aʊ": ["AW"], "eɪ": ["EY"], "oʊ": ["OW"], "ɔɪ": ["OY"],
        "tʃ": ["CH"], "dʒ": ["JH"], "ɑːɹ": ["AA", "R"], "ɔːɹ": ["AO", "R"],
        "ɛɹ": ["EH", "R"], "ɪɹ": ["IH", "R"], "ʊɹ": ["UH", "R"], "ɜː": ["ER"], "ɜ": ["ER"], "ɝ": ["ER"],
        "ɚ": ["ER"], "iə": ["IY", "AH"], "ɪ": ["IH"], "ᵻ": ["IH"], "i": ["IY"], "ɛ": ["EH"],
        "e": ["EH"], "æ": ["AE"], "a": ["AE"], "ɑ": ["AA"], "ɒ": ["AA"], "ɔ": ["AO"], "o": ["OW"],
        "ʊ": ["UH"], "u": ["UW"], "ʌ": ["AH"], "ə": ["AH"], "ɐ": ["AH"], "p": ["P"], "b": ["B"],
        "t": ["T"], "d": ["D"], "k": ["K"], "ɡ": ["G"], "g": ["G"], "f": ["F"], "v": ["V"],
        "θ": ["TH"], "ð": ["DH"], "s": ["S"], "z": ["Z"], "ʃ": ["SH"], "ʒ": ["ZH"], "h": ["HH"],
        "m": ["M"], "n": ["N"], "ŋ": ["NG"], "l": ["L"], "ɫ": ["L"], "ɹ": ["R"], "r": ["R"],
        "w": ["W"], "j": ["Y"], "ɾ": ["T"], "ʔ": ["T"], "x": ["K"], "ç": ["HH"],
    }.items(),
    key=lambda kv: -len(kv[0]),
)  # fmt: skip
_DROP = re.compile(r"[ˈˌːˑ‍\u200d.\-]")


def arpabet(ipa: str) -> list[str]:
    """espeak-ng's IPA for one word as ARPAbet phones; an unknown symbol is skipped."""
    text = _DROP.sub("", unicodedata.normalize("NFD", ipa))
    text = "".join(c for c in text if not unicodedata.combining(c))
    out: list[str] = []
    i = 0
    while i < len(text):
        for sym, phones in _IPA:
            if text.startswith(sym, i):
                out.extend(phones)
                i += len(sym)
                break
        else:
            i += 1
    return out


def espeak_ipa(word: str) -> str:
    run = subprocess.run(
        ["espeak-ng", "-q", "--ipa", "-v", "en-us", word.replace("'", "")],
        capture_output=True,
        text=True,
        check=True,
    )
    return run.stdout.strip().replace(" ", "")


def dictionary_words() -> set[str]:
    from lipsynch.client.analysis.recognizer import model_dir

    path = Path(model_dir()) / "cmudict-en-us.dict"
    return {line.split()[0].split("(")[0] for line in path.read_text(encoding="utf-8").splitlines() if line}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("words", nargs="*")
    parser.add_argument("--text", type=Path, help="a transcript file: its words the dictionary lacks")
    args = parser.parse_args()
    words = [w.lower() for w in args.words]
    if args.text:
        from lipsynch.client.training.labelling import read_transcripts, transcript_words

        known = dictionary_words()
        for text in read_transcripts(args.text.read_text(encoding="utf-8")).values():
            words += [w for w in transcript_words(text) if w not in known]
    for word in sorted(set(words)):
        phones = arpabet(espeak_ipa(word))
        if phones:
            print(f"{word.upper()} {' '.join(phones)}")
        else:
            print(f"{word}: no phones", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
