"""Test helpers that read fleetctl's Foxglove output the way a viewer does, with no fleetctl code:

- :func:`read_mcap`: an MCAP file through the ``mcap`` reader (protobuf messages decoded with
  ``mcap-protobuf-support`` from the schemas in the file, JSON messages with ``json``);
- :class:`WsClient`: a Foxglove WebSocket client (``websockets``, subprotocol
  ``foxglove.sdk.v1``) in a thread: subscribes to the advertised channels whose topic a
  predicate accepts and decodes what arrives with the schema the server advertised.
"""

from __future__ import annotations

import base64
import json
import struct
import threading
import time
from collections import defaultdict


def read_mcap(path) -> dict:
    """``{topic: [(log_time_ns, message)]}`` (protobuf messages as protobuf objects, JSON as dicts)
    and ``{"_metadata_": {topic: channel metadata}}``."""
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    out: dict = defaultdict(list)
    meta = {}
    factory = DecoderFactory()
    decoders: dict = {}
    with open(path, "rb") as f:
        r = make_reader(f)
        for schema, channel, message in r.iter_messages(log_time_order=True):
            meta[channel.topic] = dict(channel.metadata)
            if channel.message_encoding == "json":
                out[channel.topic].append((message.log_time, json.loads(message.data)))
            else:
                dec = decoders.get(channel.id)
                if dec is None:
                    dec = decoders[channel.id] = factory.decoder_for(channel.message_encoding, schema)
                out[channel.topic].append((message.log_time, dec(message.data)))
    out["_metadata_"] = meta
    return dict(out)


def _protobuf_class(schema_name: str, schema_b64: str):
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(schema_b64))
    pool = descriptor_pool.DescriptorPool()
    for fd in fds.file:
        pool.Add(fd)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))


class WsClient(threading.Thread):
    """Connects to ``url`` (retrying until ``connect_timeout``), subscribes to every advertised
    channel whose topic ``want(topic)`` accepts, and stores ``(receive wall time, decoded)``
    per topic in :attr:`got` until :meth:`stop`."""

    def __init__(self, url: str, want, connect_timeout: float = 120.0):
        super().__init__(daemon=True)
        self.url = url
        self.want = want
        self.connect_timeout = connect_timeout
        self.got: dict = defaultdict(list)
        self.subprotocol = None
        self.server_info = None
        self.error = None
        self._halt = threading.Event()

    def run(self):
        from websockets.sync.client import connect

        end = time.monotonic() + self.connect_timeout
        while not self._halt.is_set():
            try:
                with connect(self.url, subprotocols=["foxglove.sdk.v1"], open_timeout=2) as ws:
                    self._serve(ws)
                return
            except (OSError, TimeoutError) as e:  # server not up yet
                if time.monotonic() > end:
                    self.error = f"could not connect: {e}"
                    return
                time.sleep(0.2)

    def _serve(self, ws):
        self.subprotocol = ws.subprotocol
        subs: dict = {}
        next_id = 1
        while not self._halt.is_set():
            try:
                m = ws.recv(timeout=0.2)
            except TimeoutError:
                continue
            except Exception:
                return  # server closed
            if isinstance(m, str):
                d = json.loads(m)
                if d.get("op") == "serverInfo":
                    self.server_info = d
                elif d.get("op") == "advertise":
                    new = []
                    for c in d["channels"]:
                        if self.want(c["topic"]):
                            if c["encoding"] == "protobuf":
                                dec = _protobuf_class(c["schemaName"], c["schema"]).FromString
                            else:
                                dec = json.loads
                            subs[next_id] = (c["topic"], dec)
                            new.append({"id": next_id, "channelId": c["id"]})
                            next_id += 1
                    if new:
                        ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))
            elif m and m[0] == 1:  # message data: op, subscription id u32, log time u64, payload
                sid, _t = struct.unpack_from("<IQ", m, 1)
                if sid in subs:
                    topic, dec = subs[sid]
                    self.got[topic].append((time.monotonic(), dec(m[13:])))

    def stop(self):
        self._halt.set()
        self.join(5)
