"""Invite links: `lipsynch token ROOM --party NAME --url URL` prints the call page's address with the
room, the token and the name in its query, and refuses an address that is not a page's."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from urllib.parse import parse_qs, parse_qsl, urlsplit

import pytest

from lipsynch.client.cli import main
from lipsynch.common.errors import InvalidSpec
from lipsynch.server.auth.cli import invite_link
from lipsynch.server.auth.keys import load_key_source
from lipsynch.server.auth.tokens import TokenRefused, TokenVerifier

CLI = [sys.executable, "-m", "lipsynch.client.cli"]
SECRET = "invite-link-key-0123456789abcdef0123456789"
#: A command-line run's bound (a busy machine takes seconds to import and start Python).
RUN_TIMEOUT = 60.0


@pytest.fixture
def key_file(tmp_path: Path) -> Path:
    path = tmp_path / "keys"
    path.write_text(f"k1 {SECRET}\n")
    return path


def test_the_link_is_the_page_with_room_token_and_name_in_its_query() -> None:
    page = "http://host:8765/"
    assert invite_link(page, "r1", "a.b.c", "ada") == "http://host:8765/?room=r1&token=a.b.c&name=ada"
    assert invite_link(page[:-1], "r1", "a.b.c", None) == "http://host:8765/?room=r1&token=a.b.c"
    secure = invite_link(" HTTPS://Call.Example.org/ ", "r1", "t", "ada")
    assert secure == "https://Call.Example.org/?room=r1&token=t&name=ada"


def test_names_are_percent_encoded_and_the_address_keeps_the_rest_of_its_query() -> None:
    name = "Zoë & Bo+1 = 50%/?#"
    page = "https://call.example.org/talk/?mic=0&token=old&name=x&scale=0.5#top"
    link = invite_link(page, "r.1_-", "t.k-_n", name)
    parts = urlsplit(link)
    assert (parts.scheme, parts.netloc, parts.path) == ("https", "call.example.org", "/talk/")
    assert parts.fragment == "top"
    assert parse_qsl(parts.query) == [("mic", "0"), ("scale", "0.5"), ("room", "r.1_-"), ("token", "t.k-_n"),
                                      ("name", name)]  # fmt: skip
    assert " " not in link and "&name=Zo%C3%AB%20%26%20Bo%2B1%20%3D%2050%25%2F%3F%23#top" in link
    ipv6 = invite_link("http://[::1]:8765/", "r1", "t", "ada")
    assert ipv6 == "http://[::1]:8765/?room=r1&token=t&name=ada"


@pytest.mark.parametrize(
    ("url", "message"),
    [
        ("ws://host:8765/ws", "is a ws:// address: give the call page's address, such as http://HOST:8765/"),
        ("ftp://host/", "is a ftp:// address"),
        ("host:8765", "has no http:// or https://"),
        ("/room", "has no http:// or https://"),
        ("", "has no http:// or https://"),
        ("http:///path", "names no host"),
        ("http://:8765/", "names no host"),
        ("http://host:99999/", "is not the call page's address"),
        ("http://host:port/", "is not the call page's address"),
        ("http://[::1/", "is not the call page's address"),
        ("http://host:0/", "has port 0"),
        ("http://host:8765/ws", "is the relay's websocket"),
    ],
)
def test_an_address_that_is_not_a_page_is_refused_in_one_line(url: str, message: str) -> None:
    with pytest.raises(InvalidSpec, match="^--url ") as refused:
        invite_link(url, "r1", "t", "ada")
    assert message in str(refused.value) and "\n" not in str(refused.value)


def test_lipsynch_token_url_prints_a_link_whose_token_admits_the_party(key_file: Path, capsys) -> None:
    assert main(["token", "r1", "--party", "ada", "--url", "http://127.0.0.1:8765/", "--key-file",
                 str(key_file)]) == 0  # fmt: skip
    out = capsys.readouterr().out
    assert out.endswith("\n") and len(out.splitlines()) == 1
    parts = urlsplit(out.strip())
    query = parse_qs(parts.query, strict_parsing=True)
    assert (parts.scheme, parts.netloc, parts.path) == ("http", "127.0.0.1:8765", "/")
    assert sorted(query) == ["name", "room", "token"] and query["room"] == ["r1"] and query["name"] == ["ada"]
    verifier = TokenVerifier(load_key_source(key_file).ring)
    admission = verifier.verify(query["token"][0], "r1", "ada")
    with pytest.raises(TokenRefused, match="another party"):
        verifier.verify(query["token"][0], "r1", "mallory")

    assert main(["token", "r1", "--url", "http://h/?mic=0", "--key-file", str(key_file), "--json"]) == 0
    minted = json.loads(capsys.readouterr().out)
    assert minted["url"] == f"http://h/?mic=0&room=r1&token={minted['token']}"  # any party: no name
    assert minted["claims"]["sub"] == "*" and minted["claims"]["exp"] - minted["claims"]["iat"] == 3600
    assert admission.expires is not None

    assert main(["token", "r1", "--party", "ada", "--key-file", str(key_file)]) == 0  # no --url: the token
    token = capsys.readouterr().out.strip()
    assert token.count(".") == 2 and "/" not in token


def test_a_bad_url_is_one_line_and_told_before_any_key_is_read(tmp_path: Path, capsys) -> None:
    absent = tmp_path / "no-such-key-file"
    assert main(["token", "r1", "--party", "ada", "--url", "ws://h:8765/ws", "--key-file", str(absent)]) != 0
    err = capsys.readouterr().err
    assert "--url 'ws://h:8765/ws' is a ws:// address" in err and len(err.strip().splitlines()) == 1, err
    assert not absent.exists()


def test_the_command_prints_the_link_and_its_help_explains_it(key_file: Path) -> None:
    done = subprocess.run(
        [*CLI, "token", "room-1", "--party", "Ada L", "--ttl", "15m", "--url", "http://192.0.2.7:8765/",
         "--key-file", str(key_file)],
        capture_output=True, text=True, timeout=RUN_TIMEOUT,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    link = done.stdout.strip()
    assert link.startswith("http://192.0.2.7:8765/?room=room-1&token=") and link.endswith("&name=Ada%20L")
    query = parse_qs(urlsplit(link).query, strict_parsing=True)
    admission = TokenVerifier(load_key_source(key_file).ring).verify(query["token"][0], "room-1", "Ada L")
    assert admission.expires is not None

    shown = subprocess.run([*CLI, "token", "--help"], capture_output=True, text=True, timeout=RUN_TIMEOUT)
    assert shown.returncode == 0
    text = " ".join(shown.stdout.split())
    assert "--url URL" in text and "invite link" in text and "takes the token out of the address bar" in text
