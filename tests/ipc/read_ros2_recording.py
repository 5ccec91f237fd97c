"""Reads a physcell `ros2`-profile recording with two independent ROS 2 bag readers and
prints what they found as JSON, for tests/ipc/record.rs to check.

- rosbags (its own MCAP reader and CDR deserialiser), with the types taken from the
  file's `ros2msg` schemas; each schema is also registered against ROS 2 Humble's own
  definitions of the type (rosbags refuses a type whose fields differ), and messages of
  Humble types are deserialised a second time with Humble's definitions;
- the PyPI `mcap` reader with `mcap-ros2-support`'s decoder, from the same schemas.

Usage: read_ros2_recording.py RECORDING.mcap
"""

import json
import sys
from collections import Counter
from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore


def depth_in_mm(msg, msgtype):
    """A depth message's pixels in millimetres (REP 118: 16UC1 mm, 32FC1 m, PNG mm)."""
    if msgtype == "sensor_msgs/msg/CompressedImage":
        import io

        from PIL import Image

        image = Image.open(io.BytesIO(bytes(msg.data)))
        return "png:" + image.mode, np.asarray(image, dtype=np.float64)
    data = bytes(msg.data)
    if msg.encoding == "16UC1":
        pixels = np.frombuffer(data, dtype="<u2").astype(np.float64)
    elif msg.encoding == "32FC1":
        pixels = np.frombuffer(data, dtype="<f4").astype(np.float64) * 1000.0
    else:
        raise ValueError(f"depth encoding {msg.encoding}")
    return msg.encoding, pixels.reshape(msg.height, msg.width)


def main():
    path = Path(sys.argv[1])
    humble = get_typestore(Stores.ROS2_HUMBLE)
    report = {"rosbags": {}, "mcap_ros2": {}, "humble_checked": [], "depth": None}
    counts, types = Counter(), {}
    with AnyReader([path]) as reader:
        for c in reader.connections:
            types[c.topic] = c.msgtype
            known = c.msgtype in humble.fielddefs
            humble.register(get_types_from_msg(c.msgdef.data, c.msgtype))
            if known:
                report["humble_checked"].append(c.msgtype)
        for c, _, raw in reader.messages():
            msg = reader.deserialize(raw, c.msgtype)
            if c.msgtype in report["humble_checked"]:
                humble.deserialize_cdr(raw, c.msgtype)
            counts[c.topic] += 1
            if "/depth" in c.topic and report["depth"] is None:
                encoding, mm = depth_in_mm(msg, c.msgtype)
                report["depth"] = {
                    "topic": c.topic,
                    "encoding": encoding,
                    "frame_id": msg.header.frame_id,
                    "mm": mm.ravel().tolist(),
                }
            if c.topic == "/tf":
                report.setdefault("tf_children", set()).update(
                    t.child_frame_id for t in msg.transforms
                )
            if c.topic == "/objects":
                report["objects"] = [
                    [d.results[0].hypothesis.class_id, d.results[0].hypothesis.score, d.id]
                    for d in msg.detections
                ]
            if c.topic == "/physcell/session":
                report["session_cell"] = json.loads(msg.data)["cell"]
    report["rosbags"] = {"counts": dict(counts), "types": types}
    report["tf_children"] = sorted(report.get("tf_children", ()))
    report["humble_checked"] = sorted(set(report["humble_checked"]))

    counts = Counter()
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        profile = reader.get_header().profile
        for _, channel, _, decoded in reader.iter_decoded_messages():
            assert decoded is not None
            counts[channel.topic] += 1
    report["mcap_ros2"] = {"counts": dict(counts), "profile": profile}
    print(json.dumps(report))


if __name__ == "__main__":
    main()
