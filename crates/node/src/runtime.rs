//! The running node: subscriptions feeding the [`Pipeline`], bounded publishers for its outputs,
//! the four services, /diagnostics and rosout, in one polling loop (DESIGN.md section 3).

use std::collections::{BTreeMap, VecDeque};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use ros2_client::log::LogLevel;
use ros2_client::{rosout, Context, Node, NodeOptions, ServiceTypeName, Subscription};
use slipmap_msgs::diagnostic_msgs::{DiagnosticArray, DiagnosticStatus, KeyValue};
use slipmap_msgs::geometry_msgs::PoseStamped;
use slipmap_msgs::grid_map_msgs::GridMap;
use slipmap_msgs::nav2_msgs::CostmapFilterInfo;
use slipmap_msgs::nav_msgs::{OccupancyGrid, Odometry};
use slipmap_msgs::rosgraph_msgs::Clock;
use slipmap_msgs::sensor_msgs::{CameraInfo, CompressedImage, Image, Imu};
use slipmap_msgs::slipmap_msgs::{SlipSample, TerrainModel, TrainingStatus};
use slipmap_msgs::std_msgs::Header;
use slipmap_msgs::std_srvs::{
    SetBool_Request, SetBool_Response, Trigger_Request, Trigger_Response,
};
use slipmap_msgs::stereo_msgs::DisparityImage;
use slipmap_msgs::tf2_msgs::TFMessage;
use slipmap_msgs::RosMessage;
use slipmap_pipeline::input::compressed_topic;
use slipmap_pipeline::{DropReason, Input, Output, OutputMsg, Pipeline};

use crate::config::NodeConfig;
use crate::dds::{
    message_type_name, qos_latched, qos_reliable, qos_sensor_data, ros_name, start_node,
    BoundedPublisher,
};
use crate::error::{NodeError, Result};
use crate::input_clock::InputClock;
use slipmap_pipeline::refit::error_chain;

/// Which pipeline input a subscription feeds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Role {
    LeftImage,
    RightImage,
    LeftCompressed,
    RightCompressed,
    LeftInfo,
    RightInfo,
    Disparity,
    Imu,
    GlobalPose,
    WheelOdom,
    VoOdom,
    Tf,
    TfStatic,
    Clock,
}

enum Reader {
    Image(Subscription<Image>),
    Compressed(Subscription<CompressedImage>),
    Info(Subscription<CameraInfo>),
    Disparity(Subscription<DisparityImage>),
    Imu(Subscription<Imu>),
    Pose(Subscription<PoseStamped>),
    Odom(Subscription<Odometry>),
    Tf(Subscription<TFMessage>),
    Clock(Subscription<Clock>),
}

/// One subscription with its counters.
struct Inlet {
    topic: String,
    role: Role,
    reader: Reader,
    received: u64,
    decode_errors: u64,
}

fn take<M: 'static + serde::de::DeserializeOwned>(
    s: &Subscription<M>,
) -> Option<std::result::Result<M, String>> {
    match s.take() {
        Ok(Some((m, _info))) => Some(Ok(m)),
        Ok(None) => None,
        Err(e) => Some(Err(error_chain(&e))),
    }
}

impl Inlet {
    fn take(&mut self) -> Option<std::result::Result<Input, String>> {
        use Role as R;
        let r = match (&self.reader, self.role) {
            (Reader::Image(s), R::LeftImage) => take(s)?.map(Input::LeftImage),
            (Reader::Image(s), _) => take(s)?.map(Input::RightImage),
            (Reader::Compressed(s), R::LeftCompressed) => take(s)?.map(Input::LeftCompressed),
            (Reader::Compressed(s), _) => take(s)?.map(Input::RightCompressed),
            (Reader::Info(s), R::LeftInfo) => take(s)?.map(Input::LeftInfo),
            (Reader::Info(s), _) => take(s)?.map(Input::RightInfo),
            (Reader::Disparity(s), _) => take(s)?.map(Input::Disparity),
            (Reader::Imu(s), _) => take(s)?.map(Input::Imu),
            (Reader::Pose(s), _) => take(s)?.map(Input::GlobalPose),
            (Reader::Odom(s), R::WheelOdom) => take(s)?.map(Input::WheelOdom),
            (Reader::Odom(s), _) => take(s)?.map(Input::VoOdom),
            (Reader::Tf(s), R::TfStatic) => take(s)?.map(Input::TfStatic),
            (Reader::Tf(s), _) => take(s)?.map(Input::Tf),
            (Reader::Clock(s), _) => take(s)?.map(Input::Clock),
        };
        Some(r)
    }
}

fn subscribe<M: 'static>(
    node: &mut Node,
    topic: &str,
    type_name: &str,
    qos: ros2_client::QosProfile,
) -> Result<Subscription<M>> {
    let t = node
        .create_topic(&ros_name(topic)?, message_type_name(type_name)?, &qos)
        .map_err(|e| NodeError::DdsCall {
            what: format!("topic {topic}"),
            source: e.into(),
        })?;
    node.create_subscription::<M>(&t, Some(qos))
        .map_err(|e| NodeError::DdsCall {
            what: format!("subscription {topic}"),
            source: e.into(),
        })
}

fn make_inlets(node: &mut Node, cfg: &NodeConfig) -> Result<Vec<Inlet>> {
    let p = &cfg.params;
    let sensor = qos_sensor_data;
    let (left_compressed, right_compressed) = (
        compressed_topic(&p.left_image_topic),
        compressed_topic(&p.right_image_topic),
    );
    let roles: Vec<(Role, &str)> = vec![
        (Role::LeftImage, &p.left_image_topic),
        (Role::RightImage, &p.right_image_topic),
        (Role::LeftCompressed, &left_compressed),
        (Role::RightCompressed, &right_compressed),
        (Role::LeftInfo, &p.left_info_topic),
        (Role::RightInfo, &p.right_info_topic),
        (Role::Disparity, &p.disparity_topic),
        (Role::Imu, &p.imu_topic),
        (Role::GlobalPose, &p.global_pose_topic),
        (Role::WheelOdom, &p.wheel_odom_topic),
        (Role::VoOdom, &p.vo_odom_topic),
        (Role::Tf, &p.tf_topic),
        (Role::TfStatic, &p.tf_static_topic),
        (Role::Clock, "/clock"),
    ];
    let mut inlets = Vec::new();
    for (role, topic) in roles {
        let reader = match role {
            Role::LeftImage | Role::RightImage => {
                Reader::Image(subscribe(node, topic, Image::TYPE_NAME, sensor())?)
            }
            Role::LeftCompressed | Role::RightCompressed => Reader::Compressed(subscribe(
                node,
                topic,
                CompressedImage::TYPE_NAME,
                sensor(),
            )?),
            Role::LeftInfo | Role::RightInfo => {
                Reader::Info(subscribe(node, topic, CameraInfo::TYPE_NAME, sensor())?)
            }
            Role::Disparity => {
                Reader::Disparity(subscribe(node, topic, DisparityImage::TYPE_NAME, sensor())?)
            }
            Role::Imu => Reader::Imu(subscribe(node, topic, Imu::TYPE_NAME, sensor())?),
            Role::GlobalPose => {
                Reader::Pose(subscribe(node, topic, PoseStamped::TYPE_NAME, sensor())?)
            }
            Role::WheelOdom | Role::VoOdom => Reader::Odom(subscribe(
                node,
                topic,
                Odometry::TYPE_NAME,
                qos_reliable(50),
            )?),
            Role::Tf => Reader::Tf(subscribe(
                node,
                topic,
                TFMessage::TYPE_NAME,
                qos_reliable(100),
            )?),
            Role::TfStatic => Reader::Tf(subscribe(
                node,
                topic,
                TFMessage::TYPE_NAME,
                qos_latched().history(ros2_client::qos::History::KeepLast { depth: 10 }),
            )?),
            Role::Clock => Reader::Clock(subscribe(
                node,
                topic,
                Clock::TYPE_NAME,
                qos_sensor_data().history(ros2_client::qos::History::KeepLast { depth: 1 }),
            )?),
        };
        inlets.push(Inlet {
            topic: topic.to_string(),
            role,
            reader,
            received: 0,
            decode_errors: 0,
        });
    }
    Ok(inlets)
}

/// The node's publishers, one per output topic.
struct Outlets {
    costmap: BoundedPublisher<OccupancyGrid>,
    speed_mask: BoundedPublisher<OccupancyGrid>,
    grid_map: BoundedPublisher<GridMap>,
    filter_info: BoundedPublisher<CostmapFilterInfo>,
    samples: BoundedPublisher<SlipSample>,
    model: BoundedPublisher<TerrainModel>,
    status: BoundedPublisher<TrainingStatus>,
    diagnostics: BoundedPublisher<DiagnosticArray>,
}

impl Outlets {
    fn new(ctx: &Context, node: &mut Node, cfg: &NodeConfig) -> Result<Outlets> {
        let p = &cfg.params;
        let ty = OccupancyGrid::TYPE_NAME;
        Ok(Outlets {
            costmap: BoundedPublisher::new(ctx, node, &p.costmap_topic, ty, qos_latched(), 2)?,
            speed_mask: BoundedPublisher::new(
                ctx,
                node,
                &p.speed_mask_topic,
                ty,
                qos_latched(),
                2,
            )?,
            grid_map: BoundedPublisher::new(
                ctx,
                node,
                &p.grid_map_topic,
                GridMap::TYPE_NAME,
                qos_reliable(1),
                2,
            )?,
            filter_info: BoundedPublisher::new(
                ctx,
                node,
                &p.filter_info_topic,
                CostmapFilterInfo::TYPE_NAME,
                qos_latched(),
                2,
            )?,
            samples: BoundedPublisher::new(
                ctx,
                node,
                &p.samples_topic,
                SlipSample::TYPE_NAME,
                qos_reliable(100),
                100,
            )?,
            model: BoundedPublisher::new(
                ctx,
                node,
                &p.model_topic,
                TerrainModel::TYPE_NAME,
                qos_latched(),
                2,
            )?,
            status: BoundedPublisher::new(
                ctx,
                node,
                &p.status_topic,
                TrainingStatus::TYPE_NAME,
                qos_reliable(10),
                10,
            )?,
            diagnostics: BoundedPublisher::new(
                ctx,
                node,
                &cfg.settings.diagnostics_topic,
                DiagnosticArray::TYPE_NAME,
                qos_reliable(10),
                10,
            )?,
        })
    }

    /// Publishes one pipeline output on its publisher (chosen by message kind and topic).
    fn publish(&mut self, node: &Node, out: Output) {
        match out.message {
            OutputMsg::Costmap(m) => {
                self.costmap.publish(node, m);
            }
            OutputMsg::SpeedMask(m) => {
                self.speed_mask.publish(node, m);
            }
            OutputMsg::GridMap(m) => {
                self.grid_map.publish(node, m);
            }
            OutputMsg::FilterInfo(m) => {
                self.filter_info.publish(node, m);
            }
            OutputMsg::Sample(m) => {
                self.samples.publish(node, m);
            }
            OutputMsg::Model(m) => {
                self.model.publish(node, *m);
            }
            OutputMsg::Status(m) => {
                self.status.publish(node, m);
            }
        }
    }

    fn poll_latches(&mut self, node: &Node) {
        self.costmap.poll_latch(node);
        self.speed_mask.poll_latch(node);
        self.filter_info.poll_latch(node);
        self.model.poll_latch(node);
    }
}

/// Counters the node keeps besides the pipeline's own.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct NodeCounters {
    /// Messages received per topic.
    pub received: BTreeMap<String, u64>,
    /// Messages that failed to decode, per topic.
    pub decode_errors: BTreeMap<String, u64>,
    /// Costmaps handed to the costmap publisher.
    pub costmaps: u64,
    /// Median latency from the arrival of the image that completed a stereo pair to the costmap
    /// publish (ms), over the last 500 costmaps.
    pub latency_median_ms: f64,
    /// 99th percentile of that latency (ms), over the last 500 costmaps.
    pub latency_p99_ms: f64,
    /// Largest such latency (ms), over the last 500 costmaps.
    pub latency_max_ms: f64,
    /// Wall time from the first received image to the first costmap (s).
    pub first_costmap_after_first_image_s: Option<f64>,
    /// Service calls served.
    pub service_calls: u64,
    /// Stamps more than `clock_jump_reset_s` from the input clock that no second message
    /// confirmed (lone outliers: handed on without moving the clock).
    pub lone_stamp_jumps: u64,
}

struct Services {
    save: ros2_client::Server<Trigger_Request, Trigger_Response>,
    load: ros2_client::Server<Trigger_Request, Trigger_Response>,
    reset: ros2_client::Server<Trigger_Request, Trigger_Response>,
    pause: ros2_client::Server<SetBool_Request, SetBool_Response>,
}

fn services(node: &mut Node, cfg: &NodeConfig) -> Result<Services> {
    let qos = qos_reliable(10);
    let mapping = cfg.settings.service_mapping;
    let trigger = ServiceTypeName::new("std_srvs", "Trigger");
    let set_bool = ServiceTypeName::new("std_srvs", "SetBool");
    let mk = |node: &mut Node,
              name: &str|
     -> Result<ros2_client::Server<Trigger_Request, Trigger_Response>> {
        let resolved = cfg.service_name(name)?;
        node.create_server(
            mapping,
            &ros_name(&resolved)?,
            &trigger,
            qos.clone(),
            qos.clone(),
        )
        .map_err(|e| NodeError::DdsCall {
            what: format!("service {resolved}"),
            source: e.into(),
        })
    };
    let save = mk(node, "save_model")?;
    let load = mk(node, "load_model")?;
    let reset = mk(node, "reset")?;
    let pause_name = cfg.service_name("pause_training")?;
    let pause = node
        .create_server(
            mapping,
            &ros_name(&pause_name)?,
            &set_bool,
            qos.clone(),
            qos,
        )
        .map_err(|e| NodeError::DdsCall {
            what: format!("service {pause_name}"),
            source: e.into(),
        })?;
    Ok(Services {
        save,
        load,
        reset,
        pause,
    })
}

/// The `q`-quantile (0..=1, nearest rank) of ascending `sorted`; 0 when empty.
fn quantile(sorted: &[f64], q: f64) -> f64 {
    let Some(last) = sorted.len().checked_sub(1) else {
        return 0.0;
    };
    let rank = (q.clamp(0.0, 1.0) * last as f64).round() as usize;
    sorted[rank.min(last)]
}

/// Runs the node until `stop` is set (or forever), then shuts down cleanly: a training in
/// flight is finished, the model is saved as a snapshot, the sample log is closed, and the
/// shutdown is logged. Errors only at start-up; afterwards bad input is counted and logged.
pub fn run(cfg: NodeConfig, stop: Arc<AtomicBool>) -> Result<()> {
    let data_dir = std::path::PathBuf::from(&cfg.params.data_dir);
    let mut pipeline = Pipeline::new(cfg.params.clone(), &data_dir)?;
    let ctx = cfg.dds.context()?;
    let mut options = NodeOptions::new().enable_rosout(cfg.rosout);
    for (name, value) in &cfg.declared {
        options = options.declare_parameter(name, value.clone());
    }
    let initial: BTreeMap<String, ros2_client::ParameterValue> =
        cfg.declared.iter().cloned().collect();
    options = options.parameter_validator(Box::new(
        move |name: &str, v: &ros2_client::ParameterValue| match initial.get(name) {
            Some(init) if init == v => Ok(()),
            _ => Err(format!(
                "`{name}` is read-only while the node runs: restart with -p {name}:=VALUE"
            )),
        },
    ));
    let mut node = start_node(&ctx, &cfg.namespace, &cfg.name, options)?;
    let mut inlets = make_inlets(&mut node, &cfg)?;
    let mut outlets = Outlets::new(&ctx, &mut node, &cfg)?;
    let srv = services(&mut node, &cfg)?;

    let st = pipeline.status();
    rosout!(
        node,
        LogLevel::Info,
        "slipmap node {} on domain {}{}: {} samples reloaded, model version {}",
        cfg.fqn(),
        cfg.dds.domain_id,
        if cfg.dds.localhost_only {
            " (loopback only)"
        } else {
            ""
        },
        st.n_samples,
        st.model_version
    );
    // Persistence: publish the reloaded model at once (latched for late subscribers).
    if let Some(model) = pipeline.model() {
        let out = Output::model(
            pipeline.params(),
            &model,
            st.model_version,
            pipeline.samples().len(),
            st.stamp_ns,
        );
        outlets.publish(&node, out);
    }
    outlets.publish(&node, Output::status(pipeline.params(), &st, st.stamp_ns));

    let mut counters = NodeCounters::default();
    let mut latencies: VecDeque<f64> = VecDeque::with_capacity(500);
    let mut first_image_at: Option<Instant> = None;
    let mut last_diag = Instant::now();
    let mut last_log = Instant::now();
    let mut last_latch = Instant::now();
    let jump_ns = (cfg.params.clock_jump_reset_s * 1e9) as i64;
    let mut input_clock = InputClock::new(inlets.len(), jump_ns);
    let diag_period = Duration::from_secs_f64(cfg.settings.diagnostics_period_s);
    let log_period = Duration::from_secs_f64(cfg.settings.log_period_s);

    while !stop.load(Ordering::Relaxed) {
        let mut busy = false;
        for (inlet_index, inlet) in inlets.iter_mut().enumerate() {
            // Bounded per pass so that a flood on one topic cannot starve the others.
            for _ in 0..16 {
                let Some(r) = inlet.take() else { break };
                busy = true;
                match r {
                    Ok(input) => {
                        inlet.received += 1;
                        let arrived = Instant::now();
                        if matches!(
                            inlet.role,
                            Role::LeftImage
                                | Role::RightImage
                                | Role::LeftCompressed
                                | Role::RightCompressed
                        ) {
                            first_image_at.get_or_insert(arrived);
                        }
                        let stamp_ns = input_clock.time_for(inlet_index, input.header_stamp_ns());
                        for out in pipeline.handle(input, stamp_ns) {
                            if matches!(out.message, OutputMsg::Costmap(_)) {
                                counters.costmaps += 1;
                                let ms = arrived.elapsed().as_secs_f64() * 1e3;
                                if latencies.len() == 500 {
                                    latencies.pop_front();
                                }
                                latencies.push_back(ms);
                                if counters.first_costmap_after_first_image_s.is_none() {
                                    let s =
                                        first_image_at.map_or(0.0, |t| t.elapsed().as_secs_f64());
                                    counters.first_costmap_after_first_image_s = Some(s);
                                    rosout!(
                                        node,
                                        LogLevel::Info,
                                        "first costmap {s:.3} s after the first image"
                                    );
                                }
                            }
                            if let OutputMsg::Model(m) = &out.message {
                                rosout!(
                                    node,
                                    LogLevel::Info,
                                    "model version {} from {} samples (log-likelihood {:.1})",
                                    m.model_version,
                                    m.n_samples,
                                    m.log_likelihood
                                );
                            }
                            outlets.publish(&node, out);
                        }
                    }
                    Err(why) => {
                        inlet.decode_errors += 1;
                        pipeline.count_drop(DropReason::Undecodable);
                        if inlet.decode_errors.is_power_of_two() {
                            rosout!(
                                node,
                                LogLevel::Warn,
                                "{}: {} undecodable message(s), latest: {why}",
                                inlet.topic,
                                inlet.decode_errors
                            );
                        }
                    }
                }
            }
        }
        busy |= serve(&node, &srv, &mut pipeline, &mut outlets, &mut counters);
        if last_latch.elapsed() >= Duration::from_millis(50) {
            last_latch = Instant::now();
            outlets.poll_latches(&node);
        }
        if last_diag.elapsed() >= diag_period {
            last_diag = Instant::now();
            let mut sorted: Vec<f64> = latencies.iter().copied().collect();
            sorted.sort_by(f64::total_cmp);
            counters.latency_median_ms = quantile(&sorted, 0.5);
            counters.latency_p99_ms = quantile(&sorted, 0.99);
            counters.latency_max_ms = quantile(&sorted, 1.0);
            counters.lone_stamp_jumps = input_clock.unconfirmed_jumps();
            for i in &inlets {
                counters.received.insert(i.topic.clone(), i.received);
                counters
                    .decode_errors
                    .insert(i.topic.clone(), i.decode_errors);
            }
            let diag = diagnostics(&cfg, &pipeline, &counters, &outlets);
            outlets.diagnostics.publish(&node, diag);
        }
        if last_log.elapsed() >= log_period {
            last_log = Instant::now();
            let s = pipeline.status();
            rosout!(
                node,
                LogLevel::Info,
                "frames {} samples {} model v{} costmaps {} latency median {:.1} ms",
                s.n_frames,
                s.n_samples,
                s.model_version,
                counters.costmaps,
                counters.latency_median_ms
            );
        }
        if !busy {
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    shutdown(&node, pipeline, &mut outlets, &counters);
    Ok(())
}

/// Logs one line to rosout and to the process log (stderr), which rosout alone does not
/// reach when rosout is off or `ros2_client` logging is filtered out.
fn log_both(node: &Node, level: LogLevel, msg: &str) {
    match level {
        LogLevel::Error | LogLevel::Fatal => tracing::error!("{msg}"),
        LogLevel::Warn => tracing::warn!("{msg}"),
        _ => tracing::info!("{msg}"),
    }
    rosout!(*node, level, "{msg}");
}

/// Clean stop (SIGINT/SIGTERM or the stop flag): waits for a training in flight and publishes
/// its model, saves the current model as a snapshot, closes the sample log (its MCAP summary
/// is written, so the segment reads back as complete) and logs what was kept.
fn shutdown(node: &Node, mut pipeline: Pipeline, outlets: &mut Outlets, counters: &NodeCounters) {
    for out in pipeline.flush_training() {
        outlets.publish(node, out);
    }
    let st = pipeline.status();
    let (level, model_line) = if pipeline.model().is_some() {
        match pipeline.save_model() {
            Ok(path) => (
                LogLevel::Info,
                format!("model v{} saved to {}", st.model_version, path.display()),
            ),
            Err(e) => (
                LogLevel::Error,
                format!("model v{} NOT saved: {}", st.model_version, error_chain(&e)),
            ),
        }
    } else {
        (LogLevel::Info, "no model to save".to_string())
    };
    let n_samples = pipeline.samples().len();
    let log_dir = pipeline.data_dir().join("samples");
    // Dropping the pipeline closes the sample log (MCAP summary and footer).
    drop(pipeline);
    log_both(
        node,
        level,
        &format!(
            "shutdown: {model_line}; sample log closed in {} ({n_samples} samples); {} frames, {} costmaps",
            log_dir.display(),
            st.n_frames,
            counters.costmaps
        ),
    );
}

fn trigger_reply(r: std::result::Result<String, String>) -> Trigger_Response {
    match r {
        Ok(message) => Trigger_Response {
            success: true,
            message,
        },
        Err(message) => Trigger_Response {
            success: false,
            message,
        },
    }
}

/// Serves pending service requests; returns true when it served one.
fn serve(
    node: &Node,
    srv: &Services,
    pipeline: &mut Pipeline,
    outlets: &mut Outlets,
    counters: &mut NodeCounters,
) -> bool {
    let mut served = false;
    if let Ok(Some((id, _req))) = srv.save.receive_request() {
        let r = pipeline
            .save_model()
            .map(|p| format!("saved {}", p.display()))
            .map_err(|e| error_chain(&e));
        rosout!(*node, LogLevel::Info, "save_model: {r:?}");
        let _ = srv.save.send_response(id, trigger_reply(r));
        served = true;
    }
    if let Ok(Some((id, _req))) = srv.load.receive_request() {
        let r = pipeline.load_model().map_err(|e| error_chain(&e));
        if let (Ok(version), Some(model)) = (&r, pipeline.model()) {
            let st = pipeline.status();
            let out = Output::model(
                pipeline.params(),
                &model,
                *version,
                pipeline.samples().len(),
                st.stamp_ns,
            );
            outlets.publish(node, out);
        }
        rosout!(*node, LogLevel::Info, "load_model: {r:?}");
        let _ = srv.load.send_response(
            id,
            trigger_reply(r.map(|v| format!("loaded model version {v}"))),
        );
        served = true;
    }
    if let Ok(Some((id, _req))) = srv.reset.receive_request() {
        let r = pipeline
            .reset()
            .map(|()| "samples, model and map cleared".to_string())
            .map_err(|e| error_chain(&e));
        rosout!(*node, LogLevel::Warn, "reset: {r:?}");
        let _ = srv.reset.send_response(id, trigger_reply(r));
        served = true;
    }
    if let Ok(Some((id, req))) = srv.pause.receive_request() {
        pipeline.set_training_paused(req.data);
        let message = if req.data {
            "training paused"
        } else {
            "training resumed"
        };
        rosout!(*node, LogLevel::Info, "pause_training: {message}");
        let _ = srv.pause.send_response(
            id,
            SetBool_Response {
                success: true,
                message: message.into(),
            },
        );
        served = true;
    }
    if served {
        counters.service_calls += 1;
    }
    served
}

fn kv(key: &str, value: impl ToString) -> KeyValue {
    KeyValue {
        key: key.into(),
        value: value.to_string(),
    }
}

fn diagnostics(
    cfg: &NodeConfig,
    pipeline: &Pipeline,
    c: &NodeCounters,
    outlets: &Outlets,
) -> DiagnosticArray {
    let s = pipeline.status();
    let decode_errors: u64 = c.decode_errors.values().sum();
    let mut values = vec![
        kv("frames", s.n_frames),
        kv("samples", s.n_samples),
        kv("cells", s.n_cells),
        kv("model_version", s.model_version),
        kv("feature_kind", &s.feature_kind),
        kv("view_noise_pairs", pipeline.view_noise().n_pairs()),
        kv("interval_pairs", s.interval_pairs),
        kv(
            "interval_coverage_pct",
            s.interval_coverage_pct
                .map_or("n/a".to_string(), |v| format!("{v:.1}")),
        ),
        kv(
            "interval_width_pct",
            s.interval_width_pct
                .map_or("n/a".to_string(), |v| format!("{v:.1}")),
        ),
        kv("trainings", s.n_trainings),
        kv("training_active", s.training_active),
        kv("training_paused", s.paused),
        kv("log_likelihood", format!("{:.3}", s.log_likelihood)),
        kv("costmaps", c.costmaps),
        kv(
            "costmap_latency_median_ms",
            format!("{:.2}", c.latency_median_ms),
        ),
        kv("costmap_latency_p99_ms", format!("{:.2}", c.latency_p99_ms)),
        kv("costmap_latency_max_ms", format!("{:.2}", c.latency_max_ms)),
        kv(
            "first_costmap_after_first_image_s",
            c.first_costmap_after_first_image_s
                .map_or("-".to_string(), |v| format!("{v:.3}")),
        ),
        kv("costmap_sent", outlets.costmap.counts().sent),
        kv(
            "costmap_held_no_subscriber",
            outlets.costmap.counts().held_no_subscriber,
        ),
        kv("service_calls", c.service_calls),
        kv("lone_stamp_jumps", c.lone_stamp_jumps),
        kv("decode_errors", decode_errors),
        kv("rss_kb", crate::rss::rss_kb().unwrap_or(0)),
    ];
    for (topic, n) in &c.received {
        values.push(kv(&format!("received {topic}"), n));
    }
    for (reason, n) in &s.drops {
        values.push(kv(&format!("dropped {reason}"), n));
    }
    let level = if decode_errors > 0 {
        DiagnosticStatus::WARN
    } else {
        DiagnosticStatus::OK
    };
    DiagnosticArray {
        header: Header {
            stamp: slipmap_msgs::builtin_interfaces::Time::from_nanos(s.stamp_ns),
            frame_id: String::new(),
        },
        status: vec![DiagnosticStatus {
            level,
            name: format!("{}: slip learning", cfg.fqn()),
            message: if s.model_version > 0 {
                format!("predicting with model v{}", s.model_version)
            } else {
                format!("collecting samples ({} so far)", s.n_samples)
            },
            hardware_id: String::new(),
            values,
        }],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_by_nearest_rank() {
        let xs: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(quantile(&xs, 0.5), 51.0);
        assert_eq!(quantile(&xs, 0.99), 99.0);
        assert_eq!(quantile(&xs, 1.0), 100.0);
        assert_eq!(quantile(&[], 0.5), 0.0);
    }
}
