#!/usr/bin/env python3
"""The booth's DepthAI sidecar: colour and depth aligned to colour from an OAK camera (official SDK, depthai 3.x),
or from files in --simulate mode, sent to the kiosk daemon on an inherited Unix socket (--fd N) in the framing of
appliance/src/camera/framing.rs (version 1: a 72-byte header with sizes and CRC-32s, then the payloads).

The daemon starts this process, reads it, and kills and restarts it when it exits, hangs or sends garbage. The daemon
also sends controls on the same socket ("hold-exposure" for the capture, "auto-exposure" after it); each is echoed
back once applied.
--exit-after / --hang-after / --garbage-after N make the simulation fail on purpose after N frames (tests).
"""

import argparse
import json
import os
import select
import socket
import struct
import sys
import time
import zlib

MAGIC = b"LLDA"
VERSION = 1
KIND_HELLO, KIND_FRAME, KIND_ERROR, KIND_CONTROL = 1, 2, 3, 4
FLAG_DEPTH, FLAG_EMPTY_BOOTH = 1, 2
# Everything before the header's own checksum (see framing.rs for the table).
HEAD = struct.Struct("<4sHHIQQIIII4fII")
assert HEAD.size == 68


def message(kind, flags, seq, ts_us, width, height, a, b, intrinsics):
    head = HEAD.pack(MAGIC, VERSION, kind, flags, seq, ts_us, width, height, len(a), len(b),
                     *intrinsics, zlib.crc32(a), zlib.crc32(b))
    return head + struct.pack("<I", zlib.crc32(head))


class Link:
    def __init__(self, sock):
        self.sock = sock

    def text(self, kind, text):
        data = text.encode("utf-8")
        self.sock.sendall(message(kind, 0, 0, 0, 0, 0, data, b"", (0.0, 0.0, 0.0, 0.0)))
        self.sock.sendall(data)

    def _read_exact(self, n):
        data = b""
        while len(data) < n:
            chunk = self.sock.recv(n - len(data))
            if not chunk:
                raise ConnectionResetError("the daemon closed the socket")
            data += chunk
        return data

    def controls(self):
        """The control messages waiting on the socket (never blocks when none is there)."""
        found = []
        while select.select([self.sock], [], [], 0)[0]:
            head = self._read_exact(HEAD.size + 4)
            fields = HEAD.unpack(head[:HEAD.size])
            if fields[0] != MAGIC or struct.unpack("<I", head[HEAD.size:])[0] != zlib.crc32(head[:HEAD.size]):
                raise SystemExit("the daemon sent a malformed control message")
            if fields[1] != VERSION or fields[2] != KIND_CONTROL or fields[8] > 1024 or fields[9] != 0:
                raise SystemExit(f"unexpected message from the daemon: version {fields[1]} kind {fields[2]}")
            text = self._read_exact(fields[8])
            if zlib.crc32(text) != fields[14]:
                raise SystemExit("control message checksum mismatch")
            found.append(text.decode("utf-8"))
        return found

    def frame(self, seq, ts_us, width, height, rgb, depth, intrinsics, empty_booth=False):
        flags = (FLAG_DEPTH if depth else 0) | (FLAG_EMPTY_BOOTH if empty_booth else 0)
        self.sock.sendall(message(KIND_FRAME, flags, seq, ts_us, width, height, rgb, depth or b"", intrinsics))
        self.sock.sendall(rgb)
        if depth:
            self.sock.sendall(depth)


def simulate(link, args):
    """Sends the frames of a folder written by camera::depthai::write_simulation."""
    with open(os.path.join(args.simulate, "meta.json")) as f:
        meta = json.load(f)
    width, height = meta["width"], meta["height"]
    intrinsics = (meta["fx"], meta["fy"], meta["cx"], meta["cy"])
    frames = []
    for entry in meta["frames"]:
        base = os.path.join(args.simulate, entry["name"])
        with open(base + ".rgb", "rb") as f:
            rgb = f.read()
        with open(base + ".depth", "rb") as f:
            depth = f.read()
        if len(rgb) != width * height * 3 or len(depth) != width * height * 2:
            raise SystemExit(f"{base}: sizes do not match {width}x{height}")
        frames.append((rgb, depth, bool(entry.get("empty_booth"))))
    link.text(KIND_HELLO, f"simulated OAK {width}x{height} from {args.simulate}")
    plates = [f for f in frames if f[2]]
    live = [f for f in frames if not f[2]] or frames
    start = time.monotonic()
    period = 1.0 / args.fps if args.fps > 0 else 0.0
    seq = 0
    sent = 0
    while True:
        rgb, depth, empty = plates[seq] if seq < len(plates) else live[(seq - len(plates)) % len(live)]
        if args.exit_after is not None and sent >= args.exit_after:
            os._exit(3)
        if args.hang_after is not None and sent >= args.hang_after:
            while True:
                time.sleep(3600)
        if args.garbage_after is not None and sent >= args.garbage_after:
            link.sock.sendall(b"\x00GARBAGE\xff" * 4096)
            while True:
                time.sleep(3600)
        for control in link.controls():
            link.text(KIND_CONTROL, control)  # nothing to hold in recorded frames: confirmed as applied
        ts_us = int((time.monotonic() - start) * 1e6)
        link.frame(seq, ts_us, width, height, rgb, depth, intrinsics, empty_booth=empty)
        seq += 1
        sent += 1
        if period:
            time.sleep(max(0.0, start + seq * period - time.monotonic()))


def device(link, args):
    """The OAK itself: colour at the requested size, stereo depth aligned to it, synchronised on the device."""
    import depthai as dai  # only here: the simulation needs no SDK
    from datetime import timedelta

    if not dai.Device.getAllAvailableDevices():
        link.text(KIND_ERROR, "no OAK camera found (DepthAI sees no device: check the USB cable and the udev rule)")
        return 2
    width, height = args.width, args.height
    with dai.Pipeline() as pipeline:
        colour = pipeline.create(dai.node.Camera).build(dai.CameraBoardSocket.CAM_A)
        rgb_out = colour.requestOutput((width, height), dai.ImgFrame.Type.RGB888i, fps=args.fps or 30)
        stereo = pipeline.create(dai.node.StereoDepth).build(autoCreateCameras=True)
        stereo.setDepthAlign(dai.CameraBoardSocket.CAM_A)
        stereo.setOutputSize(width, height)
        stereo.setLeftRightCheck(True)
        sync = pipeline.create(dai.node.Sync)
        sync.setSyncThreshold(timedelta(milliseconds=20))
        rgb_out.link(sync.inputs["rgb"])
        stereo.depth.link(sync.inputs["depth"])
        queue = sync.out.createOutputQueue(maxSize=2, blocking=False)
        control_queue = colour.inputControl.createInputQueue()
        dev = pipeline.getDefaultDevice()
        m = dev.readCalibration().getCameraIntrinsics(dai.CameraBoardSocket.CAM_A, width, height)
        intrinsics = (m[0][0], m[1][1], m[0][2], m[1][2])
        link.text(KIND_HELLO, f"OAK {dev.getDeviceId()} {width}x{height}, depth aligned to CAM_A")
        pipeline.start()
        seq = 0
        while pipeline.isRunning():
            for control in link.controls():
                held = control == "hold-exposure"
                ctrl = dai.CameraControl()
                ctrl.setAutoExposureLock(held)
                ctrl.setAutoWhiteBalanceLock(held)
                control_queue.send(ctrl)
                link.text(KIND_CONTROL, control)
            group = queue.get()
            rgb, depth = group["rgb"], group["depth"]
            colour_bytes = rgb.getFrame().tobytes()
            depth_bytes = depth.getFrame().astype("<u2").tobytes()
            ts_us = int(rgb.getTimestamp().total_seconds() * 1e6)
            link.frame(seq, ts_us, rgb.getWidth(), rgb.getHeight(), colour_bytes, depth_bytes, intrinsics)
            seq += 1
    return 1


def main():
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--fd", type=int, required=True, help="the inherited Unix socket")
    p.add_argument("--simulate", metavar="DIR", help="send the frames in DIR instead of a device's")
    p.add_argument("--width", type=int, default=1920)
    p.add_argument("--height", type=int, default=1080)
    p.add_argument("--fps", type=float, default=0.0, help="frames per second (0: as fast as the daemon reads)")
    p.add_argument("--exit-after", type=int)
    p.add_argument("--hang-after", type=int)
    p.add_argument("--garbage-after", type=int)
    args = p.parse_args()
    link = Link(socket.socket(fileno=args.fd))
    try:
        return simulate(link, args) if args.simulate else device(link, args)
    except (BrokenPipeError, ConnectionResetError):
        return 0  # the daemon went away or restarts us
    except Exception as e:  # reported to the daemon, which logs it and restarts us
        try:
            link.text(KIND_ERROR, f"{type(e).__name__}: {e}")
        except OSError:
            pass
        return 1


if __name__ == "__main__":
    sys.exit(main())
