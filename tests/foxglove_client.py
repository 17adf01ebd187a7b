"""A client of Foxglove's WebSocket protocol (the ``websockets`` package), for the live view's
tests and bench_live: connect, subscribe to every advertised channel, decode each message
by its advertised schema (JSON, or protobuf from the advertised FileDescriptorSet).

It runs its own asyncio loop in a thread. :meth:`FoxgloveClient.pause` stops reading (a
client that stalls: the server's per-client backlog fills and drops), :meth:`resume` reads on.
"""

from __future__ import annotations

import asyncio
import base64
import json
import struct
import threading
from collections import defaultdict
from typing import Any

# The SDK's servers speak "foxglove.sdk.v1"; older ones "foxglove.websocket.v1" (same wire).
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
OP_MESSAGE_DATA, OP_TIME = 0x01, 0x02


def _protobuf_class(schema_name: str, schema_b64: str) -> Any:
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(schema_b64))
    pool = descriptor_pool.DescriptorPool()
    for f in fds.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))


class FoxgloveClient:
    """Subscribe to every channel of the server at ``url`` and keep what arrives.

    Attributes
    ----------
    channels : dict[str, dict]
        Advertised channels by topic (id, encoding, schemaName, schema, ...).
    messages : dict[str, list[tuple[int, Any]]]
        (log time [ns], decoded message) per topic, in arrival order.
    times : list[int]
        Server time broadcasts [ns].
    subprotocol : str
        The subprotocol the server chose.
    """

    def __init__(self, url: str) -> None:
        self.url = url
        self.channels: dict[str, dict[str, Any]] = {}
        self.messages: dict[str, list[tuple[int, Any]]] = defaultdict(list)
        self.times: list[int] = []
        self.subprotocol = ""
        self.error: BaseException | None = None
        self.closed = False
        self._subs: dict[int, tuple[str, Any]] = {}
        self._reading = threading.Event()
        self._reading.set()
        self._stop = threading.Event()
        self._subscribed = threading.Event()
        self._thread = threading.Thread(target=self._run, name="foxglove-client", daemon=True)

    def start(self, wait_s: float | None = 15.0) -> FoxgloveClient:
        """Connect (retrying until the server is up) and subscribe; ``wait_s``: block until
        subscribed (None: return at once, e.g. before starting the server in this thread)."""
        self._thread.start()
        if wait_s is not None and not self._subscribed.wait(wait_s):
            raise RuntimeError(f"no advertise from {self.url}: {self.error}")
        return self

    def pause(self) -> None:
        self._reading.clear()

    def resume(self) -> None:
        self._reading.set()

    def stop(self) -> None:
        self._stop.set()
        self._reading.set()
        self._thread.join(10)

    def count(self, topic: str) -> int:
        return len(self.messages.get(topic, ()))

    # -- the loop ----------------------------------------------------------------------
    def _run(self) -> None:
        from websockets.exceptions import ConnectionClosed

        try:
            asyncio.run(self._main())
        except ConnectionClosed:
            self.closed = True  # the server stopped
        except BaseException as err:  # reported through .error and the tests' asserts
            self.error = err
            self._subscribed.set()

    async def _connect(self) -> Any:
        """Connect, retrying while the server is not up yet (a command still starting)."""
        import websockets

        for _ in range(200):
            try:
                return await websockets.connect(
                    self.url, subprotocols=SUBPROTOCOLS, proxy=None, max_size=None
                )
            except OSError:
                if self._stop.is_set():
                    raise
                await asyncio.sleep(0.05)
        raise ConnectionError(f"no server at {self.url}")

    async def _main(self) -> None:
        async with await self._connect() as ws:
            self.subprotocol = ws.subprotocol or ""
            while not self._stop.is_set():
                if not self._reading.is_set():
                    await asyncio.sleep(0.02)  # stalled: nothing read, the socket fills
                    continue
                try:
                    msg = await asyncio.wait_for(ws.recv(), 0.1)
                except TimeoutError:
                    continue
                if isinstance(msg, str):
                    await self._control(ws, json.loads(msg))
                else:
                    self._binary(msg)

    async def _control(self, ws: Any, msg: dict[str, Any]) -> None:
        if msg.get("op") != "advertise":
            return
        subs = []
        for ch in msg["channels"]:
            self.channels[ch["topic"]] = ch
            sub_id = len(self._subs) + 1
            if ch["encoding"] == "json":
                decode: Any = json.loads
            else:
                decode = _protobuf_class(ch["schemaName"], ch["schema"]).FromString
            self._subs[sub_id] = (ch["topic"], decode)
            subs.append({"id": sub_id, "channelId": ch["id"]})
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
        self._subscribed.set()

    def _binary(self, data: bytes) -> None:
        if data[0] == OP_MESSAGE_DATA:
            sub_id, log_time = struct.unpack_from("<IQ", data, 1)
            topic, decode = self._subs[sub_id]
            self.messages[topic].append((log_time, decode(data[13:])))
        elif data[0] == OP_TIME:
            self.times.append(struct.unpack_from("<Q", data, 1)[0])


def main() -> None:
    """``python tests/foxglove_client.py URL``: read every channel until stdin closes, then
    print the messages received per topic as JSON (a client in its own process, as a
    browser is: its memory and CPU are not the served process's)."""
    import sys

    client = FoxgloveClient(sys.argv[1]).start()
    print("subscribed", file=sys.stderr, flush=True)
    sys.stdin.read()
    client.stop()
    counts = {topic: len(msgs) for topic, msgs in client.messages.items()}
    print(json.dumps({"counts": counts, "error": str(client.error or "")}))


if __name__ == "__main__":
    main()
