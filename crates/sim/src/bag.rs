//! Writing a simulation to a rosbag2 MCAP bag with slipmap-bag.

use std::path::Path;

use slipmap_bag::{BagWriter, QosProfile, WriterOptions};

use crate::error::Result;
use crate::sim::{ChannelInfo, Simulator};

/// What a finished bag holds.
#[derive(Debug, Clone, PartialEq)]
pub struct BagSummary {
    /// Messages written.
    pub messages: u64,
    /// Stereo frames written (left + right pairs).
    pub stereo_frames: u64,
    /// Size of the MCAP file (bytes).
    pub mcap_bytes: u64,
    /// Path of the MCAP file.
    pub mcap_path: std::path::PathBuf,
}

/// The QoS a simulator topic is offered with (DESIGN.md section 3).
pub fn qos_of(c: &ChannelInfo) -> QosProfile {
    if c.latched {
        QosProfile::latched()
    } else if c.sensor_data {
        QosProfile::sensor_data()
    } else {
        QosProfile::default()
    }
}

/// Runs the simulator to its end, writing every message to a bag at `out` (a folder, or a
/// single file when it ends in `.mcap`). `progress(ticks_done, n_ticks)` is called after each
/// tens of physics ticks.
pub fn write_bag(
    sim: &mut Simulator,
    out: &Path,
    options: WriterOptions,
    mut progress: impl FnMut(u64, u64),
) -> Result<BagSummary> {
    let mut writer = BagWriter::create(out, options)?;
    for c in sim.channels() {
        writer.add_topic_raw(c.topic, c.type_name, c.schema_text, qos_of(&c))?;
    }
    let mut messages = 0u64;
    let mut stereo_frames = 0u64;
    let n_ticks = sim.n_ticks();
    let mut last_reported = 0u64;
    while let Some(msg) = sim.next_message() {
        let bytes = msg
            .payload
            .encode_cdr()
            .map_err(|e| crate::sim::output_error(msg.topic, e))?;
        writer.write_raw(msg.topic, msg.stamp_ns, &bytes)?;
        messages += 1;
        if msg.topic == crate::topics::LEFT_IMAGE {
            stereo_frames += 1;
        }
        let done = sim.ticks_done();
        if done >= last_reported + 10 {
            last_reported = done;
            progress(done, n_ticks);
        }
    }
    progress(n_ticks, n_ticks);
    let mcap_path = writer.file_path().to_path_buf();
    writer.finish()?;
    let mcap_bytes = std::fs::metadata(&mcap_path).map(|m| m.len()).unwrap_or(0);
    Ok(BagSummary {
        messages,
        stereo_frames,
        mcap_bytes,
        mcap_path,
    })
}
