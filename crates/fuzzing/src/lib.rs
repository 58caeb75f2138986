//! The bodies of slipmap's fuzz targets (the cargo-fuzz project in `fuzz/` calls one function
//! per target). Each takes arbitrary bytes and feeds them to one input parser of the product the
//! way the product does; none may panic, abort or hang, whatever the bytes. A parser's error is a
//! pass. On stable Rust, `tests/corpus.rs` replays the committed corpora (`fuzz/corpus/<target>`)
//! through the same functions in every test run, so a crash once found stays fixed.
//!
//! Targets ([`TARGETS`]): `cdr` (every generated message type), `bag` (a whole MCAP file through
//! the rosbag2 reader, each message decoded by its schema's type), `params` (a ROS 2 parameter
//! file through the node's configuration and the replayer's `--params` reader), `ros_args` (the
//! ROS 2 command line), `sample_table` (the sample-table CSV reader and its data set), `model_json`
//! (a saved model, then a prediction with it).

use std::io::Write;

pub mod mutate;

use slipmap_bag::BagReader;
use slipmap_learn::SlipModel;
use slipmap_node::config::NodeConfig;
use slipmap_node::dds::DdsConfig;
use slipmap_node::ros_args::RosArgs;
use slipmap_pipeline::Params;

/// The body of one fuzz target: arbitrary bytes in, never a panic.
pub type Target = fn(&[u8]);

/// The fuzz targets, by name (the file names of `fuzz/fuzz_targets/` and corpus folders).
pub const TARGETS: [(&str, Target); 6] = [
    ("cdr", cdr),
    ("bag", bag),
    ("params", params),
    ("ros_args", ros_args),
    ("sample_table", sample_table),
    ("model_json", model_json),
];

/// Decodes `data` as CDR of a message type of the type name `type_name` (`None`: no such type).
fn decode_as(type_name: &str, data: &[u8]) -> Option<bool> {
    let mut hit = None;
    macro_rules! try_type {
        ($t:ty) => {
            if <$t as slipmap_msgs::RosMessage>::TYPE_NAME == type_name {
                hit = Some(slipmap_msgs::decode_cdr::<$t>(data).is_ok());
            }
        };
    }
    slipmap_msgs::for_each_message_type!(try_type);
    hit
}

/// CDR decoding: the first byte picks a message type (modulo the number of types), the rest is
/// the message with its encapsulation header, as a DDS reader or a bag hands it over.
pub fn cdr(data: &[u8]) {
    let Some((&pick, msg)) = data.split_first() else {
        return;
    };
    let names = slipmap_msgs::ALL_TYPES;
    let (name, _) = names[usize::from(pick) % names.len()];
    let _ = decode_as(name, msg);
}

/// Writes `data` to a fresh temporary file (the readers under test take paths, as the CLI does).
fn temp_file(data: &[u8], suffix: &str) -> Option<tempfile::NamedTempFile> {
    let mut f = tempfile::Builder::new().suffix(suffix).tempfile().ok()?;
    f.write_all(data).ok()?;
    f.flush().ok()?;
    Some(f)
}

/// A whole `.mcap` file: opened by the rosbag2 reader, every message read and decoded by the
/// type its channel's schema names.
pub fn bag(data: &[u8]) {
    let Some(f) = temp_file(data, ".mcap") else {
        return;
    };
    let Ok(reader) = BagReader::open(f.path()) else {
        return;
    };
    let _ = reader.info();
    let Ok(messages) = reader.messages(None) else {
        return;
    };
    for m in messages {
        match m {
            Ok(m) => {
                let _ = decode_as(&m.type_name, &m.data);
            }
            Err(_) => break,
        }
    }
}

/// A ROS 2 parameter file: through the node's configuration (as `--params-file`, then checked
/// pipeline parameters) and through the replayer's `--params` reader.
pub fn params(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(p) = Params::from_ros_yaml(text) {
        let _ = p.check();
        let _ = p.to_ros_yaml();
    }
    let Some(f) = temp_file(data, ".yaml") else {
        return;
    };
    let Some(path) = f.path().to_str() else {
        return;
    };
    if let Ok(args) = RosArgs::parse(["slipmap_node", "--ros-args", "--params-file", path]) {
        let _ = NodeConfig::from_ros_args(&args, loopback());
    }
}

fn loopback() -> DdsConfig {
    DdsConfig {
        domain_id: 0,
        localhost_only: true,
    }
}

/// The ROS 2 command line: arguments separated by NUL bytes, parsed, then turned into the node's
/// configuration (without the parameter files they name: reading arbitrary paths is not the
/// parser's business).
pub fn ros_args(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let args = std::iter::once("slipmap_node").chain(text.split('\0'));
    if let Ok(mut parsed) = RosArgs::parse(args) {
        parsed.params_files.clear();
        let _ = NodeConfig::from_ros_args(&parsed, loopback());
    }
}

/// A sample table (docs/DATASETS.md): read, then every run's rows as a data set with the
/// table's own features.
pub fn sample_table(data: &[u8]) {
    let Some(f) = temp_file(data, ".csv") else {
        return;
    };
    let Ok(table) = slipmap::table::SampleTable::read(f.path()) else {
        return;
    };
    for rows in table.runs().values() {
        let rows: Vec<_> = rows.iter().map(|&i| &table.rows[i]).collect();
        let features: Vec<Vec<f64>> = rows.iter().map(|r| r.features.clone()).collect();
        let _ = table.dataset(&rows, &features);
    }
}

/// A saved model (`slipmap train` JSON): loaded, then asked for a prediction at three slopes
/// with the features at the first class's mean and at zero.
pub fn model_json(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(model) = SlipModel::from_json(text) else {
        return;
    };
    let zero = vec![0.0; model.n_features()];
    let mean = model
        .classes()
        .first()
        .map_or_else(|| zero.clone(), |c| c.mean.clone());
    for x in [&zero, &mean] {
        for slope_deg in [-15.0, 0.0, 12.5] {
            let _ = model.predict(x, slope_deg);
        }
    }
    let _ = model.to_json();
}
