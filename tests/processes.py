"""Real redis-server and `lipsynch server` processes for the cluster tests, started and stopped here.

Redis runs on 127.0.0.1 at a free port with no persistence (``--save ''
--appendonly no``), so a restart comes back empty, as a real Redis without
persistence would. Relays are `lipsynch server --redis ...` processes; their
URL is read from the line they print once listening.
"""

from __future__ import annotations

import os
import selectors
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

from lipsynch.client.measurement.cluster_faults import redis_answers as redis_ping

from .conftest import free_port

CLI = [sys.executable, "-m", "lipsynch.client.cli"]
SECRET = "a-cluster-test-secret-0123456789abcdef"


class RedisProcess:
    """A redis-server of its own; `stop()` kills it, `start()` brings it back on the same port (empty)."""

    def __init__(self, port: int | None = None) -> None:
        if shutil.which("redis-server") is None:
            raise RuntimeError("redis-server is not installed (scripts/bootstrap.sh installs it)")
        self.port = port or free_port()
        self.proc: subprocess.Popen[bytes] | None = None
        self.start()

    @property
    def url(self) -> str:
        return f"redis://127.0.0.1:{self.port}/0"

    def start(self) -> None:
        self.proc = subprocess.Popen(
            ["redis-server", "--port", str(self.port), "--bind", "127.0.0.1", "--save", "",
             "--appendonly", "no", "--loglevel", "warning"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        deadline = time.monotonic() + 10
        while not redis_ping(self.port):
            if self.proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"redis-server did not start on port {self.port}")
            time.sleep(0.02)

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(10)
        self.proc = None


class RelayProcess:
    """`lipsynch server --redis URL` on a free port; `kill()` is SIGKILL, `stop()` SIGTERM."""

    def __init__(self, redis_url: str | None, secret_file: Path, *extra: str) -> None:
        args = [*CLI, "server", "--port", "0", "--secret-file", str(secret_file), "--quiet", *extra]
        if redis_url is not None:
            args += ["--redis", redis_url]
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        self.proc = subprocess.Popen(args, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, env=env)
        self.url = ""
        self.lines: list[str] = []
        assert self.proc.stderr is not None
        selector = selectors.DefaultSelector()
        selector.register(self.proc.stderr, selectors.EVENT_READ)
        deadline = time.monotonic() + 60  # a loaded machine takes its time to import everything
        while not self.url:
            if time.monotonic() > deadline or not selector.select(max(0.0, deadline - time.monotonic())):
                self.kill()
                raise RuntimeError(f"the relay did not start: {self.lines}")
            line = self.proc.stderr.readline().decode()
            if not line:
                self.proc.wait(10)
                raise RuntimeError(f"the relay exited: {self.lines}")
            self.lines.append(line)
            if "lipsynch relay on " in line:
                self.url = line.split("lipsynch relay on ", 1)[1].split()[0]
        selector.close()
        self.http = self.url.replace("ws://", "http://").removesuffix("/ws")

    def alive(self) -> bool:
        return self.proc.poll() is None

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.communicate(timeout=10)

    def stop(self) -> str:
        """SIGTERM and wait; returns what it printed after starting."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            _, err = self.proc.communicate(timeout=15)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            _, err = self.proc.communicate()
        return err.decode()


def secret_file(folder: Path) -> Path:
    path = folder / "cluster-secret"
    path.write_text(SECRET + "\n")
    return path
