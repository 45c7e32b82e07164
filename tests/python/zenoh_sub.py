"""A Zenoh subscriber for fovea's views that uses nothing of fovea: the header is decoded
from the layout in the README ("Publishing over Zenoh"), with `struct` alone.

    zenoh_sub.py ENDPOINT CAMERA OUT_DIR [SECONDS]

Asks fovea/CAMERA/info for the view set, subscribes to fovea/CAMERA/view/*, and waits
(at most SECONDS, default 30) for a frame whose every view arrived. Writes, in OUT_DIR,
info.json (the info reply), VIEW.raw (that frame's pixels of each view, rows packed)
and result.json (the frame's sequence, each view's decoded header, and the scheduler
slices its Zenoh threads run with after `shorten_zenoh_slices`). Exit 0 on
success; 1 with the reason on stderr otherwise.
"""

import json
import os
import struct
import sys
import time

import zenoh

# The README's table: magic, version, header length, sequence, timestamp, clock, 3 zero
# bytes, fourcc, arrival, published, sent, width, height, stride, flags, view hash,
# calibration hash, pixel bytes. Little-endian, 96 bytes.
HEADER = struct.Struct("<4sHHQQB3x4sQQQIIIIQQQ")
assert HEADER.size == 96
CHANNELS = {b"GREY": 1, b"RGB3": 3}


def decode(buf):
    (magic, version, header_len, sequence, timestamp_ns, clock, fourcc, arrival, published,
     sent, width, height, stride, flags, view_hash, calib_hash, data_len) = HEADER.unpack_from(buf)
    if magic != b"FOVV":
        raise ValueError(f"magic {magic!r}")
    if version != 1:
        raise ValueError(f"version {version}")
    if header_len < 96 or len(buf) != header_len + data_len or data_len != stride * height:
        raise ValueError(f"sizes: {len(buf)} bytes, header {header_len}, data {data_len}")
    if fourcc not in CHANNELS or stride < width * CHANNELS[fourcc]:
        raise ValueError(f"format {fourcc!r} stride {stride} width {width}")
    row = width * CHANNELS[fourcc]
    pixels = b"".join(
        buf[header_len + y * stride: header_len + y * stride + row] for y in range(height)
    )
    return {
        "sequence": sequence, "timestamp_ns": timestamp_ns, "clock": clock,
        "format": fourcc.decode(), "arrival_unix_ns": arrival, "published_unix_ns": published,
        "sent_unix_ns": sent, "received_unix_ns": time.time_ns(), "width": width,
        "height": height, "stride": stride, "flags": flags,
        "view_hash": f"{view_hash:016x}", "calibration_hash": f"{calib_hash:016x}",
    }, pixels


# fovea's advice for a subscriber on the daemon's host (the README, "A client on the
# daemon's host"): Zenoh's threads on a short scheduler slice. Linux >= 6.12 keeps it
# (older kernels accept and ignore it); no privilege needed.
def shorten_zenoh_slices(us=100):
    import ctypes, platform
    libc = ctypes.CDLL(None, use_errno=True)
    getattr_nr, setattr_nr = {"x86_64": (315, 314), "aarch64": (275, 274)}[platform.machine()]
    attr = struct.Struct("IIQiIQQQ")  # struct sched_attr, SCHED_ATTR_SIZE_VER0
    done = {}
    for tid in map(int, os.listdir("/proc/self/task")):
        with open(f"/proc/self/task/{tid}/comm") as f:
            name = f.read().strip()
        if not name.startswith(("net-", "rx-", "tx-", "acc-", "app-")):
            continue
        buf = ctypes.create_string_buffer(attr.size)
        if libc.syscall(getattr_nr, tid, buf, attr.size, 0) != 0:
            continue
        _, policy, _, nice, prio, _, _, _ = attr.unpack(buf.raw)
        if policy in (0, 3):  # SCHED_OTHER, SCHED_BATCH: keep it and the nice value
            new = ctypes.create_string_buffer(
                attr.pack(attr.size, policy, 0, nice, prio, us * 1000, 0, 0))
            if libc.syscall(setattr_nr, tid, new, 0) == 0:
                libc.syscall(getattr_nr, tid, buf, attr.size, 0)
                done[name] = attr.unpack(buf.raw)[5] // 1000  # the slice now, µs
    return done


def main():
    endpoint, camera, out = sys.argv[1], sys.argv[2], sys.argv[3]
    seconds = float(sys.argv[4]) if len(sys.argv) > 4 else 30.0
    deadline = time.monotonic() + seconds
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("listen/endpoints", "[]")
    conf.insert_json5("scouting/multicast/enabled", "false")
    with zenoh.open(conf) as session:
        slices = shorten_zenoh_slices()
        info = None
        while info is None and time.monotonic() < deadline:
            for reply in session.get(f"fovea/{camera}/info", timeout=2.0):
                if reply.ok is not None:
                    info = json.loads(reply.ok.payload.to_bytes())
            if info is None:
                time.sleep(0.1)
        if info is None:
            sys.exit(f"no reply from fovea/{camera}/info within {seconds} s")
        with open(os.path.join(out, "info.json"), "w") as f:
            json.dump(info, f)
        names = [v["name"] for v in info["views"]]
        frames = {}  # sequence -> {view: (header, pixels)}
        sub = session.declare_subscriber(f"fovea/{camera}/view/*")
        while time.monotonic() < deadline:
            sample = sub.try_recv()
            if sample is None:
                time.sleep(0.002)
                continue
            view = str(sample.key_expr).rsplit("/", 1)[-1]
            header, pixels = decode(sample.payload.to_bytes())
            got = frames.setdefault(header["sequence"], {})
            got[view] = (header, pixels)
            if all(n in got for n in names):
                for n in names:
                    with open(os.path.join(out, f"{n}.raw"), "wb") as f:
                        f.write(got[n][1])
                result = {"sequence": header["sequence"],
                          "views": {n: got[n][0] for n in names},
                          "slices": slices}
                with open(os.path.join(out, "result.json"), "w") as f:
                    json.dump(result, f)
                return
        sys.exit(f"no frame with every view of {names} within {seconds} s "
                 f"(got {sum(len(v) for v in frames.values())} samples)")


if __name__ == "__main__":
    main()
