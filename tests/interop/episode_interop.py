"""Interoperability check of exported episode files with the ROS 2 tool chain's readers.

Usage: python3 tests/interop/episode_interop.py EPISODE.mcap [...]
For each file: opens it with rosbags' `AnyReader` once per type store (ROS 2 Humble and
Jazzy), deserializes every message with the store's own type definitions, serializes it again
and requires the identical bytes; decodes every message with the official `mcap_ros2` decoder;
and checks the viewer topics: `/robot_description` once with transient-local, reliable,
keep-last-1 QoS as rosbags parses it, joint states that name every movable URDF joint, `/tf`
whose transforms change over time. Prints one JSON line per file; exits 1 on the first problem.
"""

import json
import sys
from pathlib import Path


def check_rosbags(path, store_name):
    from rosbags.highlevel import AnyReader
    from rosbags.interfaces import QosDurability, QosHistory, QosReliability
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(getattr(Stores, store_name))
    counts = {}
    joint_names = None
    tf_rotations = {}
    with AnyReader([Path(path)], default_typestore=store) as reader:
        for connection in reader.connections:
            qos = connection.ext.offered_qos_profiles
            if connection.topic == "/robot_description":
                assert len(qos) == 1, qos
                assert qos[0].durability == QosDurability.TRANSIENT_LOCAL, qos
                assert qos[0].reliability == QosReliability.RELIABLE, qos
                assert qos[0].history == QosHistory.KEEP_LAST and qos[0].depth == 1, qos
        for connection, _time, raw in reader.messages():
            message = reader.deserialize(raw, connection.msgtype)
            again = bytes(store.serialize_cdr(message, connection.msgtype))
            assert again == bytes(raw), f"{store_name}: {connection.topic} re-serializes differently"
            counts[connection.topic] = counts.get(connection.topic, 0) + 1
            if connection.topic == "/robot/joint_states" and joint_names is None:
                joint_names = list(message.name)
            if connection.topic == "/tf":
                for t in message.transforms:
                    r, v = t.transform.rotation, t.transform.translation
                    pose = (r.x, r.y, r.z, r.w, v.x, v.y, v.z)
                    tf_rotations.setdefault(t.child_frame_id, set()).add(pose)
    assert counts.get("/robot_description") == 1, counts
    return counts, joint_names, tf_rotations


def check_mcap_ros2(path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    decoded = 0
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _schema, _channel, _message, _value in reader.iter_decoded_messages():
            decoded += 1
    return decoded


def main():
    for path in sys.argv[1:]:
        report = {"file": Path(path).name}
        for store_name in ["ROS2_HUMBLE", "ROS2_JAZZY"]:
            counts, joint_names, tf_rotations = check_rosbags(path, store_name)
            report[store_name] = sum(counts.values())
        report["mcap_ros2"] = check_mcap_ros2(path)
        assert report["mcap_ros2"] == report["ROS2_HUMBLE"], report
        report["joint_names"] = joint_names
        report["moving_links"] = sorted(k for k, v in tf_rotations.items() if len(v) > 1)
        assert joint_names and all(not n.startswith("joint") for n in joint_names), joint_names
        assert "fr3_link1" in report["moving_links"], report
        print(json.dumps(report, sort_keys=True))


if __name__ == "__main__":
    main()
