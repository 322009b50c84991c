"""The RESP words a node's hot path speaks: commands out, replies in, split anywhere."""

from __future__ import annotations

import pytest

from lipsynch.common.errors import MalformedMessage
from lipsynch.server.resp import RespError, RespReader, command


def test_a_command_is_an_array_of_bulk_strings():
    assert command("PUBLISH", "ch", b"\x00\r\n") == b"*3\r\n$7\r\nPUBLISH\r\n$2\r\nch\r\n$3\r\n\x00\r\n\r\n"


def test_replies_come_out_whole_however_the_bytes_are_split():
    stream = (b"*3\r\n$9\r\nsubscribe\r\n$2\r\nch\r\n:1\r\n"
              b"*3\r\n$7\r\nmessage\r\n$2\r\nch\r\n$4\r\n\r\n\x01\x02\r\n"
              b":7\r\n+OK\r\n-ERR no\r\n$-1\r\n")  # fmt: skip
    want = [[b"subscribe", b"ch", 1], [b"message", b"ch", b"\r\n\x01\x02"], 7, b"OK", "ERR no", None]
    for step in (1, 2, 5, len(stream)):
        reader, got = RespReader(), []
        for i in range(0, len(stream), step):
            reader.feed(stream[i : i + step])
            got += [str(r) if isinstance(r, RespError) else r for r in reader.replies()]
        assert got == want, step


def test_bytes_that_are_not_resp_are_refused():
    reader = RespReader()
    reader.feed(b"HTTP/1.1 400\r\n")
    with pytest.raises(MalformedMessage):
        list(reader.replies())
