"""A client of the Foxglove WebSocket protocol (``foxglove.websocket.v1``) written on the
``websockets`` library from the protocol's text, independent of the server's SDK: JSON
``serverInfo`` / ``advertise`` from the server, JSON ``subscribe`` from the client, and binary
message-data frames (opcode 0x01, uint32 subscription id, uint64 log time [ns], the payload),
all little-endian."""
from __future__ import annotations

import base64
import json
import os
import socket
import struct
import threading
import time

from websockets.sync.client import connect

SUBPROTOCOL = "foxglove.websocket.v1"
MESSAGE_DATA = 0x01
_HEADER = struct.Struct("<BIQ")


class FoxgloveClient:
    """Connects to ``url``; :meth:`subscribe` topics once advertised; a thread collects every
    message of a subscription as ``(log_time_ns, payload)`` in arrival order (:attr:`received`)."""

    def __init__(self, url: str):
        self.ws = connect(url, subprotocols=[SUBPROTOCOL], open_timeout=10, max_size=None, legacy=True)
        if self.ws.subprotocol != SUBPROTOCOL:
            raise AssertionError(f"server chose subprotocol {self.ws.subprotocol!r}")
        self.channels: dict[str, dict] = {}           # topic -> its advertised channel
        self.server_info: dict | None = None
        self.sessions: list[str] = []                 # each serverInfo's session id, in order
        self.received: dict[str, list[tuple[int, bytes]]] = {}
        self._by_sub: dict[int, str] = {}
        self._lock = threading.Condition()
        self._closed = False
        self.error: Exception | None = None
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        try:
            for frame in self.ws:
                if isinstance(frame, str):
                    msg = json.loads(frame)
                    with self._lock:
                        if msg.get("op") == "serverInfo":
                            self.server_info = msg
                            self.sessions.append(msg.get("sessionId"))
                        elif msg.get("op") == "advertise":
                            for ch in msg["channels"]:
                                self.channels[ch["topic"]] = ch
                        self._lock.notify_all()
                elif frame[0] == MESSAGE_DATA:
                    _, sub, log_time = _HEADER.unpack_from(frame)
                    with self._lock:
                        self.received[self._by_sub[sub]].append((log_time, bytes(frame[_HEADER.size:])))
                        self._lock.notify_all()
        except Exception as exc:          # the connection closed (or broke): kept to say so
            self.error = exc
        finally:
            with self._lock:
                self._closed = True
                self._lock.notify_all()

    def wait_for_channels(self, topics, timeout_s: float = 10.0) -> None:
        with self._lock:
            if not self._lock.wait_for(lambda: all(t in self.channels for t in topics), timeout_s):
                raise AssertionError(f"not advertised: {sorted(set(topics) - set(self.channels))}")

    def subscribe(self, topics) -> None:
        """Subscribe to ``topics`` (advertised already), subscription ids 1, 2, ..."""
        self.wait_for_channels(topics)
        subs = []
        with self._lock:
            for t in topics:
                sid = len(self._by_sub) + 1
                self._by_sub[sid] = t
                self.received.setdefault(t, [])
                subs.append({"id": sid, "channelId": self.channels[t]["id"]})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def wait_for(self, topic: str, count: int, timeout_s: float = 30.0) -> list[tuple[int, bytes]]:
        """The messages of ``topic`` once ``count`` have arrived (or the time ran out)."""
        end = time.monotonic() + timeout_s
        with self._lock:
            while len(self.received[topic]) < count and not self._closed:
                left = end - time.monotonic()
                if left <= 0:
                    break
                self._lock.wait(left)
            return list(self.received[topic])

    def close(self) -> None:
        self.ws.close()
        self._thread.join(timeout=5)


class StalledClient:
    """A viewer that subscribes and then never reads a byte: the protocol's handshake and one
    masked ``subscribe`` frame on a bare socket with a small receive buffer, so the server's
    frames pile up on the server's side."""

    def __init__(self, url: str, channel_ids: list[int]):
        host, port = url.removeprefix("ws://").rsplit(":", 1)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        self.sock.connect((host, int(port)))
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall((f"GET / HTTP/1.1\r\nHost: {host}:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                           f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n"
                           f"Sec-WebSocket-Protocol: {SUBPROTOCOL}\r\n\r\n").encode())
        head = b""
        while b"\r\n\r\n" not in head:
            head += self.sock.recv(1)          # the response, and not a byte more
        if not head.startswith(b"HTTP/1.1 101"):
            raise AssertionError(head.decode(errors="replace"))
        text = json.dumps({"op": "subscribe", "subscriptions": [{"id": i + 1, "channelId": c}
                                                                  for i, c in enumerate(channel_ids)]}).encode()
        mask = os.urandom(4)
        length = struct.pack("!BH", 0x80 | 126, len(text)) if len(text) > 125 else struct.pack("!B", 0x80 | len(text))
        self.sock.sendall(bytes([0x81]) + length + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(text)))

    def vanish(self) -> None:
        """Gone without a close handshake."""
        self.sock.close()
