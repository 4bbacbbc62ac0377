"""A viewer of the live stream in its own process, for the tests: ``python viewer.py URL [options]``.

It connects with the ``websockets`` package (retrying until the server listens), subscribes to the
advertised channels (all, or those of ``--topics``), prints ``receiving`` on stdout at its first
message, then counts what it receives until the server closes the connection, and prints one JSON
line: the messages received per topic and the log times (ns) of those of ``--stamps``.

``--rcvbuf BYTES`` shrinks the socket's receive buffer before it connects: a viewer the test then
stops (SIGSTOP) fills it, and then the server's own buffers, within a fraction of a second.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import socket
import struct
import sys
import time
from urllib.parse import urlparse

HEADER = struct.Struct("<BIQ")  # messageData: opcode, subscription id, log time (ns)
CONNECT_TIMEOUT_S = 600.0


async def _connect(url: str, rcvbuf: int | None):
    import websockets

    where = urlparse(url)
    deadline = time.monotonic() + CONNECT_TIMEOUT_S
    while True:
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        if rcvbuf:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
        try:
            sock.connect((where.hostname, where.port))
            return await websockets.connect(url, sock=sock, subprotocols=["foxglove.sdk.v1"], max_size=None)
        except OSError:
            sock.close()
            if time.monotonic() > deadline:
                raise
            await asyncio.sleep(0.05)


async def watch(url: str, topics: set[str] | None, stamps_of: str, rcvbuf: int | None) -> dict:
    """Every message's topic, and the log times of ``stamps_of``'s, until the server closes."""
    import websockets

    ws = await _connect(url, rcvbuf)
    channels, counts, stamps = {}, {}, []
    async with ws:
        try:
            async for frame in ws:
                if isinstance(frame, str):
                    op = json.loads(frame)
                    if op["op"] == "advertise":
                        wanted = [c for c in op["channels"] if topics is None or c["topic"] in topics]
                        channels.update({c["id"]: c["topic"] for c in wanted})
                        subs = [{"id": c["id"], "channelId": c["id"]} for c in wanted]
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                    continue
                opcode, sid, log_time = HEADER.unpack_from(frame, 0)
                if opcode != 1:
                    continue
                if not counts:
                    print("receiving", flush=True)
                topic = channels[sid]
                counts[topic] = counts.get(topic, 0) + 1
                if topic == stamps_of:
                    stamps.append(log_time)
        except websockets.ConnectionClosed:
            pass
    return {"messages": counts, "stamps": stamps}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("url")
    parser.add_argument("--topics", help="Channels to subscribe to, separated by commas (default: all).")
    parser.add_argument("--stamps", default="/joints/measured", help="The channel whose log times are kept.")
    parser.add_argument("--rcvbuf", type=int, help="The socket's receive buffer, bytes.")
    args = parser.parse_args(argv)
    topics = set(args.topics.split(",")) if args.topics else None
    print(json.dumps(asyncio.run(watch(args.url, topics, args.stamps, args.rcvbuf))), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
