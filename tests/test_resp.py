"""The RESP words a node's hot path speaks: commands out, replies in, split anywhere."""

from __future__ import annotations

import pytest

from lipsynch.common.errors import MalformedMessage
from lipsynch.server.cluster.resp import RespError, RespReader, command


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


async def test_a_publish_reaches_a_subscriber_through_a_real_redis_that_wants_a_password():
    import asyncio

    import redis.asyncio as redis

    from lipsynch.server.cluster.pubsub import connect

    from .processes import RedisProcess

    server = RedisProcess()
    try:
        admin = redis.Redis(host="127.0.0.1", port=server.port)
        await admin.config_set("requirepass", "s3cret")
        await admin.aclose()
        url = f"redis://:s3cret@127.0.0.1:{server.port}/0"
        with pytest.raises(RespError, match="WRONGPASS|invalid"):
            await connect(f"redis://:wrong@127.0.0.1:{server.port}/0", lambda reply, sent: None)
        replies: list = []
        pushed: asyncio.Queue[tuple[bytes, bytes]] = asyncio.Queue()
        sub = await connect(
            url, lambda reply, sent: replies.append(reply), lambda ch, data: pushed.put_nowait((ch, data))
        )
        sub.send("SUBSCRIBE", "lipsynch:to:n2")
        counts: list = []
        pub = await connect(url, lambda reply, sent: counts.append(reply))
        while replies != [[b"subscribe", b"lipsynch:to:n2", 1]]:
            await asyncio.sleep(0.005)
        pub.send_raw(
            command("PUBLISH", "lipsynch:to:n2", b"a") + command("PUBLISH", "lipsynch:to:n2", b"b"), 2
        )
        got = [await asyncio.wait_for(pushed.get(), 2.0) for _ in range(2)]
        assert got == [(b"lipsynch:to:n2", b"a"), (b"lipsynch:to:n2", b"b")]  # in the order published
        while len(counts) < 2:
            await asyncio.sleep(0.005)
        assert counts == [1, 1] and not pub.pending  # each reached one subscriber
        pub.close()
        sub.close()
        assert await asyncio.wait_for(pub.lost, 2.0) is None
    finally:
        server.stop()
