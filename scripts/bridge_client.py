#!/usr/bin/env python3
"""Example client of the sesc tracker bridge (docs/bridge.md, wire format version 1).

Sends skeleton frames to the daemon as JSON lines, over the bridge's Unix socket or its
loopback UDP socket. Python 3 standard library only.

  # a demo subject swaying 2 cm at 0.5 Hz, NiTE-style (mm, NiTE2 names), 30 frames/s:
  bridge_client.py --connect unix:/run/sescd/tracker.sock --demo --mapping nite2

  # replay a file of JSON lines: skeleton messages, or bare {"joint": [x, y, z]} objects, over
  # UDP, each datagram tagged with the daemon's [bridge] secret_file (HMAC-SHA256)
  bridge_client.py --connect udp:127.0.0.1:7789 --secret-file /etc/sescd/bridge.key \
      --file frames.jsonl --rate 30

Put your tracker's output in place of the demo: one {"type":"skeleton",...} line per frame.
"""

import argparse
import hashlib
import hmac
import json
import math
import socket
import sys
import time

# A subject 1.70 m tall standing 2.5 m in front of a camera 1.0 m above the floor, in our
# camera frame (+x the subject's right, +y up, +z into the scene), metres.
STAND = {
    "head": [0.00, 0.62, 2.50],
    "neck": [0.00, 0.42, 2.50],
    "torso": [0.00, 0.15, 2.50],
    "left_shoulder": [-0.19, 0.40, 2.50],
    "left_elbow": [-0.22, 0.12, 2.50],
    "left_wrist": [-0.23, -0.12, 2.48],
    "left_hand": [-0.23, -0.18, 2.48],
    "right_shoulder": [0.19, 0.40, 2.50],
    "right_elbow": [0.22, 0.12, 2.50],
    "right_wrist": [0.23, -0.12, 2.48],
    "right_hand": [0.23, -0.18, 2.48],
    "left_hip": [-0.10, -0.08, 2.50],
    "left_knee": [-0.10, -0.52, 2.48],
    "left_ankle": [-0.10, -0.92, 2.52],
    "left_foot": [-0.10, -0.97, 2.45],
    "right_hip": [0.10, -0.08, 2.50],
    "right_knee": [0.10, -0.52, 2.48],
    "right_ankle": [0.10, -0.92, 2.52],
    "right_foot": [0.10, -0.97, 2.45],
}

# Our names → each tracker's names (docs/bridge.md has the full tables).
NAMES = {
    "canonical": {j: j for j in STAND},
    "nite2": {
        j: j.upper()
        for j in STAND
        if j not in ("left_wrist", "right_wrist", "left_ankle", "right_ankle")
    },
    "kinect_v2": {
        "head": "Head", "neck": "SpineShoulder", "torso": "SpineMid",
        "left_shoulder": "ShoulderLeft", "left_elbow": "ElbowLeft", "left_wrist": "WristLeft",
        "left_hand": "HandLeft", "right_shoulder": "ShoulderRight", "right_elbow": "ElbowRight",
        "right_wrist": "WristRight", "right_hand": "HandRight", "left_hip": "HipLeft",
        "left_knee": "KneeLeft", "left_ankle": "AnkleLeft", "left_foot": "FootLeft",
        "right_hip": "HipRight", "right_knee": "KneeRight", "right_ankle": "AnkleRight",
        "right_foot": "FootRight",
    },
    "azure_kinect": {
        "head": "HEAD", "neck": "NECK",
        "left_shoulder": "SHOULDER_LEFT", "left_elbow": "ELBOW_LEFT", "left_wrist": "WRIST_LEFT",
        "left_hand": "HAND_LEFT", "right_shoulder": "SHOULDER_RIGHT",
        "right_elbow": "ELBOW_RIGHT", "right_wrist": "WRIST_RIGHT", "right_hand": "HAND_RIGHT",
        "left_hip": "HIP_LEFT", "left_knee": "KNEE_LEFT", "left_ankle": "ANKLE_LEFT",
        "left_foot": "FOOT_LEFT", "right_hip": "HIP_RIGHT", "right_knee": "KNEE_RIGHT",
        "right_ankle": "ANKLE_RIGHT", "right_foot": "FOOT_RIGHT",
    },
    "mediapipe": {
        "left_shoulder": "11", "right_shoulder": "12", "left_elbow": "13", "right_elbow": "14",
        "left_wrist": "15", "right_wrist": "16", "left_hip": "23", "right_hip": "24",
        "left_knee": "25", "right_knee": "26", "left_ankle": "27", "right_ankle": "28",
    },
}

SCALE = {"m": 1.0, "cm": 100.0, "mm": 1000.0}
NATIVE_UNITS = {"nite2": "mm", "azure_kinect": "mm"}
NATIVE_AXES = {"azure_kinect": "x_right_y_down", "mediapipe": "x_right_y_down"}


def from_camera(p, axes):
    """Our camera frame → the tracker's axes (the inverse of the bridge's transform)."""
    x, y, z = p
    if axes == "x_right_y_down":
        return [-x, -y, z]
    if axes == "x_right_y_up":
        return [-x, y, z]
    return [x, y, z]


def demo_frames(args):
    """A subject swaying 2 cm left-right at 0.5 Hz, in the chosen tracker's convention."""
    units = NATIVE_UNITS.get(args.mapping, "m") if args.units == "native" else args.units
    axes = NATIVE_AXES.get(args.mapping, "camera") if args.axes == "native" else args.axes
    names = NAMES[args.mapping]
    i = 0
    while args.count is None or i < args.count:
        t = i / args.rate
        sway = 0.02 * math.sin(2 * math.pi * 0.5 * t)
        joints = {}
        for ours, p in STAND.items():
            if ours not in names:
                continue
            # the sway grows with height above the ankles (an inverted pendulum)
            lean = sway * max(0.0, p[1] + 0.92) / 1.54
            q = from_camera([p[0] + lean, p[1], p[2]], axes)
            joints[names[ours]] = [round(c * SCALE[units], 6) for c in q]
        yield {"type": "skeleton", "t": round(t, 6), "joints": joints}
        i += 1


def file_frames(args):
    with open(args.file, encoding="utf-8") as f:
        for n, line in enumerate(f, 1):
            line = line.strip()
            if not line:
                continue
            try:
                msg = json.loads(line)
            except ValueError as e:
                sys.exit(f"{args.file}:{n}: not JSON: {e}")
            if isinstance(msg, dict) and "type" not in msg:
                msg = {"type": "skeleton", "joints": msg}
            yield msg


def read_secret(path):
    """The shared secret: the file's bytes, surrounding whitespace removed (as the daemon reads it)."""
    with open(path, "rb") as f:
        secret = f.read().strip()
    if len(secret) < 16:
        sys.exit(f"{path}: the secret is {len(secret)} bytes, the daemon needs at least 16")
    return secret


class Connection:
    def __init__(self, address, secret=None):
        self.secret = secret
        self.last_seq = 0
        if address.startswith("unix:"):
            self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            self.sock.connect(address[len("unix:"):])
            self.udp = None
        elif address.startswith("udp:"):
            host, _, port = address[len("udp:"):].rpartition(":")
            host = host.strip("[]")
            family = socket.AF_INET6 if ":" in host else socket.AF_INET
            self.sock = socket.socket(family, socket.SOCK_DGRAM)
            self.udp = (host, int(port))
        else:
            sys.exit(f"--connect {address!r}: expected unix:/path or udp:127.0.0.1:port")

    def send(self, msg):
        # allow_nan=False: a lost joint is null (or left out), never NaN
        line = (json.dumps(msg, separators=(",", ":"), allow_nan=False) + "\n").encode()
        if self.udp:
            self.sock.sendto(self.tagged(line), self.udp)
        else:
            self.sock.sendall(line)

    def tagged(self, payload):
        """`SESC1 <seq> <hex HMAC-SHA256 of "<seq>\\n" + payload>\\n` + payload (docs/bridge.md);
        seq is the Unix time in microseconds, kept growing."""
        if self.secret is None:
            return payload
        self.last_seq = max(time.time_ns() // 1000, self.last_seq + 1)
        seq = str(self.last_seq).encode()
        tag = hmac.new(self.secret, seq + b"\n" + payload, hashlib.sha256).hexdigest()
        return b"SESC1 " + seq + b" " + tag.encode() + b"\n" + payload

    def close(self):
        self.sock.close()


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--connect", default="unix:/run/sescd/tracker.sock",
                    help="unix:/path or udp:127.0.0.1:port (default %(default)s)")
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--demo", action="store_true", help="send a swaying demo subject")
    src.add_argument("--file", help="send the JSON lines of this file")
    ap.add_argument("--mapping", default="canonical", choices=sorted(NAMES))
    ap.add_argument("--units", default="native", choices=["native", "m", "cm", "mm"])
    ap.add_argument("--axes", default="native",
                    choices=["native", "camera", "x_right_y_down", "x_right_y_up"])
    ap.add_argument("--tracker", default="bridge_client.py", help="name in the hello")
    ap.add_argument("--rate", type=float, default=30.0, help="frames per second")
    ap.add_argument("--count", type=int, help="stop after this many frames")
    ap.add_argument("--no-hello", action="store_true", help="send no hello line")
    ap.add_argument("--secret-file",
                    help="UDP: tag each datagram with this shared secret (the daemon's "
                         "[bridge] secret_file)")
    args = ap.parse_args()
    if args.rate <= 0:
        sys.exit("--rate must be positive")

    secret = read_secret(args.secret_file) if args.secret_file else None
    conn = Connection(args.connect, secret)
    if not args.no_hello:
        conn.send({"type": "hello", "version": 1, "tracker": args.tracker,
                   "mapping": args.mapping, "units": args.units, "axes": args.axes})
    frames = demo_frames(args) if args.demo else file_frames(args)
    start = time.monotonic()
    sent = 0
    try:
        for msg in frames:
            if args.count is not None and sent >= args.count:
                break
            due = start + sent / args.rate
            delay = due - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            conn.send(msg)
            sent += 1
    except (BrokenPipeError, ConnectionResetError) as e:
        sys.exit(f"the daemon closed the connection after {sent} frames: {e}")
    except KeyboardInterrupt:
        pass
    finally:
        conn.close()
    print(f"sent {sent} frames to {args.connect}", file=sys.stderr)


if __name__ == "__main__":
    main()
