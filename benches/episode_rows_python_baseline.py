"""Baseline for benches/episode.rs, `read_and_build_rows`: the official Python tools doing the
work of gra-repro's `read_episode` + `build_real_dataset` on the same file — the `mcap` reader
with the ROS 2 decoder of `mcap-ros2-support` (every message of the topics the rows need, CDR
decoded), PIL decoding every camera frame, and numpy for the rest: the control clock from the
first to the last command at 10 Hz, nearest-sample resampling (frames, commands) and linear
interpolation (joints, EE position, gripper width), delta actions between consecutive EE poses
(translation, R_{t+1}·R_tᵀ as roll-pitch-yaw, the previous gripper command), the 1st/99th
percentile statistics (numpy's default quantile) and bounds normalization into chunks of L = 24
(the neutral action past the end), the EE path projected through the recorded pinhole camera
with Brown–Conrady distortion into K = 8 future waypoints, frames resized to 96×96 by area
averaging (PIL's BOX filter), and the rows stacked into numpy arrays.

It is a functional equivalent written for timing, not a second implementation the project
relies on: it skips the reader's validation (schemas, monotonic clocks, gaps, calibration).

Usage: python3 benches/episode_rows_python_baseline.py FILE [REPEATS]
Prints one JSON line: {"rows": N, "frames_decoded": M, "seconds": [t1, ...]} (time.perf_counter,
the file opened anew each pass).
"""

import io
import json
import sys
import time

import numpy as np
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from PIL import Image

CONTROL_HZ = 10.0
CHUNK = 24
HORIZON = 8
SIDE = 96


def stamp(header):
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


def wanted(topic):
    """The topics the rows are built from (the reader decodes no others either)."""
    return topic.endswith(("/image/compressed", "/camera_info")) or topic in (
        "/tf_static",
        "/robot/joint_states",
        "/robot/ee_pose",
        "/robot/gripper_width",
        "/robot/action",
    )


def read_streams(path):
    """Every message of the topics the rows need, decoded; frames still compressed."""
    streams = {"image": [], "joints": [], "pose": [], "gripper": [], "action": []}
    camera = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        topics = [c.topic for c in reader.get_summary().channels.values() if wanted(c.topic)]
        for _schema, channel, message, decoded in reader.iter_decoded_messages(topics=topics):
            topic, t = channel.topic, message.log_time
            if topic.endswith("/image/compressed"):
                streams["image"].append((t, decoded.data))
            elif topic.endswith("/camera_info"):
                camera.setdefault("info", decoded)
            elif topic == "/tf_static":
                camera.setdefault("tf", []).extend(decoded.transforms)
            elif topic == "/robot/joint_states":
                streams["joints"].append((t, list(decoded.position)))
            elif topic == "/robot/ee_pose":
                p, q = decoded.pose.position, decoded.pose.orientation
                streams["pose"].append((t, [p.x, p.y, p.z, q.x, q.y, q.z, q.w]))
            elif topic == "/robot/gripper_width":
                streams["gripper"].append((t, [decoded.data]))
            elif topic == "/robot/action":
                streams["action"].append((t, list(decoded.data)))
    return streams, camera


def clock(actions):
    t0, t_end = actions[0][0], actions[-1][0]
    period = 1e9 / CONTROL_HZ
    ticks = int(np.floor((t_end - t0) / period + 0.5)) + 1
    return t0 + np.round(np.arange(ticks) * period).astype(np.int64)


def nearest(times, grid):
    i = np.clip(np.searchsorted(times, grid), 1, len(times) - 1)
    left = times[i - 1]
    return np.where(grid - left <= times[i] - grid, i - 1, i)


def linear(times, values, grid):
    return np.stack([np.interp(grid, times, values[:, d]) for d in range(values.shape[1])], 1)


def quat_to_matrix(q):
    x, y, z, w = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def rpy(r):
    """R = Rz(yaw)·Ry(pitch)·Rx(roll) → (roll, pitch, yaw)."""
    pitch = -np.arcsin(np.clip(r[2, 0], -1.0, 1.0))
    return np.arctan2(r[2, 1], r[2, 2]), pitch, np.arctan2(r[1, 0], r[0, 0])


def project(points, info, base_t_camera):
    rotation, translation = base_t_camera
    camera_points = (points - translation) @ rotation  # Rᵀ·(p − t), row vectors
    x, y = camera_points[:, 0] / camera_points[:, 2], camera_points[:, 1] / camera_points[:, 2]
    k1, k2, p1, p2, k3 = (list(info.d) + [0.0] * 5)[:5]
    r2 = x * x + y * y
    radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    u, v = info.k[0] * xd + info.k[2], info.k[4] * yd + info.k[5]
    return np.stack([(u + 0.5) / info.width, (v + 0.5) / info.height], 1)


def build_rows(path):
    streams, camera = read_streams(path)
    grid = clock(streams["action"])
    arrays = {
        name: (np.array([t for t, _ in s], dtype=np.int64), s)
        for name, s in streams.items()
    }
    image_times, images = arrays["image"]
    frame_of_tick = nearest(image_times, grid)
    decoded = {
        i: np.asarray(Image.open(io.BytesIO(images[i][1])).convert("RGB"))
        for i in sorted(set(frame_of_tick.tolist()))
    }
    values = {name: np.array([v for _, v in s], dtype=np.float64) for name, (_, s) in arrays.items() if name != "image"}
    linear(arrays["joints"][0], values["joints"], grid)  # the episode's joint positions
    positions = linear(arrays["pose"][0], values["pose"][:, :3], grid)
    quats = values["pose"][nearest(arrays["pose"][0], grid), 3:]
    gripper = linear(arrays["gripper"][0], values["gripper"], grid)[:, 0]
    commands = values["action"][nearest(arrays["action"][0], grid)]

    rotations = [quat_to_matrix(q) for q in quats]
    actions = np.array(
        [
            [*(positions[t + 1] - positions[t]), *rpy(rotations[t + 1] @ rotations[t].T), commands[t, 6]]
            for t in range(len(grid) - 1)
        ]
    )
    q01, q99 = np.quantile(actions, 0.01, axis=0), np.quantile(actions, 0.99, axis=0)
    constant = actions.min(0) == actions.max(0)
    neutral = np.array([0, 0, 0, 0, 0, 0, actions[-1, 6]])
    padded = np.concatenate([actions, np.tile(neutral, (CHUNK, 1))])
    normalized = np.clip(2 * (padded - q01) / (q99 - q01 + 1e-8) - 1, -1, 1)
    normalized[:, constant] = 0

    tf = next(t for t in camera["tf"] if t.child_frame_id.endswith("_optical_frame"))
    r, tr = tf.transform.rotation, tf.transform.translation
    base_t_camera = (quat_to_matrix([r.x, r.y, r.z, r.w]), np.array([tr.x, tr.y, tr.z]))
    path_xy = project(positions, camera["info"], base_t_camera)
    last = len(path_xy) - 1
    future = np.minimum(np.arange(len(grid))[:, None] + np.arange(1, HORIZON + 1)[None, :], last)

    starts = range(len(actions))
    frames = np.stack(
        [
            np.asarray(Image.fromarray(decoded[frame_of_tick[t]]).resize((SIDE, SIDE), Image.BOX))
            for t in starts
        ]
    )
    rows = {
        "frames": frames,
        "actions": np.stack([normalized[t : t + CHUNK] for t in starts]).astype(np.float32),
        "waypoints": path_xy[future[: len(actions)]].astype(np.float32),
        "now": path_xy[: len(actions)].astype(np.float32),
        "proprio": np.concatenate([positions, gripper[:, None] / 0.08], 1)[: len(actions)].astype(np.float32),
    }
    return len(rows["frames"]), len(decoded)


def main():
    path = sys.argv[1]
    repeats = int(sys.argv[2]) if len(sys.argv) > 2 else 5
    seconds, rows, frames = [], 0, 0
    for _ in range(repeats):
        start = time.perf_counter()
        rows, frames = build_rows(path)
        seconds.append(time.perf_counter() - start)
    print(json.dumps({"rows": rows, "frames_decoded": frames, "seconds": seconds}))


if __name__ == "__main__":
    main()
