"""Decode sensor_msgs/msg/Image payloads fovea published for ROS 2 with an independent CDR
implementation, PyPI `rosbags` (its ROS 2 Jazzy type store), and print, as JSON, each
message's fields, whether rosbags' own serialiser gives back the same bytes, and rosbags'
RIHS01 hash of the type (REP-2011), so the Rust test can compare all of it with what it sent.

usage: ros_image_decode.py PAYLOAD.cdr...
"""

import json
import sys

from rosbags.typesys import Stores, get_typestore

TYPE = "sensor_msgs/msg/Image"


def main() -> None:
    store = get_typestore(Stores.ROS2_JAZZY)
    out = {"rihs01": store.hash_rihs01(TYPE), "messages": []}
    for path in sys.argv[1:]:
        with open(path, "rb") as f:
            raw = f.read()
        msg = store.deserialize_cdr(raw, TYPE)
        data = bytes(msg.data)
        out["messages"].append(
            {
                "sec": msg.header.stamp.sec,
                "nanosec": msg.header.stamp.nanosec,
                "frame_id": msg.header.frame_id,
                "height": msg.height,
                "width": msg.width,
                "encoding": msg.encoding,
                "is_bigendian": msg.is_bigendian,
                "step": msg.step,
                "data_len": len(data),
                "data_hex": data.hex(),
                "reserialized_equal": bytes(store.serialize_cdr(msg, TYPE)) == raw,
            }
        )
    print(json.dumps(out))


if __name__ == "__main__":
    main()
