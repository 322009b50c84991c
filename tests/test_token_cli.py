"""Minting access tokens: `lipsynch token`, the README's Node example, what `lipsynch call` reads from one."""

from __future__ import annotations

import asyncio
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from websockets.asyncio.client import connect

from lipsynch.client.cli import main
from lipsynch.common.errors import InvalidInput, InvalidSpec
from lipsynch.common.wire import Hello, PeerJoined, Welcome, encode, parse
from lipsynch.server import RelayServer, ServerConfig, close_codes
from lipsynch.server.auth.tokens import mint_token

REPO = Path(__file__).resolve().parent.parent
CLI = [sys.executable, "-m", "lipsynch.client.cli"]
WAIT = 15.0
SECRET_A = "token-cli-key-a-0123456789abcdef0123456789"
SECRET_B = "token-cli-key-b-0123456789abcdef0123456789"
#: Bounds for fetching jsonwebtoken from the npm registry (once; later runs reuse pytest's cache).
NPM_TIMEOUT = 120.0


async def join(url: str, room: str, token: str, party: str):
    ws = await connect(url, compression=None)
    await ws.send(encode(Hello(room, token, party)))
    return ws, parse(await asyncio.wait_for(ws.recv(), WAIT))


async def test_lipsynch_token_mints_what_the_relay_admits(tmp_path, capsys):
    key_file = tmp_path / "keys"
    key_file.write_text(f"old {SECRET_A}\nnew {SECRET_B}\n")
    assert main(["token", "room1", "--party", "alice", "--ttl", "90s", "--key-file", str(key_file),
                 "--json"]) == 0  # fmt: skip
    minted = json.loads(capsys.readouterr().out)
    claims = minted["claims"]
    assert minted["kid"] == "new" and claims["room"] == "room1" and claims["sub"] == "alice"
    assert claims["exp"] - claims["iat"] == 90 and claims["nbf"] == claims["iat"] and claims["jti"]
    assert main(["token", "room1", "--key-file", str(key_file), "--kid", "old"]) == 0
    old = capsys.readouterr().out.strip()
    assert old.count(".") == 2
    config = ServerConfig(port=0, key_file=key_file)
    async with RelayServer(config) as server:
        a, welcome = await join(server.url, "room1", minted["token"], "alice")
        assert isinstance(welcome, Welcome)
        b, welcome = await join(server.url, "room1", old, "anyone")  # any party, old key
        assert isinstance(welcome, Welcome) and isinstance(parse(await b.recv()), PeerJoined)
        await a.close()
        await b.close()
    for args, message in [
        (("token", "room1", "--ttl", "forever"), "--ttl 'forever' is not a duration"),
        (("token", "room1", "--ttl", "0s"), "must be between 1 s and 366 days"),
        (("token", "room1", "--kid", "k7"), "no key with kid 'k7'"),
        (("token", "room1", "--party", "p" * 65), "--party must be 1-64 characters"),
        (("token", "room 1"), "room name 'room 1'"),
    ]:
        assert main([*args, "--key-file", str(key_file)]) != 0
        err = capsys.readouterr().err
        assert message in err and len(err.strip().splitlines()) == 1, err


def test_call_takes_its_party_from_the_token_and_refuses_a_mismatch():
    from lipsynch.client.commands.call import _party_for_token

    secret = SECRET_A.encode()
    assert _party_for_token(mint_token(secret, "r1", "alice"), "r1", None) == "alice"
    assert _party_for_token(mint_token(secret, "r1", "alice"), "r1", "alice") == "alice"
    assert _party_for_token(mint_token(secret, "r1", None), "r1", None) == "participant"
    assert _party_for_token(mint_token(secret, "r1", None), "r1", "bob") == "bob"
    assert _party_for_token("not-a-jwt", "r1", "bob") == "bob"  # the server will say what is wrong
    with pytest.raises(InvalidSpec, match="the token is for room 'r1', not 'r2'"):
        _party_for_token(mint_token(secret, "r1", "alice"), "r2", None)
    with pytest.raises(InvalidSpec, match="the token is for party 'alice', not 'bob'"):
        _party_for_token(mint_token(secret, "r1", "alice"), "r1", "bob")


def test_a_token_that_starts_with_a_dash_reaches_call_intact():
    """`--token=VALUE` is how the loopback passes tokens: argparse takes any value that way."""
    import argparse

    from lipsynch.client.commands import call

    parser = argparse.ArgumentParser()
    call.add_arguments(parser)
    args = parser.parse_args(["--server", "ws://x/ws", "--room", "r", "--token=-abc.-def.-ghi"])
    assert args.token == "-abc.-def.-ghi"


def readme_node_example() -> str:
    text = (REPO / "README.md").read_text(encoding="utf-8")
    match = re.search(r"```js\n(.*?)```", text, re.S)
    assert match, "the README shows minting a token in Node"
    return match.group(1)


@pytest.fixture
def jsonwebtoken(request, tmp_path_factory) -> Path:
    """A folder whose node_modules holds jsonwebtoken, from the npm registry (skipped if it cannot be had)."""
    if shutil.which("node") is None or shutil.which("npm") is None:
        pytest.skip("node and npm are not installed: the README's Node example is not run")
    cache = getattr(request.config, "cache", None)  # absent under -p no:cacheprovider
    folder = Path(cache.mkdir("node-jsonwebtoken")) if cache else tmp_path_factory.mktemp("npm")
    if not (folder / "node_modules" / "jsonwebtoken" / "package.json").exists():
        try:
            done = subprocess.run(
                ["npm", "install", "--no-audit", "--no-fund", "--ignore-scripts", "--no-save",
                 "--prefix", str(folder), "jsonwebtoken@9"],
                capture_output=True, text=True, timeout=NPM_TIMEOUT,
            )  # fmt: skip
        except subprocess.TimeoutExpired:
            pytest.skip(f"npm install jsonwebtoken took more than {NPM_TIMEOUT:g} s")
        if done.returncode != 0:
            pytest.skip(f"npm install jsonwebtoken failed: {done.stderr.strip().splitlines()[-1:]}")
    return folder


async def test_a_token_minted_by_the_readme_node_example_admits_its_party(tmp_path, jsonwebtoken):
    script = jsonwebtoken / "mint.js"
    script.write_text(readme_node_example())
    key_file = tmp_path / "keys"
    key_file.write_text(f"web1 {SECRET_A}\n")
    env = {**os.environ, "LIPSYNCH_KEY_SECRET": SECRET_A, "LIPSYNCH_KEY_ID": "web1"}

    def node_mint(room: str, party: str) -> str:
        done = subprocess.run(["node", str(script), room, party], capture_output=True, text=True,
                              env=env, timeout=WAIT)  # fmt: skip
        assert done.returncode == 0, done.stderr
        return done.stdout.strip()

    token = node_mint("room1", "alice")
    async with RelayServer(ServerConfig(port=0, key_file=key_file)) as server:
        ws, welcome = await join(server.url, "room1", token, "alice")
        assert isinstance(welcome, Welcome)
        other, _ = await join(server.url, "room1", token, "mallory")
        await asyncio.wait_for(other.wait_closed(), WAIT)
        assert (other.close_code, other.close_reason) == (close_codes.BAD_TOKEN, "token is for another party")
        env["LIPSYNCH_KEY_SECRET"] = SECRET_B  # a backend with the wrong secret
        forged = node_mint("room1", "bob")
        bob, _ = await join(server.url, "room1", forged, "bob")
        await asyncio.wait_for(bob.wait_closed(), WAIT)
        assert (bob.close_code, bob.close_reason) == (close_codes.BAD_TOKEN, "token has a bad signature")
        await ws.close()


async def test_the_server_flags_reach_the_relay(tmp_path):
    key_file = tmp_path / "keys"
    key_file.write_text(f"k1 {SECRET_A}\n")
    denylist = tmp_path / "revoked"
    denylist.write_text("jti-gone\n")
    with pytest.raises(InvalidInput, match="cannot read denylist"):  # `lipsynch` prints it as one line
        RelayServer(ServerConfig(key_file=key_file, denylist_file=tmp_path / "no"))
    proc = await asyncio.create_subprocess_exec(
        *CLI, "server", "--port", "0", "--key-file", str(key_file), "--denylist", str(denylist),
        "--accept-room-tokens", "--clock-skew", "5", stderr=asyncio.subprocess.PIPE,
    )  # fmt: skip
    assert proc.stderr is not None
    try:
        url = ""
        while not url:
            line = (await asyncio.wait_for(proc.stderr.readline(), WAIT)).decode()
            assert line, "the server exited before listening"
            if "lipsynch relay on " in line:
                url = line.split("lipsynch relay on ", 1)[1].split()[0]
        from lipsynch.server.auth.tokens import mint_room_token

        a, welcome = await join(url, "room1", mint_room_token(SECRET_A.encode(), "room1"), "alice")
        assert isinstance(welcome, Welcome)  # --accept-room-tokens
        b, _ = await join(url, "room1", mint_token(SECRET_A.encode(), "room1", "bob", jti="jti-gone"), "bob")
        await asyncio.wait_for(b.wait_closed(), WAIT)
        assert (b.close_code, b.close_reason) == (close_codes.BAD_TOKEN, "token revoked")  # --denylist
        await a.close()
    finally:
        proc.terminate()
        await asyncio.wait_for(proc.wait(), WAIT)
