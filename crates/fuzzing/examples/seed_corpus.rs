//! Writes the seed corpora of the fuzz targets into `fuzz/corpus/<target>/` (deterministic: the
//! same files every run). `cargo run -p slipmap-fuzzing --example seed_corpus`; the rosbag2
//! writer fixtures (Apache-2.0, from github.com/ros2/rosbag2) are copied in by hand, see
//! fuzz/README.md.

use std::path::{Path, PathBuf};

use slipmap_bag::{BagWriter, Compression, QosProfile, WriterOptions};
use slipmap_msgs::geometry_msgs::{Pose, Quaternion, TransformStamped, Vector3};
use slipmap_msgs::nav_msgs::Odometry;
use slipmap_msgs::sensor_msgs::{CameraInfo, Image, Imu};
use slipmap_msgs::tf2_msgs::TFMessage;
use slipmap_msgs::{encode_cdr, RosMessage};

type Res<T> = Result<T, Box<dyn std::error::Error>>;

fn write(dir: &Path, name: &str, data: &[u8]) -> Res<()> {
    std::fs::create_dir_all(dir)?;
    std::fs::write(dir.join(name), data)?;
    Ok(())
}

fn cdr(dir: &Path) -> Res<()> {
    let names: Vec<&str> = slipmap_msgs::ALL_TYPES.iter().map(|(n, _)| *n).collect();
    let index = |t: &str| names.iter().position(|n| *n == t).map(|i| i as u8);
    macro_rules! seed_default {
        ($t:ty) => {{
            let name = <$t as RosMessage>::TYPE_NAME;
            if let Some(i) = index(name) {
                let mut data = vec![i];
                data.extend(encode_cdr(&<$t>::default())?);
                write(dir, &format!("default_{}", name.replace('/', "_")), &data)?;
            }
        }};
    }
    slipmap_msgs::for_each_message_type!(seed_default);
    // a few messages with content, as the pipeline receives them
    let image = Image {
        height: 2,
        width: 3,
        encoding: "rgb8".into(),
        step: 9,
        data: (0..18).collect(),
        ..Default::default()
    };
    let info = CameraInfo {
        height: 240,
        width: 320,
        k: [300.0, 0.0, 160.0, 0.0, 300.0, 120.0, 0.0, 0.0, 1.0],
        p: [
            300.0, 0.0, 160.0, -45.0, 0.0, 300.0, 120.0, 0.0, 0.0, 0.0, 1.0, 0.0,
        ],
        ..Default::default()
    };
    let odom = Odometry {
        child_frame_id: "base_link".into(),
        ..Default::default()
    };
    for (name, i, bytes) in [
        ("image_rgb8", index(Image::TYPE_NAME), encode_cdr(&image)?),
        (
            "camera_info",
            index(CameraInfo::TYPE_NAME),
            encode_cdr(&info)?,
        ),
        ("odometry", index(Odometry::TYPE_NAME), encode_cdr(&odom)?),
    ] {
        let mut data = vec![i.ok_or("type not generated")?];
        data.extend(bytes);
        write(dir, name, &data)?;
    }
    Ok(())
}

fn bag(dir: &Path, tmp: &Path) -> Res<()> {
    for (name, compression) in [
        ("none", Compression::None),
        ("lz4", Compression::Lz4),
        ("zstd", Compression::Zstd),
    ] {
        let path = tmp.join(format!("seed_{name}.mcap"));
        let mut w = BagWriter::create(
            &path,
            WriterOptions {
                compression,
                chunk_size_bytes: 1024,
                compression_level: 0,
            },
        )?;
        w.add_topic::<Imu>("/imu/data", QosProfile::sensor_data())?;
        w.add_topic::<Odometry>("/vo/odom", QosProfile::default())?;
        w.add_topic::<Image>("/stereo/left/image_rect", QosProfile::sensor_data())?;
        w.add_topic::<TFMessage>("/tf_static", QosProfile::default())?;
        let tf = TFMessage {
            transforms: vec![TransformStamped {
                child_frame_id: "camera_optical_frame".into(),
                ..Default::default()
            }],
        };
        w.write("/tf_static", 1_000_000, &tf)?;
        for k in 0..6u64 {
            let t = 1_000_000_000 + k * 100_000_000;
            let imu = Imu {
                orientation: Quaternion {
                    x: 0.0,
                    y: 0.01 * k as f64,
                    z: 0.0,
                    w: 1.0,
                },
                linear_acceleration: Vector3 {
                    x: 0.0,
                    y: 0.0,
                    z: 9.81,
                },
                ..Default::default()
            };
            w.write("/imu/data", t, &imu)?;
            let mut odom = Odometry::default();
            odom.pose.pose = Pose::default();
            odom.pose.pose.position.x = 0.1 * k as f64;
            odom.twist.twist.linear.x = 0.5;
            w.write("/vo/odom", t, &odom)?;
            let image = Image {
                height: 4,
                width: 4,
                encoding: "mono8".into(),
                step: 4,
                data: (0..16).map(|v| (v * 16 + k) as u8).collect(),
                ..Default::default()
            };
            w.write("/stereo/left/image_rect", t, &image)?;
        }
        w.finish()?;
        write(dir, &format!("slipmap_{name}.mcap"), &std::fs::read(&path)?)?;
    }
    Ok(())
}

fn params(dir: &Path, root: &Path) -> Res<()> {
    let shipped = std::fs::read(root.join("config/slipmap.yaml"))?;
    write(dir, "slipmap.yaml", &shipped)?;
    write(
        dir,
        "wildcard.yaml",
        b"/**:\n  ros__parameters:\n    max_range_m: 7.0\n    features: ground\n    n_classes: 3\n",
    )?;
    write(
        dir,
        "nested.yaml",
        b"slipmap:\n  ros__parameters:\n    stereo:\n      x: 1\n    seed: 3\n    data_dir: \"/tmp/x\"\n    use_sim_time: true\n    localhost_only: true\n",
    )?;
    Ok(())
}

fn ros_args(dir: &Path) -> Res<()> {
    let seeds: [&[&str]; 4] = [
        &[
            "--ros-args",
            "-p",
            "max_range_m:=5.5",
            "-r",
            "__ns:=/rover",
            "--",
            "extra",
        ],
        &[
            "--ros-args",
            "-r",
            "/stereo/left/image_rect:=/cam/left",
            "-r",
            "__node:=slip",
            "--log-level",
            "slipmap:=debug",
        ],
        &[
            "--ros-args",
            "-p",
            "slipmap:features:=texton",
            "-p",
            "seed:=11",
            "--disable-rosout-logs",
        ],
        &["--ros-args", "-p", "cell_m:=[1, 2]", "-e", "x"],
    ];
    for (i, args) in seeds.iter().enumerate() {
        write(dir, &format!("args_{i}"), args.join("\0").as_bytes())?;
    }
    Ok(())
}

fn table_csv(ds: &slipmap_learn::SlipDataset, labels: &[&str]) -> String {
    let mut s = String::from("run,split,f0,f1,slope_deg,slip_pct,label,slip_true_pct\n");
    for i in 0..ds.len() {
        let f = ds.features_of(i);
        let label = ds.labels().map_or(0, |l| l[i]);
        s.push_str(&format!(
            "0,{},{:.4},{:.4},{:.3},{:.3},{},{:.3}\n",
            if i % 4 == 0 { "test" } else { "train" },
            f[0],
            f[1],
            ds.slope_deg()[i],
            ds.slip_pct()[i],
            labels[label % labels.len()],
            ds.slip_pct()[i]
        ));
    }
    s
}

fn sample_table_and_model(table_dir: &Path, model_dir: &Path) -> Res<()> {
    let ds = slipmap_learn::em::simulate_table1(60, 3);
    write(
        table_dir,
        "table1.csv",
        table_csv(&ds, &["sand", "soil", "gravel"]).as_bytes(),
    )?;
    write(
        table_dir,
        "minimal.csv",
        b"f0,slope_deg,slip_pct\n0.5,3.0,4.0\n0.25,-2,1\r\n0.1,10,20\n",
    )?;
    write(
        table_dir,
        "patches.csv",
        b"run,split,patch,patch_x,patch_y,patch_w,patch_h,slope_deg,slip_pct,label\n1,train,a.png,0,0,8,8,2.5,3.5,grass\n",
    )?;
    for (name, k, outlier) in [("k1", 1, false), ("k2", 2, true), ("k3", 3, true)] {
        let model = slipmap_learn::SlipEm::params(k)
            .outlier(outlier)
            .seed(1)
            .fit(&ds)?;
        write(
            model_dir,
            &format!("model_{name}.json"),
            model.to_json()?.as_bytes(),
        )?;
    }
    Ok(())
}

fn main() -> Res<()> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    let corpus = root.join("fuzz/corpus");
    let tmp = tempfile::tempdir()?;
    cdr(&corpus.join("cdr"))?;
    bag(&corpus.join("bag"), tmp.path())?;
    params(&corpus.join("params"), &root)?;
    ros_args(&corpus.join("ros_args"))?;
    sample_table_and_model(&corpus.join("sample_table"), &corpus.join("model_json"))?;
    println!("seed corpora written under {}", corpus.display());
    Ok(())
}
