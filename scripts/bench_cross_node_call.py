#!/usr/bin/env python3
"""A two-party call through one relay beside the same call with its parties on two relays sharing Redis.

    .venv/bin/python scripts/bench_cross_node_call.py --runs 3 --json out/bench_cross_node_call.json

Everything on 127.0.0.1: a redis-server of its own (no persistence), one
`lipsynch server` on its own, and two `lipsynch server --redis` nodes. Each
call is party A, `lipsynch call --audio CLIP` (probing every packet), and
party B, `lipsynch call --headless --stats B.json`, as separate processes:

- **one relay**: A and B on the relay without Redis (today's call);
- **two relays**: A on node 1, B on node 2, so every frame crosses Redis.

The modes alternate for `--runs` rounds; the table has B's mouth-to-ear
p50/p95/p99, AV sync p95, display rate and underruns for each call, and the
median of each mode with the difference (the target: within 5 ms).
"""

from __future__ import annotations

import argparse
import json
import os
import secrets
import selectors
import shutil
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CLI = [sys.executable, "-m", "lipsynch.client.cli"]
CLIP = ROOT / "tests" / "data" / "librivox" / "sense_and_sensibility_01_austen_64kb-0870.wav"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _start_redis() -> tuple[subprocess.Popen[bytes], str]:
    port = _free_port()
    proc = subprocess.Popen(["redis-server", "--port", str(port), "--bind", "127.0.0.1", "--save", "",
                             "--appendonly", "no", "--loglevel", "warning"],
                            stdout=subprocess.DEVNULL)  # fmt: skip
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.5) as s:
                s.sendall(b"PING\r\n")
                if s.recv(16).startswith(b"+PONG"):
                    return proc, f"redis://127.0.0.1:{port}/0"
        except OSError:
            time.sleep(0.05)
    proc.kill()
    raise SystemExit("bench_cross_node_call: error: redis-server did not start")


def _start_relay(secret: Path, *extra: str) -> tuple[subprocess.Popen[bytes], str]:
    proc = subprocess.Popen([*CLI, "server", "--port", "0", "--secret-file", str(secret), "--quiet", *extra],
                            stderr=subprocess.PIPE, stdout=subprocess.DEVNULL)  # fmt: skip
    assert proc.stderr is not None
    selector = selectors.DefaultSelector()
    selector.register(proc.stderr, selectors.EVENT_READ)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and selector.select(deadline - time.monotonic()):
        line = proc.stderr.readline().decode()
        if not line:
            break
        if "lipsynch relay on " in line:
            return proc, line.split("lipsynch relay on ", 1)[1].split()[0]
    proc.kill()
    raise SystemExit("bench_cross_node_call: error: a relay did not start")


def _token(secret: Path, room: str) -> str:
    out = subprocess.run([*CLI, "token", room, "--secret-file", str(secret)], capture_output=True, text=True,
                         check=True)  # fmt: skip
    return out.stdout.strip()


def run_call(url_a: str, url_b: str, room: str, token: str, clip: Path, folder: Path) -> dict[str, float]:
    stats = folder / f"{room}.json"
    common = ["call", f"--room={room}", f"--token={token}", "--headless"]
    quiet = {"stdin": subprocess.DEVNULL, "stdout": subprocess.DEVNULL, "stderr": subprocess.PIPE}
    b = subprocess.Popen([*CLI, *common, "--server", url_b, "--party", "B", "--stats", str(stats),
                          "--record", str(folder / f"{room}.mp4")], **quiet)  # fmt: skip
    a = subprocess.Popen([*CLI, *common, "--server", url_a, "--party", "A", "--audio", str(clip),
                          "--probe-every", "1", "--wait-peer", "30"], **quiet)  # fmt: skip
    try:
        _, err_a = a.communicate(timeout=120)
        _, err_b = b.communicate(timeout=60)
    finally:
        for proc in (a, b):
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    if a.returncode or b.returncode:
        err = (err_a if a.returncode else err_b).decode().strip().splitlines()
        raise SystemExit(f"bench_cross_node_call: error: a party failed: {err[-1] if err else 'no output'}")
    report = json.loads(stats.read_text())
    m2e = report["mouth_to_ear_ms"]
    return {"m2e_p50_ms": m2e["p50"], "m2e_p95_ms": m2e["p95"], "m2e_p99_ms": m2e["p99"],
            "av_sync_p95_ms": report["av_sync_ms"]["p95"], "display_fps": report["display_fps"],
            "underruns": report["playout"]["underruns"]}  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--runs", type=int, default=3, help="rounds of both modes, alternating (default 3)")
    parser.add_argument("--audio", type=Path, default=CLIP,
                        help="the clip party A sends (default: a bundled LibriVox one)")  # fmt: skip
    parser.add_argument("--json", metavar="PATH", help="also write the results as JSON")
    args = parser.parse_args(argv)
    if shutil.which("redis-server") is None:
        print("bench_cross_node_call: error: redis-server is not installed "
              "(scripts/bootstrap.sh installs it)", file=sys.stderr)  # fmt: skip
        return 1
    if not args.audio.is_file() or args.runs < 1:
        parser.error(f"no such clip: {args.audio}" if args.runs >= 1 else "--runs must be at least 1")
    procs: list[subprocess.Popen[bytes]] = []
    rows: list[dict[str, object]] = []
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        secret = folder / "secret"
        secret.write_text(secrets.token_hex(32) + "\n")
        try:
            redis, redis_url = _start_redis()
            procs.append(redis)
            single, single_url = _start_relay(secret)
            node1, url1 = _start_relay(secret, "--redis", redis_url)
            node2, url2 = _start_relay(secret, "--redis", redis_url)
            procs += [single, node1, node2]
            modes = {"one relay": (single_url, single_url), "two relays": (url1, url2)}
            for round_ in range(args.runs):
                for mode, (url_a, url_b) in modes.items():
                    room = f"r{round_}-{mode.replace(' ', '')}"
                    print(f"bench_cross_node_call: {mode}, round {round_ + 1} of {args.runs} ...",
                          file=sys.stderr, flush=True)  # fmt: skip
                    figures = run_call(url_a, url_b, room, _token(secret, room), args.audio, folder)
                    rows.append({"mode": mode, "round": round_ + 1, **figures})
        finally:
            for proc in procs:
                proc.terminate()
                proc.wait(15)
    head = (f"{'mode':<11} {'round':>5} {'m2e p50':>8} {'m2e p95':>8} {'m2e p99':>8} {'AV p95':>7} "
            f"{'fps':>6} {'underruns':>9}")  # fmt: skip
    print(head)
    print("-" * len(head))

    def f(value: object, width: int) -> str:
        return f"{value:>{width}.1f}" if isinstance(value, (int, float)) else f"{'-':>{width}}"

    for r in rows:
        print(f"{r['mode']:<11} {r['round']:>5} {f(r['m2e_p50_ms'], 8)} {f(r['m2e_p95_ms'], 8)} "
              f"{f(r['m2e_p99_ms'], 8)} {f(r['av_sync_p95_ms'], 7)} {f(r['display_fps'], 6)} "
              f"{r['underruns']:>9}")  # fmt: skip
    summary: dict[str, dict[str, float]] = {}
    for mode in ("one relay", "two relays"):
        mine = [r for r in rows if r["mode"] == mode]
        summary[mode] = {k: statistics.median(float(r[k] or 0.0) for r in mine)  # type: ignore[arg-type]
                         for k in ("m2e_p50_ms", "m2e_p95_ms", "m2e_p99_ms", "av_sync_p95_ms")}  # fmt: skip
    diff = {k: summary["two relays"][k] - summary["one relay"][k] for k in summary["one relay"]}
    print(
        f"\nmedian of {args.runs}: mouth-to-ear p50 {summary['one relay']['m2e_p50_ms']:.1f} -> "
        f"{summary['two relays']['m2e_p50_ms']:.1f} ms ({diff['m2e_p50_ms']:+.1f}), p95 "
        f"{summary['one relay']['m2e_p95_ms']:.1f} -> {summary['two relays']['m2e_p95_ms']:.1f} ms "
        f"({diff['m2e_p95_ms']:+.1f}), p99 {diff['m2e_p99_ms']:+.1f} ms, AV sync p95 "
        f"{diff['av_sync_p95_ms']:+.1f} ms (target: within 5 ms); load {os.getloadavg()[0]:.1f}"
    )
    if args.json:
        path = Path(args.json)
        path.parent.mkdir(parents=True, exist_ok=True)
        payload = {"config": {k: str(v) for k, v in vars(args).items()}, "rows": rows, "median": summary,
                   "difference": diff}  # fmt: skip
        path.write_text(json.dumps(payload, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
