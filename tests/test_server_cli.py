"""`lipsynch server` and `lipsynch token` as processes: tokens agree, SIGTERM closes calls."""

from __future__ import annotations

import asyncio
import signal
import socket
import sys

from websockets.asyncio.client import connect

from lipsynch.common.wire import Hello, Welcome, encode, parse

WAIT = 15.0
CLI = [sys.executable, "-m", "lipsynch.client.cli"]


async def _run(*args: str, env=None) -> tuple[int, str, str]:
    proc = await asyncio.create_subprocess_exec(*CLI, *args, stdout=asyncio.subprocess.PIPE,
                                                stderr=asyncio.subprocess.PIPE, env=env)  # fmt: skip
    out, err = await asyncio.wait_for(proc.communicate(), WAIT)
    return proc.returncode or 0, out.decode(), err.decode()


async def test_server_process_admits_minted_tokens_and_stops_on_sigterm(tmp_path):
    secret = tmp_path / "secret"
    secret.write_text("a-secret-for-this-test-only-0123456789\n")
    code, token, _ = await _run("token", "room1", "--secret-file", str(secret))
    assert code == 0 and token.strip().startswith("eyJ") and token.count(".") == 2
    proc = await asyncio.create_subprocess_exec(
        *CLI, "server", "--port", "0", "--secret-file", str(secret), stderr=asyncio.subprocess.PIPE
    )
    assert proc.stderr is not None
    url = ""
    while not url:
        line = (await asyncio.wait_for(proc.stderr.readline(), WAIT)).decode()
        assert line, "the server exited before listening"
        if "lipsynch relay on " in line:
            url = line.split("lipsynch relay on ", 1)[1].split()[0]
    a = await connect(url)
    await a.send(encode(Hello("room1", token.strip(), "alice")))
    assert isinstance(parse(await asyncio.wait_for(a.recv(), WAIT)), Welcome)
    b = await connect(url)
    await b.send(encode(Hello("room1", token.strip()[:-2] + "xx", "eve")))
    await asyncio.wait_for(b.wait_closed(), WAIT)
    assert b.close_code == 4001
    proc.send_signal(signal.SIGTERM)
    await asyncio.wait_for(a.wait_closed(), WAIT)
    assert (a.close_code, a.close_reason) == (1001, "server shutting down")
    rest = (await asyncio.wait_for(proc.stderr.read(), WAIT)).decode()
    assert await asyncio.wait_for(proc.wait(), WAIT) == 0
    assert "Traceback" not in rest and "stopped" in rest


async def test_a_busy_port_is_one_line_of_error(tmp_path):
    secret = tmp_path / "secret"
    secret.write_text("a-secret-for-this-test-only-0123456789\n")
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        code, _, err = await _run("server", "--port", str(port), "--secret-file", str(secret), "--quiet")
    assert code == 1
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("lipsynch: error: cannot listen on 127.0.0.1:")


async def test_token_refuses_a_bad_room_and_a_missing_secret(tmp_path):
    code, _, err = await _run("token", "no spaces please", "--secret-file", str(tmp_path / "s"))
    assert code == 1 and "room name" in err and "Traceback" not in err
    code, _, err = await _run("token", "room1", "--secret-file", str(tmp_path / "missing"))
    assert code == 1 and "cannot read key file" in err


async def test_the_server_needs_none_of_the_client_packages():
    blocked = ["moderngl", "glfw", "sounddevice", "pocketsphinx", "av", "PIL"]
    script = (
        "import sys\n"
        f"for name in {blocked!r}: sys.modules[name] = None\n"
        "import lipsynch.server.cli, lipsynch.server.auth.cli, lipsynch.server\n"
        "from lipsynch.client.cli import available_commands\n"
        "assert {'server', 'token'} <= set(available_commands())\n"
        "print('ok')\n"
    )
    proc = await asyncio.create_subprocess_exec(sys.executable, "-c", script, stdout=asyncio.subprocess.PIPE,
                                                stderr=asyncio.subprocess.PIPE)  # fmt: skip
    out, err = await asyncio.wait_for(proc.communicate(), WAIT)
    assert proc.returncode == 0, err.decode()
    assert out.decode().strip() == "ok"
