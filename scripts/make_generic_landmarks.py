"""Remake client/face/generic_landmarks.json: the detector's 468 points on the default head.

Run it after changing the default head's geometry or texture; the test
suite checks that the stored points still agree with a fresh detection.

    .venv/bin/python scripts/make_generic_landmarks.py
"""

from __future__ import annotations

import json
from pathlib import Path

from lipsynch.client.face.fit import measure_generic_landmarks


def main() -> None:
    points = measure_generic_landmarks()
    out = Path(__file__).resolve().parent.parent / "client" / "face" / "generic_landmarks.json"
    data = {
        "detector": "mediapipe face mesh (468 points), default head rendered at 1280x960",
        "points": [[round(float(x), 5), round(float(y), 5)] for x, y in points],
    }
    out.write_text(json.dumps(data, separators=(",", ":")) + "\n", encoding="utf-8")
    print(out)


if __name__ == "__main__":
    main()
