#!/usr/bin/env python3
"""Golden CDR vectors for slipmap-msgs, made by third-party encoders.

Run from anywhere (needs rosbags==0.11.9 and mcap-ros2-support==0.6.0):

    /work/venv-msgs/bin/python crates/msgs/tests/golden/make_vectors.py   (or any venv with both, e.g. .venv)

What it does:
1. Checks that every standard .msg text in the workspace msgs/ folder has the same fields (names,
   types, array sizes) and constants as the ROS 2 Jazzy definitions shipped with `rosbags`
   (Stores.ROS2_JAZZY), for every type that store knows.
2. Builds a handful of messages with fixed, exactly representable values and serialises each with
   `rosbags` (Jazzy store definitions where available, else the workspace .msg text) AND with
   `mcap_ros2` (dynamic encoder from the ros2msg schema text assembled from the workspace .msg
   files); the two must agree byte for byte.
3. Writes vectors.json next to this script: [{type, value, cdr_hex}], which the Rust test
   crates/msgs/tests/golden.rs checks both ways (encode(value) == bytes, decode(bytes) == value).
4. Writes type_hashes.json: the RIHS01 hash of every type, computed by `rosbags`
   (Typestore.hash_rihs01); golden.rs compares RosMessage::TYPE_HASH with it.
"""

import json
import pathlib
import sys

import numpy as np
from mcap_ros2._dynamic import serialize_dynamic
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.base import Nodetype

HERE = pathlib.Path(__file__).resolve().parent
MSGS = HERE.parents[3] / "msgs"

NUMPY = {
    "bool": np.bool_, "byte": np.uint8, "char": np.uint8, "int8": np.int8, "uint8": np.uint8,
    "int16": np.int16, "uint16": np.uint16, "int32": np.int32, "uint32": np.uint32,
    "int64": np.int64, "uint64": np.uint64, "float32": np.float32, "float64": np.float64,
}


def read_defs():
    """{'pkg/msg/Type': text} for every .msg and each half of every .srv."""
    defs = {}
    for path in sorted(MSGS.glob("*/msg/*.msg")):
        defs[f"{path.parts[-3]}/msg/{path.stem}"] = path.read_text()
    for path in sorted(MSGS.glob("*/srv/*.srv")):
        req, resp = path.read_text().split("---\n")
        pkg = path.parts[-3]
        if not [l for l in req.splitlines() if l.split("#")[0].strip()]:
            req = "uint8 structure_needs_at_least_one_member\n"
        defs[f"{pkg}/srv/{path.stem}_Request"] = req
        defs[f"{pkg}/srv/{path.stem}_Response"] = resp
    return defs


def own_store(defs):
    store = get_typestore(Stores.EMPTY)
    types = {}
    for name, text in defs.items():
        # rosbags names every parsed type pkg/msg/Type; service halves keep their srv name.
        (parsed,) = get_types_from_msg(text, name).values()
        types[name] = parsed
    store.register(types)
    return store


def check_definitions(defs, mine, jazzy):
    problems = []
    checked = 0
    for name in defs:
        if name not in jazzy.fielddefs:
            continue
        checked += 1
        ours = mine.fielddefs[name]
        theirs = jazzy.fielddefs[name]
        if ours != theirs:
            problems.append(f"{name}:\n  ours   {ours}\n  jazzy  {theirs}")
    if problems:
        sys.exit("definitions differ from ROS 2 Jazzy:\n" + "\n".join(problems))
    print(f"{checked} standard definitions match ROS 2 Jazzy (rosbags store)")


def schema_text(name, defs):
    """ros2msg schema text (same rule as the Rust generator; order does not matter to readers)."""
    mine = own_store(defs)
    out = defs[name]
    seen = set()

    def visit(tname):
        nonlocal out
        for _fname, (node, detail) in mine.fielddefs[tname][1]:
            dep = None
            if node == Nodetype.NAME:
                dep = detail
            elif node in (Nodetype.ARRAY, Nodetype.SEQUENCE) and detail[0][0] == Nodetype.NAME:
                dep = detail[0][1]
            if dep and dep not in seen:
                seen.add(dep)
                pkg, _, typ = dep.split("/")
                out = out.rstrip("\n") + "\n" + "=" * 80 + f"\nMSG: {pkg}/{typ}\n" + defs[dep]
                visit(dep)

    visit(name)
    return out


def build(store, tname, value):
    """Message object of store's type tname from a JSON-like dict."""
    cls = store.types[tname]
    kwargs = {}
    for fname, (node, detail) in store.fielddefs[tname][1]:
        v = value[fname]
        if node == Nodetype.BASE:
            kwargs[fname] = v
        elif node == Nodetype.NAME:
            kwargs[fname] = build(store, detail, v)
        else:
            (sub_node, sub_detail), _size = detail
            if sub_node == Nodetype.NAME:
                kwargs[fname] = [build(store, sub_detail, x) for x in v]
            elif sub_detail[0] == "string":
                kwargs[fname] = list(v)
            else:
                kwargs[fname] = np.array(v, dtype=NUMPY[sub_detail[0]])
    return cls(**kwargs)


def t(sec, nanosec):
    return {"sec": sec, "nanosec": nanosec}


def hdr(sec, nanosec, frame):
    return {"stamp": t(sec, nanosec), "frame_id": frame}


def quat(x, y, z, w):
    return {"x": x, "y": y, "z": z, "w": w}


def vec(x, y, z):
    return {"x": x, "y": y, "z": z}


def pose(px, py, pz, q):
    return {"position": vec(px, py, pz), "orientation": q}


def transform_stamped(frame, child, tx, q):
    return {"header": hdr(12, 5, frame), "child_frame_id": child,
            "transform": {"translation": vec(tx, -0.25, 1.5), "rotation": q}}


def curve(name, cid, n):
    return {"terrain": name, "class_id": cid, "slope_deg": [float(i) * 2.5 for i in range(n)],
            "slip_pct": [float(i) * 1.25 for i in range(n)]}


VECTORS = [
    ("sensor_msgs/msg/Image", {
        "header": hdr(1700000000, 123456789, "left_optical_frame"), "height": 2, "width": 3,
        "encoding": "rgb8", "is_bigendian": 0, "step": 9, "data": list(range(0, 18 * 13, 13))}),
    ("sensor_msgs/msg/CameraInfo", {
        "header": hdr(5, 500000000, "right_optical_frame"), "height": 480, "width": 640,
        "distortion_model": "plumb_bob", "d": [0.0, -0.125, 0.0625, 0.0, 0.5],
        "k": [400.0, 0.0, 320.5, 0.0, 400.0, 240.5, 0.0, 0.0, 1.0],
        "r": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        "p": [400.0, 0.0, 320.5, -120.0, 0.0, 400.0, 240.5, 0.0, 0.0, 0.0, 1.0, 0.0],
        "binning_x": 1, "binning_y": 2,
        "roi": {"x_offset": 3, "y_offset": 4, "height": 100, "width": 200, "do_rectify": True}}),
    ("sensor_msgs/msg/Imu", {
        "header": hdr(7, 1, "imu_link"), "orientation": quat(0.0, 0.125, 0.0, 0.9921875),
        "orientation_covariance": [0.01 * 0 + i / 8 for i in range(9)],
        "angular_velocity": vec(0.5, -0.25, 0.125),
        "angular_velocity_covariance": [-1.0] + [0.0] * 8,
        "linear_acceleration": vec(0.0, 0.5, 9.8125),
        "linear_acceleration_covariance": [float(i) for i in range(9)]}),
    ("nav_msgs/msg/Odometry", {
        "header": hdr(9, 250000000, "odom"), "child_frame_id": "base_link",
        "pose": {"pose": pose(1.5, -2.25, 0.0, quat(0.0, 0.0, 0.5, 0.875)),
                 "covariance": [float(i) / 4 for i in range(36)]},
        "twist": {"twist": {"linear": vec(0.75, 0.0, 0.0), "angular": vec(0.0, 0.0, -0.125)},
                  "covariance": [float(35 - i) for i in range(36)]}}),
    ("nav_msgs/msg/OccupancyGrid", {
        "header": hdr(11, 0, "odom"),
        "info": {"map_load_time": t(10, 999999999), "resolution": 0.4, "width": 3, "height": 2,
                 "origin": pose(-6.0, -4.0, 0.0, quat(0.0, 0.0, 0.0, 1.0))},
        "data": [-1, 0, 50, 100, 7, -1]}),
    ("tf2_msgs/msg/TFMessage", {"transforms": [
        transform_stamped("base_link", "left_optical_frame", 0.25, quat(-0.5, 0.5, -0.5, 0.5)),
        transform_stamped("base_link", "right_optical_frame", 0.5, quat(-0.5, 0.5, -0.5, 0.5))]}),
    ("stereo_msgs/msg/DisparityImage", {
        "header": hdr(3, 4, "left_optical_frame"),
        "image": {"header": hdr(3, 4, "left_optical_frame"), "height": 1, "width": 2,
                  "encoding": "32FC1", "is_bigendian": 0, "step": 8, "data": [0, 0, 128, 63, 0, 0, 0, 64]},
        "f": 400.0, "t": 0.25,
        "valid_window": {"x_offset": 1, "y_offset": 2, "height": 3, "width": 4, "do_rectify": False},
        "min_disparity": 0.0, "max_disparity": 64.0, "delta_d": 0.0625}),
    ("diagnostic_msgs/msg/DiagnosticArray", {"header": hdr(2, 3, ""), "status": [
        {"level": 1, "name": "slipmap: training", "message": "warm", "hardware_id": "",
         "values": [{"key": "samples", "value": "42"}, {"key": "drops", "value": "x"}]}]}),
    ("grid_map_msgs/msg/GridMap", {
        "header": hdr(20, 1, "odom"),
        "info": {"resolution": 0.4, "length_x": 1.2, "length_y": 0.8,
                 "pose": pose(0.5, 0.25, 0.0, quat(0.0, 0.0, 0.0, 1.0))},
        "layers": ["slip_mean_pct", "slip_std_pct"], "basic_layers": ["slip_mean_pct"],
        "data": [{"layout": {"dim": [{"label": "column_index", "size": 3, "stride": 6},
                                     {"label": "row_index", "size": 2, "stride": 2}],
                             "data_offset": 0},
                  "data": [1.5, -1.0, 0.25, 100.0, 3.0, 4.0]},
                 {"layout": {"dim": [], "data_offset": 1}, "data": []}],
        "outer_start_index": 1, "inner_start_index": 2}),
    ("nav2_msgs/msg/CostmapFilterInfo", {
        "header": hdr(1, 2, "map"), "type": 1, "filter_mask_topic": "/slipmap/speed_mask",
        "base": 100.0, "multiplier": -1.0}),
    ("rosgraph_msgs/msg/Clock", {"clock": t(1700000000, 5)}),
    ("std_srvs/srv/Trigger_Request", {"structure_needs_at_least_one_member": 0}),
    ("std_srvs/srv/SetBool_Response", {"success": True, "message": "paused"}),
    ("slipmap_msgs/msg/SlipSample", {
        "header": hdr(30, 500, "odom"), "sample_id": 17, "cell_ix": -3, "cell_iy": 12,
        "cell_x_m": -1.0, "cell_y_m": 5.0, "cell_m": 0.4, "feature_kind": "rg",
        "features": [0.375, 0.3125], "slope_deg": 12.5, "lateral_slope_deg": -2.0,
        "slip_pct": 23.75, "slip_std_pct": 4.5, "n_slip_measurements": 9,
        "observed_stamp": t(27, 100), "patch_range_m": 1.5,
        "traverse_start_stamp": t(29, 0), "traverse_end_stamp": t(30, 500)}),
    ("slipmap_msgs/msg/TerrainModel", {
        "header": hdr(40, 0, "odom"), "model_version": 3, "scenario": "automatic",
        "n_classes": 2, "n_samples": 120, "log_likelihood": -345.5,
        "class_names": ["class_0", "class_1"], "class_prior": [0.25, 0.75],
        "curves": [curve("class_0", 0, 3), curve("class_1", 1, 2)], "model_json": "{\"version\":1}"}),
    ("slipmap_msgs/msg/TrainingStatus", {
        "header": hdr(41, 0, ""), "training_active": True, "paused": False, "model_version": 3,
        "n_samples": 120, "n_cells": 900, "n_frames": 1500,
        "drop_reasons": ["no_features", "slow"], "drop_counts": [4, 11],
        "n_trainings": 5, "last_training_s": 0.75, "last_iterations": 37,
        "last_log_likelihood": -345.5, "last_training_stamp": t(40, 0),
        "feature_kind": "ground", "interval_pairs": 64, "interval_coverage_pct": 89.0625,
        "interval_width_pct": 17.5}),
    ("slipmap_msgs/msg/TerrainCurves", {
        "header": hdr(0, 0, "odom"), "curves": [curve("sand", 3, 4), curve("asphalt", 2, 0)]}),
]


def main():
    defs = read_defs()
    mine = own_store(defs)
    jazzy = get_typestore(Stores.ROS2_JAZZY)
    check_definitions(defs, mine, jazzy)
    # Third-party definitions where the store has them, ours otherwise.
    store = get_typestore(Stores.ROS2_JAZZY)
    store.register({k: v for k, v in ((n, mine.fielddefs[n]) for n in defs) if k not in store.fielddefs})
    out = []
    for tname, value in VECTORS:
        raw = bytes(store.serialize_cdr(build(store, tname, value), tname))
        pkg, _, typ = tname.split("/")
        enc = serialize_dynamic(tname, schema_text(tname, defs))[tname]
        other = bytes(enc(value))
        if raw != other:
            sys.exit(f"{tname}: rosbags and mcap_ros2 disagree:\n {raw.hex()}\n {other.hex()}")
        # Decoding back with rosbags must succeed (sanity of the vector).
        store.deserialize_cdr(raw, tname)
        out.append({"type": tname, "value": value, "cdr_hex": raw.hex()})
        print(f"{tname}: {len(raw)} bytes")
    (HERE / "vectors.json").write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {len(out)} vectors to {HERE / 'vectors.json'}")
    # RIHS01 type hashes (REP 2011) computed by rosbags from the same definitions.
    hashes = {name: store.hash_rihs01(name) for name in sorted(defs)}
    (HERE / "type_hashes.json").write_text(json.dumps(hashes, indent=1) + "\n")
    print(f"wrote {len(hashes)} type hashes to {HERE / 'type_hashes.json'}")


if __name__ == "__main__":
    main()
