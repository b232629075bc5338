"""ROS 1 (``.bag``) and ROS 2 (bag folder) recordings, read with the pure-Python ``rosbags`` package.

Topics: ``sensor_msgs/Image`` for colour (rgb8, bgr8, rgba8, bgra8, mono8) and depth (16UC1 / mono16 in
millimetres, or 32FC1 in metres), ``geometry_msgs/PoseStamped`` for the body poses, and optionally
``sensor_msgs/CameraInfo`` for K. Each is picked automatically when the bag has exactly one candidate,
else by name. Everything is synchronised on the messages' header stamps, never on bag receive times:
colour and depth are associated one-to-one by nearest header stamp within ``max_dt``.

Intrinsics come from ``calibration`` (also giving T_body_camera, depth scale and clock offset) or else
from the CameraInfo topic (then T_body_camera = identity, i.e. the poses are camera poses). Depth is
stored in millimetres (depth_scale 1000) unless the calibration says otherwise.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ctem.errors import CtemError
from ctem.io.importers import register_reader
from ctem.io.importers.calibration import Calibration, read_calibration
from ctem.io.importers.rgbd import RgbdSource, check_increasing, normalise_quaternions
from ctem.io.importers.stamps import pair_colour_depth

IMAGE = "sensor_msgs/msg/Image"
POSE = "geometry_msgs/msg/PoseStamped"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
COLOR_ENCODINGS = {"rgb8": (3, [0, 1, 2]), "bgr8": (3, [2, 1, 0]), "rgba8": (4, [0, 1, 2]), "bgra8": (4, [2, 1, 0]),
                   "mono8": (1, [0, 0, 0])}
DEPTH_ENCODINGS = {"16uc1": np.dtype("<u2"), "mono16": np.dtype("<u2"), "32fc1": np.dtype("<f4")}


def _stamp(header: Any) -> float:
    return float(header.stamp.sec) + float(header.stamp.nanosec) * 1e-9


def decode_color(msg: Any, where: str) -> np.ndarray:
    """sensor_msgs/Image -> (H, W, 3) uint8 RGB."""
    enc = msg.encoding.lower()
    if enc not in COLOR_ENCODINGS:
        raise CtemError(f"{where}: unknown colour encoding {msg.encoding!r} (supported: {', '.join(COLOR_ENCODINGS)})")
    ch, order = COLOR_ENCODINGS[enc]
    H, W, step = int(msg.height), int(msg.width), int(msg.step)
    data = np.asarray(msg.data, np.uint8)
    if step < W * ch or data.size < step * H:
        raise CtemError(f"{where}: image data of {data.size} bytes is too short for {W}x{H} {msg.encoding} "
                        f"(step {step})")
    img = data[: step * H].reshape(H, step)[:, : W * ch].reshape(H, W, ch)
    return np.ascontiguousarray(img[:, :, order])


def decode_depth(msg: Any, depth_scale: float, where: str) -> np.ndarray:
    """sensor_msgs/Image depth -> (H, W) uint16 in 1/depth_scale metres (16UC1 taken as millimetres)."""
    enc = msg.encoding.lower()
    if enc not in DEPTH_ENCODINGS:
        raise CtemError(f"{where}: unknown depth encoding {msg.encoding!r} (supported: 16UC1, mono16, 32FC1)")
    dt = DEPTH_ENCODINGS[enc]
    if msg.is_bigendian:
        dt = dt.newbyteorder(">")
    H, W, step = int(msg.height), int(msg.width), int(msg.step)
    data = np.asarray(msg.data, np.uint8)
    if step < W * dt.itemsize or data.size < step * H:
        raise CtemError(f"{where}: image data of {data.size} bytes is too short for {W}x{H} {msg.encoding} "
                        f"(step {step})")
    rows = data[: step * H].reshape(H, step)[:, : W * dt.itemsize]
    d = np.ascontiguousarray(rows).view(dt).reshape(H, W)
    if dt.kind == "u":
        if depth_scale == 1000.0:
            return d.astype(np.uint16)
        m = d.astype(np.float64) * (depth_scale / 1000.0)
    else:
        m = d.astype(np.float64) * depth_scale
    ok = np.isfinite(m) & (m > 0) & (m <= 65535)
    return np.where(ok, np.round(np.where(ok, m, 0)), 0).astype(np.uint16)


def _pick(topics: dict[str, str], wanted: str | None, kind: str, option: str, where: Path) -> str | None:
    if wanted is not None:
        if wanted not in topics:
            raise CtemError(f"{where}: no {kind} topic {wanted!r} (has {', '.join(sorted(topics)) or 'none'})")
        return wanted
    if len(topics) > 1:
        raise CtemError(f"{where}: several {kind} topics ({', '.join(sorted(topics))}); choose one with {option}")
    return next(iter(topics), None)


def _open(path: Path):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    if not path.exists():
        raise CtemError(f"{path}: no such bag")
    store = get_typestore(Stores.ROS1_NOETIC if path.suffix == ".bag" else Stores.ROS2_HUMBLE)
    try:
        reader = AnyReader([path], default_typestore=store)
        reader.open()
    except Exception as e:  # noqa: BLE001 - rosbags raises several reader error types
        raise CtemError(f"{path}: not a readable ROS bag ({e})") from None
    return reader


@register_reader('rosbag')
def read_rosbag(
    src: Path | str,
    calibration: Path | str | None = None,
    color_topic: str | None = None,
    depth_topic: str | None = None,
    pose_topic: str | None = None,
    camera_info_topic: str | None = None,
    max_dt: float = 0.02,
    skip_unmatched: bool = False,
) -> RgbdSource:
    """Describe a ROS 1 or ROS 2 bag as an :class:`RgbdSource` (two passes: stamps first, images on demand)."""
    src = Path(src)
    reader = _open(src)
    try:
        image_topics = {c.topic: c.msgtype for c in reader.connections if c.msgtype == IMAGE}
        # classify image topics by the encoding of their first message
        colors, depths = {}, {}
        for topic in image_topics:
            conns = [c for c in reader.connections if c.topic == topic]
            for conn, _, raw in reader.messages(connections=conns):
                enc = reader.deserialize(raw, conn.msgtype).encoding.lower()
                if enc in COLOR_ENCODINGS:
                    colors[topic] = enc
                elif enc in DEPTH_ENCODINGS:
                    depths[topic] = enc
                elif topic in (color_topic, depth_topic):
                    raise CtemError(f"{src}: topic {topic}, message 0: unknown image encoding {enc!r} "
                                    f"(colour: {', '.join(COLOR_ENCODINGS)}; depth: 16UC1, mono16, 32FC1)")
                break
        if color_topic is not None and color_topic in depths:
            colors[color_topic] = depths.pop(color_topic)
        if depth_topic is not None and depth_topic in colors:
            depths[depth_topic] = colors.pop(depth_topic)
        ctopic = _pick(colors, color_topic, "colour image", "color_topic", src)
        dtopic = _pick(depths, depth_topic, "depth image", "depth_topic", src)
        ptopic = _pick({c.topic: c.msgtype for c in reader.connections if c.msgtype == POSE}, pose_topic,
                       "PoseStamped", "pose_topic", src)
        itopic = _pick({c.topic: c.msgtype for c in reader.connections if c.msgtype == CAMERA_INFO},
                       camera_info_topic, "CameraInfo", "camera_info_topic", src)
        for topic, kind, opt in ((ctopic, "colour image", "color_topic"), (dtopic, "depth image", "depth_topic"),
                                 (ptopic, "geometry_msgs/PoseStamped", "pose_topic")):
            if topic is None:
                raise CtemError(f"{src}: no {kind} topic found (topics: "
                                f"{', '.join(sorted({c.topic for c in reader.connections})) or 'none'}; {opt})")

        stamps: dict[str, list[float]] = {ctopic: [], dtopic: []}
        pose_st, pose_rows, info_msg = [], [], None
        wanted = [c for c in reader.connections if c.topic in (ctopic, dtopic, ptopic, itopic)]
        for conn, _, raw in reader.messages(connections=wanted):
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.topic == ptopic:
                p, q = msg.pose.position, msg.pose.orientation
                pose_st.append(_stamp(msg.header))
                pose_rows.append([p.x, p.y, p.z, q.x, q.y, q.z, q.w])
            elif conn.topic == itopic:
                info_msg = info_msg or msg
            else:
                stamps[conn.topic].append(_stamp(msg.header))
    finally:
        reader.close()

    if calibration is not None:
        calib = read_calibration(calibration)
    elif info_msg is not None:
        K = np.asarray(getattr(info_msg, "k", None) if hasattr(info_msg, "k") else info_msg.K, np.float64).reshape(3, 3)
        if K[0, 0] <= 0:
            raise CtemError(f"{src}: CameraInfo on {itopic} has no intrinsics (K all zero); give a calibration file "
                            "(calibration)")
        calib = Calibration(K=K, depth_scale=1000.0, width=int(info_msg.width) or None,
                            height=int(info_msg.height) or None, where=f"{src}: {itopic}")
    else:
        raise CtemError(f"{src}: no sensor_msgs/CameraInfo topic; give a calibration file (calibration) for the "
                        "intrinsics")

    c_st = np.asarray(stamps[ctopic])
    d_st = np.asarray(stamps[dtopic])
    if len(c_st) == 0 or len(d_st) == 0:
        raise CtemError(f"{src}: no messages on {ctopic if len(c_st) == 0 else dtopic}")
    keep, match, names, dropped = pair_colour_depth(
        c_st, d_st, max_dt, skip_unmatched, lambda i: f"{ctopic}@{c_st[i]:.9f}", lambda j: f"{dtopic}@{d_st[j]:.9f}",
        lambda i, n: (f"{src}: topic {ctopic}, message {i} (header stamp {c_st[i]:.9f}) has no depth image "
                      f"on {dtopic} within {max_dt} s ({n} such messages)"))
    frame_stamps = c_st[keep]
    check_increasing(frame_stamps, [n for n, _ in names], f"{src}: {ctopic} header stamps")
    if not pose_rows:
        raise CtemError(f"{src}: no messages on {ptopic}")
    pst = np.asarray(pose_st)
    order = np.argsort(pst, kind="stable")
    poses = normalise_quaternions(np.asarray(pose_rows)[order],
                                  lambda i: f"{src}: topic {ptopic}, message {int(order[i])}")
    pst = pst[order]
    # message ordinals per topic of every frame: colour ordinal keep[k], depth ordinal match[keep[k]]
    color_ord = keep.copy()
    depth_ord = match[keep]
    depth_scale = calib.depth_scale

    def read(indices: Sequence[int]) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
        indices = list(indices)
        want_c = {int(color_ord[i]): i for i in indices}
        want_d = {int(depth_ord[i]): i for i in indices}
        got_c: dict[int, np.ndarray] = {}
        got_d: dict[int, np.ndarray] = {}
        pos = 0
        counters = {ctopic: 0, dtopic: 0}
        rd = _open(src)
        try:
            conns = [c for c in rd.connections if c.topic in (ctopic, dtopic)]
            for conn, _, raw in rd.messages(connections=conns):
                n = counters[conn.topic]
                counters[conn.topic] += 1
                table = want_c if conn.topic == ctopic else want_d
                if n not in table:
                    continue
                i = table[n]
                msg = rd.deserialize(raw, conn.msgtype)
                where = f"{src}: topic {conn.topic}, message {n}"
                if conn.topic == ctopic:
                    got_c[i] = decode_color(msg, where)
                else:
                    got_d[i] = decode_depth(msg, depth_scale, where)
                while pos < len(indices) and indices[pos] in got_c and indices[pos] in got_d:
                    j = indices[pos]
                    color, depth = got_c.pop(j), got_d.pop(j)
                    if color.shape[:2] != depth.shape:
                        raise CtemError(f"{src}: depth {names[j][1]} is {depth.shape[1]}x{depth.shape[0]} (WxH) but "
                                        f"colour {names[j][0]} is {color.shape[1]}x{color.shape[0]}")
                    yield j, color, depth
                    pos += 1
        finally:
            rd.close()
        if pos < len(indices):
            raise CtemError(f"{src}: frame {names[indices[pos]][0]} could not be read back from the bag")

    options = {"color_topic": ctopic, "depth_topic": dtopic, "pose_topic": ptopic, "max_dt": max_dt,
               "skip_unmatched": skip_unmatched}
    if itopic and calibration is None:
        options["camera_info_topic"] = itopic
    return RgbdSource("rosbag", src, calib, frame_stamps, names, read, pst, poses, options, dropped)
