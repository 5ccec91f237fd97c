#!/usr/bin/env python3
"""A viewer of physcelld's live view, speaking Foxglove's WebSocket protocol
(`foxglove.sdk.v1`, formerly `foxglove.websocket.v1`) with the PyPI `websockets` package, decoding messages with the
protobuf schemas the server advertises (as Foxglove does).

    python examples/foxglove_viewer.py --url ws://127.0.0.1:8765 --seconds 5 [--stalled 1]

Subscribes to the camera's colour and depth (raw, and compressed: JPEG and millimetre PNG, decoded
when Pillow is installed), the TF tree, the robot description, the joint
states, the scene and the status, and prints one JSON document: for each topic, how many
messages came and how long after subscribing the first did, and what the messages held (image
sizes and encodings, depth at the image centre in mm, the TF frames, the scene's entities).
`--until-scene` ends the view early once an estimated object is in the scene. `--stalled N`
first opens N more viewers that subscribe to the images and never read — the
daemon must keep serving this one and its camera must keep its rate.
"""

import argparse
import asyncio
import base64
import io
import json
import struct
import sys
import time

import websockets
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

# The `foxglove` crate's server speaks the protocol under its current name (formerly
# `foxglove.websocket.v1`; the same messages, schemas inline in the advertisements).
SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA = 0x01


def message_class(channel):
    """The protobuf class of a channel, built from the FileDescriptorSet it advertises."""
    files = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(channel["schema"]))
    pool = descriptor_pool.DescriptorPool()
    pending = list(files.file)
    # Dependencies first, whatever order the set lists them in.
    while pending:
        added = []
        for f in pending:
            try:
                pool.Add(f)
                added.append(f)
            except TypeError:
                pass
        if not added:
            raise ValueError(f"{channel['topic']}: unresolvable schema")
        pending = [f for f in pending if f not in added]
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(channel["schemaName"]))


async def advertised(ws, wanted, deadline):
    """Channels advertised for the topics `wanted`, waiting until all are or time runs out."""
    channels = {}
    while time.monotonic() < deadline and not all(t in channels for t in wanted):
        try:
            raw = await asyncio.wait_for(ws.recv(), timeout=max(0.05, deadline - time.monotonic()))
        except asyncio.TimeoutError:
            break
        if isinstance(raw, str):
            msg = json.loads(raw)
            if msg.get("op") == "advertise":
                for c in msg["channels"]:
                    channels[c["topic"]] = c
    return channels


async def stall(url, topics):
    """A viewer that subscribes and never reads."""
    ws = await websockets.connect(url, subprotocols=[SUBPROTOCOL], max_size=None,
                                  max_queue=1)
    channels = await advertised(ws, topics, time.monotonic() + 5)
    subs = [{"id": i, "channelId": channels[t]["id"]} for i, t in enumerate(topics) if t in channels]
    await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
    return ws


def summarise(topic, decoded, summary):
    if topic.endswith("/compressed"):
        summary.update(format=decoded.format, bytes=len(decoded.data), frame_id=decoded.frame_id)
        try:  # decoded too where Pillow is installed
            from PIL import Image
        except ImportError:
            return
        image = Image.open(io.BytesIO(decoded.data))
        summary.update(width=image.width, height=image.height, mode=image.mode)
        if "/depth" in topic:
            summary["centre_mm"] = image.getpixel((image.width // 2, image.height // 2))
    elif topic.endswith("/rgb") or topic.endswith("/depth"):
        summary.update(width=decoded.width, height=decoded.height, encoding=decoded.encoding,
                       frame_id=decoded.frame_id)
        if decoded.encoding == "16UC1":
            w, h = decoded.width, decoded.height
            summary["centre_mm"] = struct.unpack_from("<H", decoded.data, 2 * ((h // 2) * w + w // 2))[0]
    elif topic == "/tf":
        edges = summary.setdefault("edges", [])
        for t in decoded.transforms:
            edge = [t.parent_frame_id, t.child_frame_id]
            if edge not in edges:
                edges.append(edge)
    elif topic == "/scene":
        summary["entities"] = sorted({e.id for e in decoded.entities} | set(summary.get("entities", [])))
        summary["triangles"] = sum(len(e.triangles) for e in decoded.entities)


async def view(args):
    topics = [f"/camera/{args.camera}/rgb", f"/camera/{args.camera}/depth", "/tf",
              "/robot_description", "/joint_states", "/scene", "/physcell/status",
              f"/camera/{args.camera}/rgb/compressed", f"/camera/{args.camera}/depth/compressed"]
    stalled = [await stall(args.url, topics[:2]) for _ in range(args.stalled)]
    ws = await websockets.connect(args.url, subprotocols=[SUBPROTOCOL], max_size=None)
    channels = await advertised(ws, topics, time.monotonic() + 10)
    classes = {t: message_class(c) for t, c in channels.items() if c.get("schemaEncoding") == "protobuf"}
    subs = {i: t for i, t in enumerate(topics) if t in channels}
    await ws.send(json.dumps({"op": "subscribe",
                              "subscriptions": [{"id": i, "channelId": channels[t]["id"]} for i, t in subs.items()]}))
    subscribed = time.monotonic()
    report = {t: {"messages": 0} for t in subs.values()}
    end = subscribed + args.seconds
    while time.monotonic() < end:
        try:
            raw = await asyncio.wait_for(ws.recv(), timeout=max(0.05, end - time.monotonic()))
        except asyncio.TimeoutError:
            break
        if isinstance(raw, str) or raw[0] != MESSAGE_DATA:
            continue
        sub, _log_time = struct.unpack_from("<IQ", raw, 1)
        topic = subs[sub]
        payload = raw[13:]
        entry = report[topic]
        if entry["messages"] == 0:
            entry["first_after_s"] = time.monotonic() - subscribed
        entry["messages"] += 1
        if topic in classes:
            summarise(topic, classes[topic].FromString(payload), entry)
            if args.until_scene and report.get("/scene", {}).get("entities"):
                break
        else:
            doc = json.loads(payload)
            if topic == "/robot_description":
                entry["urdf_bytes"] = len(doc["data"])
            elif topic == "/physcell/status":
                entry["frames"] = doc["camera"]["frames"]
                entry["frame_rate_hz"] = doc["camera"]["frame_rate_hz"]
    await ws.close()
    for s in stalled:
        s.transport.abort()
    report["advertised"] = sorted(channels)
    print(json.dumps(report))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--url", default="ws://127.0.0.1:8765")
    parser.add_argument("--camera", default="wrist")
    parser.add_argument("--seconds", type=float, default=5.0)
    parser.add_argument("--stalled", type=int, default=0)
    parser.add_argument("--until-scene", action="store_true",
                        help="stop early once the scene holds an estimated object")
    args = parser.parse_args()
    asyncio.run(view(args))
    return 0


if __name__ == "__main__":
    sys.exit(main())
