"""A third-party DDS peer for tests/interop_cyclone.rs (Eclipse CycloneDDS, PyPI cyclonedds==11.0.1).

Subscribes to rt/slipmap/costmap (nav_msgs/OccupancyGrid) and rt/slipmap/model
(slipmap_msgs/TerrainModel), publishes nav_msgs/Odometry on rt/vo/odom at 20 Hz (until 40 have been sent after the model arrived,
so that the simulator's odometry started later is not mixed with it), and prints one
JSON line with what it received once both topics arrived (or at the timeout).
Usage: cyclone_peer.py DOMAIN_ID TIMEOUT_S   (CYCLONEDDS_URI must point to a loopback config).
"""
import json
import sys
import time
from dataclasses import dataclass, field

from cyclonedds.core import Qos, Policy
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.annotations import final
from cyclonedds.idl.types import array, float32, float64, int8, int32, sequence, uint8, uint32
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration


@final
@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32
    nanosec: uint32


@final
@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time
    frame_id: str


@final
@dataclass
class Point(IdlStruct, typename="geometry_msgs::msg::dds_::Point_"):
    x: float64
    y: float64
    z: float64


@final
@dataclass
class Quaternion(IdlStruct, typename="geometry_msgs::msg::dds_::Quaternion_"):
    x: float64
    y: float64
    z: float64
    w: float64


@final
@dataclass
class Pose(IdlStruct, typename="geometry_msgs::msg::dds_::Pose_"):
    position: Point
    orientation: Quaternion


@final
@dataclass
class MapMetaData(IdlStruct, typename="nav_msgs::msg::dds_::MapMetaData_"):
    map_load_time: Time
    resolution: float32
    width: uint32
    height: uint32
    origin: Pose


@final
@dataclass
class OccupancyGrid(IdlStruct, typename="nav_msgs::msg::dds_::OccupancyGrid_"):
    header: Header
    info: MapMetaData
    data: sequence[int8]


@final
@dataclass
class TerrainCurve(IdlStruct, typename="slipmap_msgs::msg::dds_::TerrainCurve_"):
    terrain: str
    class_id: uint8
    slope_deg: sequence[float64]
    slip_pct: sequence[float64]


@final
@dataclass
class TerrainModel(IdlStruct, typename="slipmap_msgs::msg::dds_::TerrainModel_"):
    header: Header
    model_version: uint32
    scenario: str
    n_classes: uint32
    n_samples: uint32
    log_likelihood: float64
    class_names: sequence[str]
    class_prior: sequence[float64]
    curves: sequence[TerrainCurve]
    model_json: str


@final
@dataclass
class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    x: float64
    y: float64
    z: float64


@final
@dataclass
class Twist(IdlStruct, typename="geometry_msgs::msg::dds_::Twist_"):
    linear: Vector3
    angular: Vector3


@final
@dataclass
class PoseWithCovariance(IdlStruct, typename="geometry_msgs::msg::dds_::PoseWithCovariance_"):
    pose: Pose
    covariance: array[float64, 36]


@final
@dataclass
class TwistWithCovariance(IdlStruct, typename="geometry_msgs::msg::dds_::TwistWithCovariance_"):
    twist: Twist
    covariance: array[float64, 36]


@final
@dataclass
class Odometry(IdlStruct, typename="nav_msgs::msg::dds_::Odometry_"):
    header: Header
    child_frame_id: str
    pose: PoseWithCovariance
    twist: TwistWithCovariance


def main() -> None:
    domain = int(sys.argv[1])
    timeout_s = float(sys.argv[2])
    t0 = time.monotonic()
    dp = DomainParticipant(domain)
    latched = Qos(
        Policy.Reliability.Reliable(max_blocking_time=duration(milliseconds=100)),
        Policy.Durability.TransientLocal,
        Policy.History.KeepLast(1),
    )
    reliable = Qos(
        Policy.Reliability.Reliable(max_blocking_time=duration(milliseconds=100)),
        Policy.Durability.Volatile,
        Policy.History.KeepLast(10),
    )
    cm_reader = DataReader(dp, Topic(dp, "rt/slipmap/costmap", OccupancyGrid), qos=latched)
    model_reader = DataReader(dp, Topic(dp, "rt/slipmap/model", TerrainModel), qos=latched)
    odom_writer = DataWriter(dp, Topic(dp, "rt/vo/odom", Odometry), qos=reliable)

    out = {"costmaps": 0, "models": 0, "odom_sent": 0}
    next_odom = time.monotonic()
    while time.monotonic() - t0 < timeout_s and (out["costmaps"] == 0 or out["models"] == 0):
        now = time.monotonic()
        odom_done = out["models"] > 0 and out["odom_sent"] >= out.get("odom_at_model", 0) + 40
        if now >= next_odom and not odom_done:
            k = out["odom_sent"]
            stamp_ns = k * 50_000_000
            odom_writer.write(
                Odometry(
                    header=Header(
                        stamp=Time(sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000),
                        frame_id="odom",
                    ),
                    child_frame_id="base_link",
                    pose=PoseWithCovariance(
                        pose=Pose(
                            position=Point(x=0.01 * k, y=0.0, z=0.0),
                            orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0),
                        ),
                        covariance=[0.0] * 36,
                    ),
                    twist=TwistWithCovariance(
                        twist=Twist(
                            linear=Vector3(x=0.2, y=0.0, z=0.0),
                            angular=Vector3(x=0.0, y=0.0, z=0.0),
                        ),
                        covariance=[0.0] * 36,
                    ),
                )
            )
            out["odom_sent"] += 1
            next_odom = now + 0.05
        for g in cm_reader.take(N=10):
            if not isinstance(g, OccupancyGrid):
                continue
            if out["costmaps"] == 0:
                out["first_costmap_s"] = round(time.monotonic() - t0, 3)
                vals = list(g.data)
                out["costmap"] = {
                    "frame_id": g.header.frame_id,
                    "width": int(g.info.width),
                    "height": int(g.info.height),
                    "resolution": float(g.info.resolution),
                    "data_len": len(vals),
                    "n_unknown": sum(1 for v in vals if v == -1),
                    "min": min(vals) if vals else None,
                    "max": max(vals) if vals else None,
                }
            out["costmaps"] += 1
        for m in model_reader.take(N=10):
            if not isinstance(m, TerrainModel):
                continue
            if out["models"] == 0:
                out["first_model_s"] = round(time.monotonic() - t0, 3)
                out["model"] = {
                    "model_version": int(m.model_version),
                    "scenario": m.scenario,
                    "n_classes": int(m.n_classes),
                    "n_samples": int(m.n_samples),
                    "log_likelihood": float(m.log_likelihood),
                    "class_names": list(m.class_names),
                    "class_prior": [float(p) for p in m.class_prior],
                    "n_curves": len(m.curves),
                    "model_json_len": len(m.model_json),
                    "model_json_ok": _is_json(m.model_json),
                }
            out["models"] += 1
            out.setdefault("odom_at_model", out["odom_sent"])
        time.sleep(0.01)
    out["elapsed_s"] = round(time.monotonic() - t0, 3)
    print(json.dumps(out), flush=True)


def _is_json(s: str) -> bool:
    try:
        json.loads(s)
        return True
    except ValueError:
        return False


if __name__ == "__main__":
    main()
