//! The node's configuration from the ROS 2 command line, parameter files and the environment:
//! node-only settings (DDS, services, diagnostics) plus the pipeline's [`Params`], with every
//! topic name resolved and remapped.

use ros2_client::{ParameterValue, ServiceMapping};
use slipmap_pipeline::Params;

use crate::dds::DdsConfig;
use crate::error::{NodeError, Result};
use crate::params_file::load_params_file;
use crate::ros_args::{fully_qualified, Remapper, RosArgs};

/// Default node name.
pub const DEFAULT_NODE_NAME: &str = "slipmap";

/// Settings of the node itself (not of the pipeline).
#[derive(Debug, Clone, PartialEq)]
pub struct NodeSettings {
    /// `localhost_only`: bind DDS to 127.0.0.1 (`None`: follow `ROS_LOCALHOST_ONLY`).
    pub localhost_only: Option<bool>,
    /// `service_mapping`: `enhanced` (rmw_fastrtps, default), `cyclone` (rmw_cyclonedds) or `basic`.
    pub service_mapping: ServiceMapping,
    /// `diagnostics_period_s`: period of /diagnostics (s, wall time).
    pub diagnostics_period_s: f64,
    /// `log_period_s`: period of the status summary on rosout (s, wall time).
    pub log_period_s: f64,
    /// `diagnostics_topic`: diagnostics topic.
    pub diagnostics_topic: String,
    /// `use_sim_time`: accepted for ROS 2 compatibility; the pipeline always uses message stamps.
    pub use_sim_time: bool,
}

impl Default for NodeSettings {
    fn default() -> Self {
        NodeSettings {
            localhost_only: None,
            service_mapping: ServiceMapping::Enhanced,
            diagnostics_period_s: 1.0,
            log_period_s: 10.0,
            diagnostics_topic: "/diagnostics".into(),
            use_sim_time: false,
        }
    }
}

/// Everything the node needs to start.
#[derive(Debug, Clone)]
pub struct NodeConfig {
    /// Domain id and network binding (environment, then the `localhost_only` parameter).
    pub dds: DdsConfig,
    /// Node namespace (absolute).
    pub namespace: String,
    /// Node base name.
    pub name: String,
    /// Node-only settings.
    pub settings: NodeSettings,
    /// Pipeline parameters, topic names resolved and remapped, checked.
    pub params: Params,
    /// Name resolution and remapping for services.
    pub remapper: Remapper,
    /// Publish log messages on /rosout.
    pub rosout: bool,
    /// Every parameter with its effective value (declared on the node), sorted by name.
    pub declared: Vec<(String, ParameterValue)>,
}

/// Text form of a parameter value, as `-p name:=value` would spell it (for `Params::set`).
pub fn param_text(v: &ParameterValue) -> String {
    fn list<T: ToString>(xs: &[T]) -> String {
        format!(
            "[{}]",
            xs.iter()
                .map(ToString::to_string)
                .collect::<Vec<_>>()
                .join(", ")
        )
    }
    match v {
        ParameterValue::NotSet => String::new(),
        ParameterValue::Boolean(b) => b.to_string(),
        ParameterValue::Integer(i) => i.to_string(),
        ParameterValue::Double(d) => format!("{d:?}"),
        ParameterValue::String(s) => s.clone(),
        ParameterValue::ByteArray(b) => list(b),
        ParameterValue::BooleanArray(b) => list(b),
        ParameterValue::IntegerArray(i) => list(i),
        ParameterValue::DoubleArray(d) => {
            format!(
                "[{}]",
                d.iter()
                    .map(|x| format!("{x:?}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        }
        ParameterValue::StringArray(s) => list(s),
    }
}

fn want_bool(name: &str, v: &ParameterValue) -> Result<bool> {
    match v {
        ParameterValue::Boolean(b) => Ok(*b),
        _ => Err(NodeError::Param {
            name: name.into(),
            why: format!("expected true or false, got {}", param_text(v)),
        }),
    }
}

fn want_positive(name: &str, v: &ParameterValue) -> Result<f64> {
    let x = match v {
        ParameterValue::Double(d) => *d,
        ParameterValue::Integer(i) => *i as f64,
        _ => f64::NAN,
    };
    if x.is_finite() && x > 0.0 {
        Ok(x)
    } else {
        Err(NodeError::Param {
            name: name.into(),
            why: format!("expected a number > 0, got {}", param_text(v)),
        })
    }
}

/// Parses a service mapping name.
pub fn parse_service_mapping(s: &str) -> Result<ServiceMapping> {
    match s.to_ascii_lowercase().as_str() {
        "enhanced" => Ok(ServiceMapping::Enhanced),
        "cyclone" => Ok(ServiceMapping::Cyclone),
        "basic" => Ok(ServiceMapping::Basic),
        other => Err(NodeError::Param {
            name: "service_mapping".into(),
            why: format!("`{other}`: expected enhanced (rmw_fastrtps), cyclone or basic"),
        }),
    }
}

impl NodeSettings {
    /// Applies one parameter if it is a node setting; returns false for pipeline parameters.
    pub fn apply(&mut self, name: &str, v: &ParameterValue) -> Result<bool> {
        match name {
            "localhost_only" => self.localhost_only = Some(want_bool(name, v)?),
            "use_sim_time" => self.use_sim_time = want_bool(name, v)?,
            "service_mapping" => {
                let ParameterValue::String(s) = v else {
                    return Err(NodeError::Param {
                        name: name.into(),
                        why: "expected a string".into(),
                    });
                };
                self.service_mapping = parse_service_mapping(s)?;
            }
            "diagnostics_period_s" => self.diagnostics_period_s = want_positive(name, v)?,
            "log_period_s" => self.log_period_s = want_positive(name, v)?,
            "diagnostics_topic" => {
                let ParameterValue::String(s) = v else {
                    return Err(NodeError::Param {
                        name: name.into(),
                        why: "expected a topic name".into(),
                    });
                };
                self.diagnostics_topic = s.clone();
            }
            _ => return Ok(false),
        }
        Ok(true)
    }

    fn declared(&self) -> Vec<(String, ParameterValue)> {
        let mapping = match self.service_mapping {
            ServiceMapping::Enhanced => "enhanced",
            ServiceMapping::Cyclone => "cyclone",
            ServiceMapping::Basic => "basic",
        };
        vec![
            (
                "localhost_only".into(),
                ParameterValue::Boolean(self.localhost_only.unwrap_or(false)),
            ),
            (
                "service_mapping".into(),
                ParameterValue::String(mapping.into()),
            ),
            (
                "diagnostics_period_s".into(),
                ParameterValue::Double(self.diagnostics_period_s),
            ),
            (
                "log_period_s".into(),
                ParameterValue::Double(self.log_period_s),
            ),
            (
                "diagnostics_topic".into(),
                ParameterValue::String(self.diagnostics_topic.clone()),
            ),
        ]
    }
}

fn topic_fields(p: &mut Params) -> [&mut String; 18] {
    [
        &mut p.left_image_topic,
        &mut p.right_image_topic,
        &mut p.left_info_topic,
        &mut p.right_info_topic,
        &mut p.disparity_topic,
        &mut p.imu_topic,
        &mut p.global_pose_topic,
        &mut p.wheel_odom_topic,
        &mut p.vo_odom_topic,
        &mut p.tf_topic,
        &mut p.tf_static_topic,
        &mut p.costmap_topic,
        &mut p.grid_map_topic,
        &mut p.speed_mask_topic,
        &mut p.filter_info_topic,
        &mut p.samples_topic,
        &mut p.model_topic,
        &mut p.status_topic,
    ]
}

/// Parses the yaml-ish text the pipeline's `to_pairs` gives back into a parameter value.
fn text_to_param(text: &str) -> ParameterValue {
    let y: serde_yaml::Value =
        serde_yaml::from_str(text).unwrap_or(serde_yaml::Value::String(text.to_string()));
    crate::ros_args::yaml_to_param(&y).unwrap_or(ParameterValue::String(text.to_string()))
}

impl NodeConfig {
    /// Builds the configuration: parameter files in order, then `-p` overrides for this node,
    /// node settings taken out, the rest set on the pipeline [`Params`] (unknown names are
    /// errors), checked; topic names resolved against the namespace and remapped.
    pub fn from_ros_args(args: &RosArgs, env: DdsConfig) -> Result<NodeConfig> {
        let namespace = args.namespace.clone().unwrap_or_else(|| "/".to_string());
        let name = args
            .node_name
            .clone()
            .unwrap_or_else(|| DEFAULT_NODE_NAME.to_string());
        let fqn = fully_qualified(&namespace, &name);
        let mut assignments: Vec<(String, ParameterValue)> = Vec::new();
        for file in &args.params_files {
            assignments.extend(load_params_file(file, &fqn)?);
        }
        assignments.extend(
            args.params_for(&name, &fqn)
                .map(|p| (p.name.clone(), p.value.clone())),
        );
        let mut settings = NodeSettings::default();
        let mut params = Params::default();
        for (pname, value) in &assignments {
            if settings.apply(pname, value)? {
                continue;
            }
            params
                .set(pname, &param_text(value))
                .map_err(|source| NodeError::PipelineParam {
                    name: pname.clone(),
                    source,
                })?;
        }
        let declared_pipeline: Vec<(String, ParameterValue)> = params
            .to_pairs()
            .into_iter()
            .map(|(n, t)| {
                let v = text_to_param(&t);
                (n, v)
            })
            .collect();
        let remapper = args.remapper(&namespace, &name)?;
        for t in topic_fields(&mut params) {
            *t = remapper.resolve(t)?;
        }
        settings.diagnostics_topic = remapper.resolve(&settings.diagnostics_topic)?;
        // Checked after resolution: a relative topic name (`cm`) is valid ROS 2 and becomes
        // absolute (`/ns/cm`) only here.
        params.check().map_err(|source| NodeError::PipelineParam {
            name: "params".into(),
            source,
        })?;
        let dds = DdsConfig {
            domain_id: env.domain_id,
            localhost_only: settings.localhost_only.unwrap_or(env.localhost_only),
        };
        let mut declared = settings.declared();
        declared.extend(declared_pipeline);
        declared.sort_by(|a, b| a.0.cmp(&b.0));
        declared.dedup_by(|a, b| a.0 == b.0);
        Ok(NodeConfig {
            dds,
            namespace,
            name,
            settings,
            params,
            remapper,
            rosout: args.rosout_logs.unwrap_or(true),
            declared,
        })
    }

    /// Fully qualified node name (`/ns/name`).
    pub fn fqn(&self) -> String {
        fully_qualified(&self.namespace, &self.name)
    }

    /// A private service name (`~/save_model`) resolved and remapped (`/slipmap/save_model`).
    pub fn service_name(&self, private: &str) -> Result<String> {
        self.remapper.resolve(&format!("~/{private}"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn env(localhost_only: bool) -> DdsConfig {
        DdsConfig {
            domain_id: 61,
            localhost_only,
        }
    }

    fn cfg(cmd: &str, localhost_only: bool) -> Result<NodeConfig> {
        let args = RosArgs::parse(cmd.split_whitespace())?;
        NodeConfig::from_ros_args(&args, env(localhost_only))
    }

    #[test]
    fn defaults() {
        let c = cfg("", false).unwrap();
        assert_eq!(c.fqn(), "/slipmap");
        assert_eq!(c.params.costmap_topic, "/slipmap/costmap");
        assert_eq!(c.service_name("save_model").unwrap(), "/slipmap/save_model");
        assert_eq!(c.settings.service_mapping, ServiceMapping::Enhanced);
        assert!(!c.dds.localhost_only);
        assert!(c.rosout);
        assert!(c.declared.iter().any(|(n, _)| n == "cell_m"));
        assert!(c.declared.iter().any(|(n, _)| n == "service_mapping"));
    }

    #[test]
    fn overrides_params_files_and_remaps() {
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("p.yaml");
        std::fs::write(
            &f,
            "/**:\n  ros__parameters:\n    seed: 3\n    service_mapping: cyclone\nslipmap:\n  ros__parameters:\n    cell_m: 0.5\n    localhost_only: true\n",
        )
        .unwrap();
        let c = cfg(
            &format!(
                "--ros-args --params-file {} -p seed:=9 -r __ns:=/r1 -r /vo/odom:=/odom/visual \
                 -r ~/save_model:=/save -p costmap_topic:=cm --disable-rosout-logs",
                f.display()
            ),
            false,
        );
        // The file targets /slipmap, but the node is /r1/slipmap: only `/**` applies.
        let c = c.unwrap();
        assert_eq!(c.params.seed, 9);
        assert_eq!(c.params.cell_m, 0.4);
        assert_eq!(c.settings.service_mapping, ServiceMapping::Cyclone);
        assert_eq!(c.params.vo_odom_topic, "/odom/visual");
        assert_eq!(c.params.costmap_topic, "/r1/cm");
        assert_eq!(c.service_name("save_model").unwrap(), "/save");
        assert_eq!(c.service_name("reset").unwrap(), "/r1/slipmap/reset");
        assert!(!c.rosout);
        let d = cfg(&format!("--ros-args --params-file {}", f.display()), false).unwrap();
        assert_eq!(d.params.cell_m, 0.5);
        assert!(d.dds.localhost_only);
    }

    #[test]
    fn environment_and_parameter_for_localhost_only() {
        assert!(cfg("", true).unwrap().dds.localhost_only);
        assert!(
            !cfg("--ros-args -p localhost_only:=false", true)
                .unwrap()
                .dds
                .localhost_only
        );
        assert!(
            cfg("--ros-args -p localhost_only:=true", false)
                .unwrap()
                .dds
                .localhost_only
        );
        assert_eq!(cfg("", true).unwrap().dds.domain_id, 61);
    }

    #[test]
    fn rejects_bad_parameters() {
        assert!(cfg("--ros-args -p no_such_param:=1", false).is_err());
        assert!(cfg("--ros-args -p cell_m:=-1.0", false).is_err());
        assert!(cfg("--ros-args -p cell_m:=abc", false).is_err());
        assert!(cfg("--ros-args -p service_mapping:=zenoh", false).is_err());
        assert!(cfg("--ros-args -p localhost_only:=3", false).is_err());
        assert!(cfg("--ros-args -p diagnostics_period_s:=0", false).is_err());
        assert!(cfg("--ros-args --params-file /nonexistent.yaml", false).is_err());
    }

    #[test]
    fn param_text_round_trips() {
        assert_eq!(param_text(&ParameterValue::Double(1.0)), "1.0");
        assert_eq!(
            param_text(&ParameterValue::IntegerArray(vec![1, 2])),
            "[1, 2]"
        );
        assert_eq!(param_text(&ParameterValue::String("/a".into())), "/a");
        assert_eq!(text_to_param("0.4"), ParameterValue::Double(0.4));
        assert_eq!(text_to_param("rg"), ParameterValue::String("rg".into()));
    }
}
