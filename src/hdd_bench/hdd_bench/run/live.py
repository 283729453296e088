"""Watching a run while it runs: its signals served on the Foxglove WebSocket protocol
(``foxglove.websocket.v1``), which Foxglove and Lichtblick open as a live connection.

:class:`LiveServer` is a tap on what the bench records: the bag writer of every mode (the direct
mode's recorder thread, the graph modes' recorder) hands it each block of samples it wrote, and
each configuration, weights and status message, as it writes them (:class:`RunBagWriter`'s
``tap``).  So the stream is the bag's, whatever the mode, and needs no ROS graph: this module does
not import rclpy.

- Every channel carries its ROS 2 message type (``cdr`` messages, a ``ros2msg`` schema with the
  message definition text, as rosbag2 writes it into an MCAP file), so Foxglove's panels decode it;
  each payload is the CDR the bag holds for that message.
- Sample topics are decimated to a viewer rate in simulated time (``rate_hz``, 1 kHz by default):
  the samples k with ``k % step == 0``, ``step = round(1 / (Ts rate_hz))``, with ``/clock`` at
  their stamps.  The bag keeps every sample.  The weights, configuration and status messages all go
  out; ``/bench/run_status`` also says ``running`` with the simulated time after each block.
- The run never waits for a viewer: the tap copies the decimated samples of a block into a bounded
  queue (``queue_blocks``) and returns; when the serving thread falls that far behind, blocks are
  dropped (counted in :attr:`LiveServer.dropped_blocks`).  The server keeps at most ``backlog``
  messages per client and drops a slow client's oldest, so a client that stops reading, or
  vanishes, costs the run nothing.

The server is the protocol's own text (``foxglove.websocket.v1``: JSON ``serverInfo``,
``advertise``, ``subscribe``; binary message data) on the ``websockets`` library, which Foxglove
and Lichtblick both speak; the foxglove-sdk's server (0.30) offers only its newer
``foxglove.sdk.v1`` subprotocol.

:func:`serve_bag` sends a finished bag's messages (the bag's own CDR and schemas) at a pace in
simulated seconds per wall second: ``hdd-bench replay BAG --live``.
"""
from __future__ import annotations

import asyncio
import collections
import functools
import json
import socket
import struct
import threading
import time
from pathlib import Path

import numpy as np

from hdd_common.cdr import FixedLayout
from hdd_common.topics import CONFIG_TOPIC, STATUS_TOPIC, TOPICS, WEIGHTS_TOPIC, WEIGHTS_TYPE, Topic, clock_cdr

LIVE_HOST = "127.0.0.1"      # loopback: a viewer on this machine (a --live-host of 0.0.0.0 serves the network)
LIVE_PORT = 8765             # the port Foxglove's "Foxglove WebSocket" connection proposes
LIVE_RATE_HZ = 1000.0        # samples per simulated second on each sample topic: what a plot panel takes
QUEUE_BLOCKS = 64            # decimated blocks waiting to be served before new ones are dropped
# messages the server buffers per client before it drops that client's oldest: three of the
# direct mode's blocks at 1 kHz (0.5 s, about 5500 messages of every topic), which the serving
# thread queues faster than a socket takes them
BACKLOG = 16384
# the kernel's send buffer per client [bytes]: small, so what a slow viewer has not taken waits in
# its BACKLOG (the oldest dropped, the newest kept), not in megabytes of stale socket buffer
SEND_BUFFER = 64 * 1024
CLOCK_TOPIC, CLOCK_TYPE = "/clock", "rosgraph_msgs/msg/Clock"
STRING_TYPE = "std_msgs/msg/String"
_CLOCK_LAYOUT = FixedLayout(CLOCK_TYPE)


@functools.cache
def _typestore():
    from rosbags.typesys import Stores, get_typestore
    return get_typestore(Stores.ROS2_JAZZY)      # the bags' own (hdd_bench.bags.format)


def message_definition(msgtype: str) -> str:
    """The ``ros2msg`` definition text of a message type, its nested types after it (the text
    rosbag2 puts in an MCAP schema record and Foxglove parses)."""
    text, _ = _typestore().generate_msgdef(msgtype, ros_version=2)
    return text


def _string_cdr(text: str) -> bytes:
    store = _typestore()
    return bytes(store.serialize_cdr(store.types[STRING_TYPE](data=text), STRING_TYPE))


class LiveServer:
    """A Foxglove WebSocket server on ``host:port`` (``port`` 0: any free one, :attr:`port` says
    which) fed by the bag writers it is handed to as their ``tap``; one run after another (a
    campaign) each start a new session, so a viewer's time axis starts again with each run.

    Parameters
    ----------
    port, host
        Where to listen (loopback by default).
    rate_hz : float
        The viewer rate of each sample topic [samples per simulated second]; at or above the
        run's sample rate every sample goes out.
    queue_blocks : int
        Decimated blocks the serving thread may be behind before new ones are dropped.
    backlog : int
        Messages buffered per client (the oldest dropped when full).
    """

    def __init__(self, port: int = LIVE_PORT, host: str = LIVE_HOST, rate_hz: float = LIVE_RATE_HZ,
                 queue_blocks: int = QUEUE_BLOCKS, backlog: int = BACKLOG):
        if not rate_hz > 0:
            raise ValueError(f"live rate {rate_hz!r} Hz: give a positive number of samples per second (--live-rate)")
        self.rate_hz = float(rate_hz)
        self._subscribed = threading.Condition()
        self.subscriptions: dict[str, int] = collections.Counter()      # topic -> clients subscribed now
        self._server = _WebSocketServer(host, port, backlog, self)
        self.host, self.port = host, self._server.port
        self._channels: dict[str, object] = {}
        self._items: collections.deque = collections.deque()
        self._wake = threading.Condition()
        self._data_items = 0
        self._pending = 0             # items queued or being served
        self.queue_blocks = queue_blocks
        self.dropped_blocks = 0
        self.sent = 0                 # messages handed to the server
        self.error = ""               # the first item the serving thread could not serve, if any
        self.runs = 0
        self._closing = False
        # this run's state, as the tap sees it (the writer's thread) ...
        self._step, self._ts_ns, self._names = 1, 0, []
        # ... and as the serving thread does
        self._topics: list[Topic] = []
        self._run_id = ""
        self._advertised: set[str] = set()      # the topics with a channel (or one queued: a replay's)
        for t in TOPICS:              # advertised before any run, so a viewer can subscribe first
            self._channel(t.name, t.msgtype)
        for name, msgtype in ((CLOCK_TOPIC, CLOCK_TYPE), (WEIGHTS_TOPIC, WEIGHTS_TYPE), (STATUS_TOPIC, STRING_TYPE),
                              (CONFIG_TOPIC, STRING_TYPE)):
            self._channel(name, msgtype)
        self._thread = threading.Thread(target=self._serve, name="live-server", daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    # -- the tap: called by the bag writer on its own thread; each returns at once ---------------

    def begin(self, topics: list[Topic], types: dict[str, str], config: dict) -> None:
        """A run's bag opened: its sample ``topics`` and the other topics' message ``types``."""
        ts = config.get("params", {}).get("bench", {}).get("sample_time_s")
        self._ts_ns = int(round(ts * 1e9)) if ts else 0
        self._step = max(1, int(round(1.0 / (ts * self.rate_hz)))) if ts else 1
        self._names = list(dict.fromkeys(s for t in topics for s in t.signals))
        self._put(("begin", list(topics), dict(types), config.get("run_id", "")), data=False)

    def samples(self, stamps_ns: np.ndarray, signals: dict[str, np.ndarray]) -> None:
        """One block the bag wrote: its samples at the viewer rate are queued (copied), or dropped
        when the serving thread is :attr:`queue_blocks` behind."""
        if not len(stamps_ns) or not self._ts_ns:
            return
        first = int(stamps_ns[0]) // self._ts_ns
        pick = slice((-first) % self._step, len(stamps_ns), self._step)
        stamps = np.array(stamps_ns[pick])
        if stamps.size:
            self._put(("samples", stamps, {s: np.array(signals[s][pick], dtype=float) for s in self._names},
                       int(stamps_ns[-1]) + self._ts_ns), data=True)

    def message(self, topic: str, stamp_ns: int, cdr: bytes) -> None:
        """One message the bag wrote (configuration, status, a weights snapshot), its CDR."""
        self._put(("messages", topic, [int(stamp_ns)], [bytes(cdr)]), data=topic != STATUS_TOPIC)

    def messages(self, topic: str, stamps_ns: np.ndarray, payloads) -> None:
        """Messages the bag wrote as a block (the direct mode's weights snapshots): ``payloads[i]`` at ``stamps_ns[i]``."""
        self._put(("messages", topic, [int(s) for s in stamps_ns], [bytes(p) for p in payloads]), data=True)

    def end(self) -> None:
        """The run's bag closed."""
        self._put(("end",), data=False)

    def _put(self, item: tuple, data: bool, wait: bool = False) -> None:
        """Queue ``item``; a ``data`` item is dropped while :attr:`queue_blocks` of them wait
        (``wait``: waited for instead, for a replay, which has no run to keep up with)."""
        with self._wake:
            if data:
                if wait:
                    self._wake.wait_for(lambda: self._data_items < self.queue_blocks or self._closing)
                elif self._data_items >= self.queue_blocks:
                    self.dropped_blocks += 1
                    return
                self._data_items += 1
            self._items.append((data, item))
            self._pending += 1
            self._wake.notify_all()

    # -- the serving thread ------------------------------------------------------------------------

    def _channel(self, topic: str, msgtype: str, encoding: str = "ros2msg", definition: bytes | None = None) -> int:
        """The channel id of ``topic``, advertised with its type's definition (or the one given: a bag's schema)."""
        ch = self._channels.get(topic)
        if ch is None:
            self._advertised.add(topic)
            text = message_definition(msgtype) if definition is None else bytes(definition).decode()
            ch = self._channels[topic] = len(self._channels) + 1
            self._server.advertise({"id": ch, "topic": topic, "encoding": "cdr", "schemaName": msgtype,
                                    "schema": text, "schemaEncoding": encoding})
        return ch

    def _log_block(self, topic: str, stamps_ns: np.ndarray, payloads: np.ndarray) -> None:
        self._server.send_block(self._channels[topic], stamps_ns, payloads)
        self.sent += len(stamps_ns)

    def _log(self, topic: str, payload: bytes, stamp_ns: int) -> None:
        self._server.send(self._channels[topic], stamp_ns, payload)
        self.sent += 1

    def _serve(self) -> None:
        while True:
            with self._wake:
                while not self._items and not self._closing:
                    self._wake.wait()
                if not self._items:
                    return
                data, item = self._items.popleft()
                if data:
                    self._data_items -= 1
                    self._wake.notify_all()
            try:
                self._handle(item)
            except Exception as exc:        # the serving's trouble never reaches the run: the next item goes on
                self.dropped_blocks += 1
                self.error = self.error or f"{type(exc).__name__}: {exc}"
            self._server.wake()
            with self._wake:
                self._pending -= 1
                self._wake.notify_all()

    def _handle(self, item: tuple) -> None:
        kind = item[0]
        if kind == "begin":
            _, topics, types, run_id = item
            if self.runs:
                self._server.new_session()        # a new run's time starts again at 0
            self.runs += 1
            self._topics = topics
            for t in topics:
                self._channel(t.name, t.msgtype)
            for name, msgtype in types.items():
                self._channel(name, msgtype)
            self._run_id = run_id
        elif kind == "samples":
            _, stamps, signals, upto_ns = item
            zeros = np.zeros(stamps.size)
            for t in self._topics:
                # the bag's own encoding of the topic (hdd_common.cdr), every message of the block at once
                names = list(t.signals)
                values = np.column_stack([zeros if i is None else signals[names[i]] for i in t.columns()])
                self._log_block(t.name, stamps, t.layout.encode(stamps, values))
            self._log_block(CLOCK_TOPIC, stamps, _CLOCK_LAYOUT.encode(stamps, zeros))
            running = {"run_id": self._run_id, "status": "running", "sim_time_s": round(upto_ns * 1e-9, 6)}
            self._log(STATUS_TOPIC, _string_cdr(json.dumps(running)), int(stamps[-1]))
        elif kind == "channel":
            self._channel(*item[1:])
        elif kind == "messages":
            _, topic, stamps, payloads = item
            for st, p in zip(stamps, payloads):
                self._log(topic, p, st)

    # -- waiting for a viewer, closing ------------------------------------------------------------

    def wait_for_subscriber(self, topic: str = "/drive/pes", timeout_s: float | None = None) -> bool:
        """Wait until a client has subscribed to ``topic``; True if one has (False: the time ran out)."""
        with self._subscribed:
            return self._subscribed.wait_for(lambda: self.subscriptions[topic] > 0, timeout_s)

    def flush(self, timeout_s: float | None = None) -> bool:
        """Wait until every queued item has been handed to the server; True if it has."""
        with self._wake:
            return self._wake.wait_for(lambda: self._pending == 0, timeout_s)

    def close(self) -> None:
        """Serve what is queued, then stop the server (idempotent)."""
        if self._closing:
            return
        with self._wake:
            self._closing = True
            self._wake.notify_all()
        self._thread.join(timeout=30)
        end = time.monotonic() + 2.0      # the viewers that read get the run's end (its status)
        while time.monotonic() < end and self._server.unsent():
            time.sleep(0.02)
        self._server.stop()

    def __enter__(self) -> "LiveServer":
        return self

    def __exit__(self, *exc) -> bool:
        self.close()
        return False


SUBPROTOCOL = "foxglove.websocket.v1"
MESSAGE_DATA = 0x01       # the binary frame: opcode, uint32 subscription id, uint64 log time [ns], payload
_FRAME = struct.Struct("<BIQ")


class _Client:
    """One viewer: its subscriptions and what waits to be sent to it (control messages in order,
    message data in a queue of ``backlog`` frames that drops its oldest when full)."""

    def __init__(self, ws, backlog: int):
        self.ws = ws
        self.subs: dict[int, int] = {}          # channel id -> subscription id
        self.control: collections.deque = collections.deque()
        self.data: collections.deque = collections.deque(maxlen=backlog)
        self.dropped = 0                        # frames dropped from a full queue
        self.ready = asyncio.Event()


class _WebSocketServer:
    """The Foxglove WebSocket protocol's server side, on the ``websockets`` library, in an asyncio
    loop on a thread of its own: ``serverInfo`` and ``advertise`` to each client, its ``subscribe``
    and ``unsubscribe`` taken, each message of a channel framed once per subscribed client.  A
    client is sent to at the pace it reads; one that stops reading loses its oldest frames, one
    that goes away is forgotten, and :meth:`send` never waits for either."""

    def __init__(self, host: str, port: int, backlog: int, live: LiveServer):
        self.backlog, self.live = backlog, live
        self.channels: dict[int, dict] = {}
        self.clients: set[_Client] = set()
        self.session = str(time.time_ns())
        self._lock = threading.Lock()
        self._loop = asyncio.new_event_loop()
        started = threading.Event()
        failed: list[BaseException] = []

        def run() -> None:
            asyncio.set_event_loop(self._loop)
            try:
                self._ws = self._loop.run_until_complete(self._start(host, port))
            except BaseException as exc:        # the port taken, a bad host: said in the caller's thread
                failed.append(exc)
                started.set()
                return
            started.set()
            self._loop.run_forever()
        self._thread = threading.Thread(target=run, name="live-websocket", daemon=True)
        self._thread.start()
        started.wait()
        if failed:
            raise OSError(f"live server on {host}:{port}: {failed[0]}; choose another port (--live PORT)")
        self.port = self._ws.sockets[0].getsockname()[1]

    async def _start(self, host, port):
        from websockets.asyncio.server import serve
        return await serve(self._handler, host, port, subprotocols=[SUBPROTOCOL], compression=None,
                           max_size=2 ** 20, ping_interval=None, close_timeout=1)

    def _info(self) -> str:
        return json.dumps({"op": "serverInfo", "name": "hdd-bench", "capabilities": [],
                           "supportedEncodings": [], "metadata": {}, "sessionId": self.session})

    async def _handler(self, ws) -> None:
        client = _Client(ws, self.backlog)
        sock = ws.transport.get_extra_info("socket")
        if sock is not None:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, SEND_BUFFER)
        with self._lock:
            client.control.append(self._info())
            if self.channels:
                client.control.append(json.dumps({"op": "advertise", "channels": list(self.channels.values())}))
            self.clients.add(client)
        client.ready.set()
        sender = asyncio.ensure_future(self._send_to(client))
        try:
            async for text in ws:
                if isinstance(text, str):
                    self._request(client, json.loads(text))
        except Exception:       # a client that went away, or spoke nonsense: forgotten
            pass
        finally:
            sender.cancel()
            with self._lock:
                self.clients.discard(client)
            for ch in list(client.subs):
                self._subscribed(ch, -1)

    def _request(self, client: _Client, msg: dict) -> None:
        if msg.get("op") == "subscribe":
            for sub in msg.get("subscriptions", []):
                ch = sub.get("channelId")
                if ch in self.channels and ch not in client.subs:
                    client.subs[ch] = int(sub["id"])
                    self._subscribed(ch, +1)
        elif msg.get("op") == "unsubscribe":
            ids = set(msg.get("subscriptionIds", []))
            for ch, sid in list(client.subs.items()):
                if sid in ids:
                    del client.subs[ch]
                    self._subscribed(ch, -1)

    def _subscribed(self, ch: int, change: int) -> None:
        topic = self.channels[ch]["topic"]
        with self.live._subscribed:
            self.live.subscriptions[topic] += change
            self.live._subscribed.notify_all()

    async def _send_to(self, client: _Client) -> None:
        try:
            while True:
                await client.ready.wait()
                client.ready.clear()
                while client.control or client.data:
                    frame = client.control.popleft() if client.control else client.data.popleft()
                    await client.ws.send(frame)         # waits while this client's socket is full: its queue drops
        except Exception:         # the client went away: its handler forgets it
            pass

    # -- from the serving thread --------------------------------------------------------------------

    def _clients(self) -> list[_Client]:
        with self._lock:          # the set changes on the loop's thread as viewers come and go
            return list(self.clients)

    def advertise(self, channel: dict) -> None:
        with self._lock:
            self.channels[channel["id"]] = channel
            text = json.dumps({"op": "advertise", "channels": [channel]})
            for c in self.clients:
                c.control.append(text)

    def new_session(self) -> None:
        with self._lock:
            self.session = str(time.time_ns())
            for c in self.clients:
                c.control.append(self._info())

    def send(self, channel: int, stamp_ns: int, payload: bytes) -> None:
        for c in self._clients():
            sid = c.subs.get(channel)
            if sid is not None:
                if len(c.data) == self.backlog:
                    c.dropped += 1
                c.data.append(_FRAME.pack(MESSAGE_DATA, sid, stamp_ns) + payload)

    def send_block(self, channel: int, stamps_ns: np.ndarray, payloads: np.ndarray) -> None:
        """:meth:`send` of ``payloads[i]`` (an ``(n, size)`` uint8 array) at ``stamps_ns[i]``, framed in one numpy step."""
        n, size = payloads.shape
        for c in self._clients():
            sid = c.subs.get(channel)
            if sid is None:
                continue
            frames = np.empty((n, _FRAME.size + size), dtype=np.uint8)
            frames[:, 0] = MESSAGE_DATA
            frames[:, 1:5] = np.frombuffer(struct.pack("<I", sid), dtype=np.uint8)
            frames[:, 5:13] = np.asarray(stamps_ns, dtype="<u8").view(np.uint8).reshape(n, 8)
            frames[:, 13:] = payloads
            buf, width = frames.tobytes(), frames.shape[1]
            c.dropped += max(0, len(c.data) + n - self.backlog)
            c.data.extend(buf[i:i + width] for i in range(0, n * width, width))

    def unsent(self) -> bool:
        """Frames wait for a client that still reads (not one whose queue is full: it stalled)."""
        return any((c.control or c.data) and len(c.data) < self.backlog for c in self._clients())

    def wake(self) -> None:
        """Have every client's sender look at its queue (once per served item, not per message)."""
        for c in self._clients():
            self._loop.call_soon_threadsafe(c.ready.set)

    def stop(self) -> None:
        async def shut():
            self._ws.close()
            await self._ws.wait_closed()
        try:
            asyncio.run_coroutine_threadsafe(shut(), self._loop).result(timeout=10)
        except Exception:
            pass
        self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join(timeout=10)


def serve_bag(path: Path, live: LiveServer, rate: float = 1.0, loop: bool = False, log=None) -> int:
    """Send a run bag's messages to ``live``'s viewers, with the bag's own schemas and CDR: its
    sample topics at the viewer rate (the samples k with ``k % step == 0``, ``/clock`` with them),
    its other messages (configuration, weights, status) all, at ``rate`` simulated seconds per
    wall second (``rate`` 0: as fast as the serving thread takes them).  Returns the messages
    sent; ``loop``: again from the start until interrupted.  Nothing is dropped: the replay waits
    for the serving thread, not a viewer (a slow viewer loses its oldest messages)."""
    from mcap.reader import make_reader

    from hdd_bench.bags import BagError, read_run_bag
    bag = read_run_bag(path, topics=set())
    ts_ns = int(round(bag.ts * 1e9))
    every_ns = ts_ns * max(1, int(round(1.0 / (bag.ts * live.rate_hz))))
    sample_topics = set(bag.config.get("topics", []))
    files = sorted(Path(path).glob("*.mcap"))
    if not files:
        raise BagError(f"{path}: no MCAP file; give a run bag's folder")
    sent = 0
    while True:
        live._put(("begin", [], {}, bag.config.get("run_id", "")), data=False)     # a new session per pass
        t0, clock = time.monotonic(), -1
        with open(files[0], "rb") as f:
            for schema, channel, msg in make_reader(f).iter_messages(log_time_order=True):
                t = int(msg.log_time)
                if channel.topic in sample_topics and t % every_ns:
                    continue
                if rate > 0:
                    ahead = t * 1e-9 / rate - (time.monotonic() - t0)
                    if ahead > 0:
                        time.sleep(ahead)
                if schema is not None and channel.topic not in live._advertised:
                    live._advertised.add(channel.topic)
                    live._put(("channel", channel.topic, schema.name, schema.encoding, bytes(schema.data)), data=False)
                if channel.topic in sample_topics and t != clock:
                    clock = t
                    live._put(("messages", CLOCK_TOPIC, [t], [clock_cdr(t)]), data=True, wait=True)
                live._put(("messages", channel.topic, [t], [bytes(msg.data)]), data=True, wait=True)
                sent += 1
        live.end()
        if log:
            log(f"served {sent} messages of {path} on {live.url}")
        if not loop:
            return sent
