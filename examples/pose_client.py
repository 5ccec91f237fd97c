"""A Python client of a running physcelld: reads the latest pose estimate and one RGB-D frame
over iceoryx2 shared memory, asks the daemon for its status over the control service, and
prints them as JSON; with --pick it also asks for a pick and prints the answer.

    pip install iceoryx2==0.10.0
    python3 examples/pose_client.py --cell sim-cell [--camera wrist] [--timeout 30]
    python3 examples/pose_client.py --pick '{"object": "rawlings_baseball", "place": "near-left"}'

The ctypes structures mirror the `#[repr(C)]` types of `src/ipc/layout.rs` (the README lists
their layouts); iceoryx2 matches them to the daemon's by type name, size and alignment.
"""

import argparse
import ctypes
import json
import sys
import time

import iceoryx2 as iox2

MAX_POSES = 64
CONTROL_TEXT_BYTES = 16384
# Request kinds (the README lists them all).
STATUS, PICK = 1, 10


class Transform(ctypes.Structure):
    """Translation (m) and quaternion x, y, z, w."""

    _fields_ = [
        ("translation", ctypes.c_double * 3),
        ("rotation_xyzw", ctypes.c_double * 4),
    ]

    @staticmethod
    def type_name() -> str:
        return "physcell_TransformV1"


class PoseEstimate(ctypes.Structure):
    _fields_ = [
        ("object_id", ctypes.c_uint32),
        ("instance", ctypes.c_uint32),
        ("status", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
        ("score", ctypes.c_double),
        ("frame_id", ctypes.c_uint64),
        ("world", Transform),
        ("camera", Transform),
    ]

    @staticmethod
    def type_name() -> str:
        return "physcell_PoseEstimateV1"


class PoseArray(ctypes.Structure):
    _fields_ = [
        ("estimate_id", ctypes.c_uint64),
        ("frame_id", ctypes.c_uint64),
        ("unix_ns", ctypes.c_uint64),
        ("seconds", ctypes.c_double),
        ("count", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
        ("poses", PoseEstimate * MAX_POSES),
    ]

    @staticmethod
    def type_name() -> str:
        return "physcell_PoseArrayV1"


class FrameHeader(ctypes.Structure):
    _fields_ = [
        ("frame_id", ctypes.c_uint64),
        ("capture_ns", ctypes.c_uint64),
        ("publish_unix_ns", ctypes.c_uint64),
        ("width", ctypes.c_uint32),
        ("height", ctypes.c_uint32),
        ("fx", ctypes.c_double),
        ("fy", ctypes.c_double),
        ("cx", ctypes.c_double),
        ("cy", ctypes.c_double),
        ("depth_scale_mm", ctypes.c_double),
        ("camera_pose", Transform),
        ("rgb_offset", ctypes.c_uint32),
        ("rgb_bytes", ctypes.c_uint32),
        ("depth_offset", ctypes.c_uint32),
        ("depth_bytes", ctypes.c_uint32),
    ]

    @staticmethod
    def type_name() -> str:
        return "physcell_FrameHeaderV1"


class ControlRequest(ctypes.Structure):
    """A control request: a kind and a UTF-8 text argument."""

    _fields_ = [
        ("kind", ctypes.c_uint32),
        ("text_len", ctypes.c_uint32),
        ("value", ctypes.c_double),
        ("text", ctypes.c_uint8 * CONTROL_TEXT_BYTES),
    ]

    @staticmethod
    def type_name() -> str:
        return "physcell_ControlRequestV1"


class ControlResponse(ctypes.Structure):
    """The answer: ok and a JSON document."""

    _fields_ = [
        ("kind", ctypes.c_uint32),
        ("ok", ctypes.c_uint32),
        ("text_len", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
        ("text", ctypes.c_uint8 * CONTROL_TEXT_BYTES),
    ]

    @staticmethod
    def type_name() -> str:
        return "physcell_ControlResponseV1"


def control(node, cell: str, kind: int, text: str = "", timeout: float = 120.0):
    """Sends one control request; (ok, the answer's JSON), or None after `timeout` seconds."""
    service = (
        node.service_builder(iox2.ServiceName.new(f"physcell/{cell}/control"))
        .request_response(ControlRequest, ControlResponse)
        .open()
    )
    client = service.client_builder().create()
    data = text.encode()
    request = ControlRequest(kind=kind, text_len=len(data), value=float("nan"))
    ctypes.memmove(request.text, data, len(data))
    pending = client.send_copy(request)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        response = pending.receive()
        if response is not None:
            r = response.payload().contents
            return r.ok == 1, json.loads(bytes(r.text[: r.text_len]).decode())
        time.sleep(0.005)
    return None


def receive(subscriber, timeout: float):
    """The next sample, or None after `timeout` seconds."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        sample = subscriber.receive()
        if sample is not None:
            return sample
        time.sleep(0.005)
    return None


def latest_poses(node, cell: str, timeout: float):
    service = (
        node.service_builder(iox2.ServiceName.new(f"physcell/{cell}/poses"))
        .publish_subscribe(PoseArray)
        .open()
    )
    sample = receive(service.subscriber_builder().create(), timeout)
    if sample is None:
        return None
    p = sample.payload().contents
    return {
        "estimate_id": p.estimate_id,
        "frame_id": p.frame_id,
        "seconds": p.seconds,
        "poses": [
            {
                "object_id": e.object_id,
                "instance": e.instance,
                "status": e.status,
                "score": e.score,
                "frame_id": e.frame_id,
                "world": {
                    "translation": list(e.world.translation),
                    "rotation_xyzw": list(e.world.rotation_xyzw),
                },
                "camera": {
                    "translation": list(e.camera.translation),
                    "rotation_xyzw": list(e.camera.rotation_xyzw),
                },
            }
            for e in p.poses[: p.count]
        ],
    }


def one_frame(node, cell: str, camera: str, timeout: float):
    service = (
        node.service_builder(iox2.ServiceName.new(f"physcell/{cell}/camera/{camera}/rgbd"))
        .publish_subscribe(iox2.Slice[ctypes.c_uint8])
        .user_header(FrameHeader)
        .open()
    )
    sample = receive(service.subscriber_builder().create(), timeout)
    if sample is None:
        return None
    h = sample.user_header().contents
    base = sample.payload().as_ptr()
    depth = (ctypes.c_uint16 * (h.depth_bytes // 2)).from_address(base + h.depth_offset)
    valid = sum(1 for d in depth if d > 0)
    return {
        "frame_id": h.frame_id,
        "width": h.width,
        "height": h.height,
        "fx": h.fx,
        "depth_scale_mm": h.depth_scale_mm,
        "valid_depth_pixels": valid,
        "camera_translation": list(h.camera_pose.translation),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cell", default="sim-cell")
    parser.add_argument("--camera", default="wrist")
    parser.add_argument("--timeout", type=float, default=30.0)
    parser.add_argument("--pick", help="a pick request (JSON, see the README)")
    args = parser.parse_args()
    iox2.set_log_level_from_env_or(iox2.LogLevel.Error)
    node = iox2.NodeBuilder.new().create(iox2.ServiceType.Ipc)
    poses = latest_poses(node, args.cell, args.timeout)
    frame = one_frame(node, args.cell, args.camera, args.timeout)
    status = control(node, args.cell, STATUS, timeout=args.timeout)
    out = {"poses": poses, "frame": frame, "status": status and status[1]}
    picked = None
    if args.pick:
        picked = control(node, args.cell, PICK, args.pick, timeout=max(args.timeout, 120.0))
        out["pick"] = picked and {"ok": picked[0], "answer": picked[1]}
    print(json.dumps(out))
    answered = all(x is not None for x in (poses, frame, status))
    return 0 if answered and (not args.pick or (picked and picked[0])) else 1


if __name__ == "__main__":
    sys.exit(main())
