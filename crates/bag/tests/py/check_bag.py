#!/usr/bin/env python3
"""Third-party readers on a bag written by slipmap-bag (run by crates/bag/tests/third_party.rs).

Usage: check_bag.py BAG_FOLDER EXPECTED_JSON [BAG_FOLDER EXPECTED_JSON ...]

EXPECTED_JSON: [{topic, type, log_time_ns, value}] for every message, value = the message as
serde_json printed it from the Rust struct. Checks, printing one line per reader:
1. `mcap` + `mcap-ros2-support`: every message decodes from the schema text in the file and
   equals the expected value (floats to 1e-6 relative: float32 fields);
2. `rosbags` AnyReader on the bag folder (metadata.yaml): same, plus topic/type/count agreement;
3. `pymcap-cli doctor` (console script next to this interpreter): no errors and no warnings.
Exits non-zero with a reason on the first failure.
"""

import json
import math
import os
import pathlib
import shutil
import subprocess
import sys


def plain(obj):
    """Decoded message (mcap_ros2 or rosbags) -> JSON-like Python value."""
    if isinstance(obj, (bool, int, str)) or obj is None:
        return obj
    if isinstance(obj, float):
        return obj
    if isinstance(obj, (bytes, bytearray, memoryview)):
        return list(bytes(obj))
    if hasattr(obj, "tolist"):
        return obj.tolist()
    if isinstance(obj, (list, tuple)):
        return [plain(x) for x in obj]
    if hasattr(obj, "__dataclass_fields__"):
        import dataclasses  # fields() leaves out ClassVar constants such as DiagnosticStatus.OK

        return {f.name: plain(getattr(obj, f.name)) for f in dataclasses.fields(obj) if f.name != "__msgtype__"}
    slots = getattr(type(obj), "__slots__", None)
    if slots:
        return {k: plain(getattr(obj, k)) for k in slots}
    raise TypeError(f"cannot convert {type(obj)}")


def same(a, b, path="msg"):
    if isinstance(a, dict) and isinstance(b, dict):
        # rosbags also exposes .msg constants (upper-case names, e.g. DiagnosticStatus.OK) as fields.
        extra = {k for k in set(a) - set(b) if not k.isupper()}
        if extra or set(b) - set(a):
            return f"{path}: fields {sorted(a)} != {sorted(b)}"
        for k in b:
            if (r := same(a[k], b[k], f"{path}.{k}")):
                return r
        return None
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return f"{path}: length {len(a)} != {len(b)}"
        for i, (x, y) in enumerate(zip(a, b)):
            if (r := same(x, y, f"{path}[{i}]")):
                return r
        return None
    if isinstance(a, bool) or isinstance(b, bool):
        return None if bool(a) == bool(b) and type(a) is type(b) else f"{path}: {a!r} != {b!r}"
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        if a == b or math.isclose(a, b, rel_tol=1e-6, abs_tol=1e-30):
            return None
        return f"{path}: {a!r} != {b!r}"
    return None if a == b else f"{path}: {a!r} != {b!r}"


def main():
    args = sys.argv[1:]
    if not args or len(args) % 2:
        sys.exit(__doc__)
    for bag, exp in zip(args[::2], args[1::2]):
        print(f"{bag}:")
        check(pathlib.Path(bag), json.loads(pathlib.Path(exp).read_text()))


def check(bag, expected):
    mcap_files = sorted(bag.glob("*.mcap"))

    # 1. mcap + mcap-ros2-support
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    got = []
    for f in mcap_files:
        with open(f, "rb") as fh:
            reader = make_reader(fh, decoder_factories=[DecoderFactory()])
            header = reader.get_header()
            if header.profile != "ros2":
                sys.exit(f"mcap: profile {header.profile!r}")
            for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
                if schema.encoding != "ros2msg" or channel.message_encoding != "cdr":
                    sys.exit(f"mcap: encodings {schema.encoding}/{channel.message_encoding}")
                if "offered_qos_profiles" not in channel.metadata:
                    sys.exit(f"mcap: channel {channel.topic} has no offered_qos_profiles")
                got.append((channel.topic, schema.name, message.log_time, plain(decoded)))
            meta = [m for m in reader.iter_metadata() if m.name == "rosbag2"]
            if not meta or "serialized_metadata" not in meta[0].metadata:
                sys.exit("mcap: no rosbag2 Metadata record with serialized_metadata")
    if len(got) != len(expected):
        sys.exit(f"mcap: {len(got)} messages, expected {len(expected)}")
    for (topic, tname, t, value), exp in zip(got, expected):
        if (topic, tname, t) != (exp["topic"], exp["type"], exp["log_time_ns"]):
            sys.exit(f"mcap: got {(topic, tname, t)} expected {exp['topic'], exp['type'], exp['log_time_ns']}")
        if (r := same(value, exp["value"])):
            sys.exit(f"mcap-ros2-support: {tname}: {r}")
    print(f"mcap + mcap-ros2-support: decoded {len(got)} messages of {len({g[1] for g in got})} types")

    # 2. rosbags AnyReader on the folder
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    with AnyReader([bag], default_typestore=get_typestore(Stores.EMPTY)) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        # topic_type_hash must be the RIHS01 hash rosbags computes from the schema in the bag.
        for c in reader.connections:
            if "/srv/" not in c.msgtype and c.digest != reader.typestore.hash_rihs01(c.msgtype):
                sys.exit(f"rosbags: {c.topic}: type hash {c.digest} != {reader.typestore.hash_rihs01(c.msgtype)}")
        exp_counts = {}
        for e in expected:
            exp_counts[e["topic"]] = exp_counts.get(e["topic"], 0) + 1
        if counts != exp_counts:
            sys.exit(f"rosbags: counts {counts} != {exp_counts}")
        # rosbags registers every type it parses from a bag as pkg/msg/Type, so service request or
        # response types (never recorded as topics by ROS 2) cannot be deserialized by it: skip them.
        conns = [c for c in reader.connections if "/srv/" not in c.msgtype]
        topic_msgs = [e for e in expected if "/srv/" not in e["type"]]
        n = 0
        for (conn, t, raw), exp in zip(reader.messages(connections=conns), topic_msgs):
            msg = reader.deserialize(raw, conn.msgtype)
            if (conn.topic, conn.msgtype, t) != (exp["topic"], exp["type"], exp["log_time_ns"]):
                sys.exit(f"rosbags: got {(conn.topic, conn.msgtype, t)} expected {exp}")
            if (r := same(plain(msg), exp["value"])):
                sys.exit(f"rosbags: {conn.msgtype}: {r}")
            n += 1
        if n != len(topic_msgs):
            sys.exit(f"rosbags: {n} messages, expected {len(topic_msgs)}")
    print(f"rosbags AnyReader: read {len(counts)} topics, deserialized {n} messages "
          f"(all but the {len(expected) - n} of service types)")

    # 3. pymcap-cli doctor
    exe = shutil.which("pymcap-cli", path=os.path.dirname(sys.executable))
    if exe is None:
        sys.exit("pymcap-cli console script not found next to the interpreter")
    for f in mcap_files:
        p = subprocess.run([exe, "doctor", "--format", "jsonl", str(f)], capture_output=True, text=True)
        lines = [json.loads(l) for l in p.stdout.splitlines() if l.startswith("{")]
        summary = [l for l in lines if l.get("type") == "summary"]
        problems = [l for l in lines if l.get("type") == "finding" and l.get("severity") in ("error", "warning")]
        if p.returncode != 0 or not summary or summary[0]["errors"] or summary[0]["warnings"] or problems:
            sys.exit(f"pymcap-cli doctor {f}: rc={p.returncode} {problems or p.stdout[-2000:] + p.stderr[-2000:]}")
        print(f"pymcap-cli doctor: {f.name}: {summary[0]['messages']} messages, 0 errors, 0 warnings")


if __name__ == "__main__":
    main()
