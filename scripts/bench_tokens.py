"""What one access-token check costs the relay: `TokenVerifier.verify`, one core, per hello.

    .venv/bin/python scripts/bench_tokens.py [--rounds 7] [--n 5000] [--json out.json]

Each row verifies N tokens, `--rounds` times, and reports the median and the
best round in microseconds of CPU time per token (the target: under 50),
and the median wall time, which other jobs on the machine inflate. Cases: the
usual one (a kid in the header, a party name, three keys in the ring); an
any-party token; a token without a kid (one key; three keys, every one
tried, the last verifies); and refusals (a bad signature, an expired token, a token for
another party), which must not cost more than an admission.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
import timeit

from lipsynch.server.auth.keys import KeyRing, SigningKey
from lipsynch.server.auth.tokens import TokenRefused, TokenVerifier, mint_token

TARGET_US = 50.0


def _keys() -> KeyRing:
    return KeyRing(tuple(SigningKey(f"k{i}", f"bench-key-{i}-0123456789abcdef0123456789".encode())
                         for i in range(1, 4)))  # fmt: skip


def cases(ring: KeyRing) -> dict[str, tuple[str, str, KeyRing]]:
    """name -> (token, party presented, the relay's keys)."""
    newest, oldest = ring.keys[-1], ring.keys[0]
    now = time.time()
    stranger = SigningKey(newest.kid, b"not-a-key-of-this-relay-0123456789abcdef")
    kidless = SigningKey(None, newest.secret)
    return {
        "kid, named party (the usual)": (mint_token(newest, "room1", "alice"), "alice", ring),
        "kid, any party": (mint_token(newest, "room1", None), "bob", ring),
        "no kid, 1 key": (mint_token(kidless, "room1", "alice"), "alice", KeyRing((kidless,))),
        "no kid, 3 keys tried": (mint_token(kidless, "room1", "alice"), "alice", ring),
        "refused: bad signature": (mint_token(stranger, "room1", "alice"), "alice", ring),
        "refused: expired": (mint_token(oldest, "room1", "alice", ttl=60, now=now - 3600), "alice", ring),
        "refused: another party": (mint_token(newest, "room1", "alice"), "mallory", ring),
    }


def measure(
    verifier: TokenVerifier, token: str, party: str, n: int, rounds: int
) -> tuple[list[float], list[float]]:
    """Microseconds per token per round: CPU time of this thread, and wall time (noisy on a busy machine)."""

    def once() -> None:
        try:
            verifier.verify(token, "room1", party)
        except TokenRefused:
            pass

    once()
    cpu = timeit.repeat(once, number=n, repeat=rounds, timer=time.thread_time)
    wall = timeit.repeat(once, number=n, repeat=rounds, timer=time.perf_counter)
    return [t / n * 1e6 for t in cpu], [t / n * 1e6 for t in wall]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--n", type=int, default=5000, help="tokens per round (default 5000)")
    parser.add_argument("--rounds", type=int, default=7, help="rounds per case (default 7)")
    parser.add_argument("--json", metavar="PATH", help="also write the results as JSON")
    args = parser.parse_args(argv)
    if args.n < 1 or args.rounds < 1:
        print("bench_tokens: --n and --rounds must be at least 1", file=sys.stderr)
        return 2
    rows = []
    print(f"{'case':<32} {'CPU us':>7} {'best':>6} {'wall us':>8}  target < {TARGET_US:g} us CPU")
    timings = {name: measure(TokenVerifier(keys), token, party, args.n, args.rounds)
               for name, (token, party, keys) in cases(_keys()).items()}  # fmt: skip
    for name, (cpu, wall) in timings.items():
        median, best, wall_median = statistics.median(cpu), min(cpu), statistics.median(wall)
        rows.append({"case": name, "cpu_median_us": round(median, 2), "cpu_best_us": round(best, 2),
                     "wall_median_us": round(wall_median, 2),
                     "under_target": median < TARGET_US})  # fmt: skip
        verdict = "ok" if median < TARGET_US else "OVER"
        print(f"{name:<32} {median:7.1f} {best:6.1f} {wall_median:8.1f}  {verdict}", flush=True)
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            result = {"target_us": TARGET_US, "n": args.n, "rounds": args.rounds, "cases": rows}
            json.dump(result, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
