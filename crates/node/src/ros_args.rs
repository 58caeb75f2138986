//! The ROS 2 command line (`--ros-args ... [--]`), parsed as rcl does: parameter files,
//! `-p name:=value` overrides, `-r from:=to` remaps with the special `__ns` and `__node`
//! remaps, `--log-level`, and rosout switches. Also name resolution (absolute, relative,
//! private `~/` names) and remapping of resolved topic names.

use std::path::PathBuf;

use ros2_client::ParameterValue;

use crate::error::{NodeError, Result};

/// One `-p [node:]name:=value` override (value parsed as YAML, as rcl does).
#[derive(Debug, Clone, PartialEq)]
pub struct ParamOverride {
    /// Node the override targets (`None`: every node in the process).
    pub node: Option<String>,
    /// Parameter name, dotted for nested YAML keys (e.g. `topics.costmap`).
    pub name: String,
    /// The value, typed from its YAML spelling (`1` integer, `1.0` double, `true` bool, `[..]` array).
    pub value: ParameterValue,
}

/// One `-r [node:]from:=to` name remap.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Remap {
    /// Node the remap targets (`None`: every node in the process).
    pub node: Option<String>,
    /// Name to match, as written (resolved against the node's namespace before matching).
    pub from: String,
    /// Replacement name, as written (resolved against the node's namespace).
    pub to: String,
}

/// The parsed ROS 2 arguments of one process.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RosArgs {
    /// `--params-file FILE`, in command-line order (later files override earlier ones).
    pub params_files: Vec<PathBuf>,
    /// `-p` overrides, in command-line order (they override the parameter files).
    pub params: Vec<ParamOverride>,
    /// `-r` topic and service remaps (without `__ns`/`__node`).
    pub remaps: Vec<Remap>,
    /// `-r __ns:=/ns`: the node's namespace.
    pub namespace: Option<String>,
    /// `-r __node:=name` (or `__name`): the node's name.
    pub node_name: Option<String>,
    /// `--log-level [logger:=]level`: the default log level (`debug`, `info`, `warn`, `error`, `fatal`).
    pub log_level: Option<String>,
    /// `--enable-rosout-logs` / `--disable-rosout-logs` (`None`: the default, enabled).
    pub rosout_logs: Option<bool>,
    /// Arguments outside `--ros-args ... --` (the application's own).
    pub unparsed: Vec<String>,
}

impl RosArgs {
    /// Parses a command line (without the program name): everything between `--ros-args` and
    /// `--` (or the end) is a ROS argument; the rest is returned in `unparsed`.
    pub fn parse<I, S>(args: I) -> Result<RosArgs>
    where
        I: IntoIterator<Item = S>,
        S: Into<String>,
    {
        let mut out = RosArgs::default();
        let mut in_ros = false;
        let mut it = args.into_iter().map(Into::into).peekable();
        while let Some(arg) = it.next() {
            if arg == "--ros-args" {
                in_ros = true;
                continue;
            }
            if !in_ros {
                out.unparsed.push(arg);
                continue;
            }
            match arg.as_str() {
                "--" => in_ros = false,
                "-p" | "--param" => {
                    let v = next_value(&mut it, &arg)?;
                    out.params.push(parse_param(&v)?);
                }
                "-r" | "--remap" => {
                    let v = next_value(&mut it, &arg)?;
                    out.add_remap(&v)?;
                }
                "--params-file" => {
                    let v = next_value(&mut it, &arg)?;
                    out.params_files.push(PathBuf::from(v));
                }
                "--log-level" => {
                    let v = next_value(&mut it, &arg)?;
                    let level = match v.split_once(":=") {
                        Some((_logger, level)) => level.to_string(),
                        None => v,
                    };
                    let level = level.to_ascii_lowercase();
                    if !["debug", "info", "warn", "error", "fatal", "unset"]
                        .contains(&level.as_str())
                    {
                        return Err(NodeError::RosArgs(format!(
                            "--log-level {level}: expected debug, info, warn, error or fatal"
                        )));
                    }
                    out.log_level = Some(level);
                }
                "--enable-rosout-logs" => out.rosout_logs = Some(true),
                "--disable-rosout-logs" => out.rosout_logs = Some(false),
                "--enable-stdout-logs"
                | "--disable-stdout-logs"
                | "--enable-external-lib-logs"
                | "--disable-external-lib-logs" => {}
                "-e" | "--enclave" => {
                    next_value(&mut it, &arg)?;
                }
                other if other.starts_with("__") && other.contains(":=") => {
                    // ROS 1 style bare special remap (`__ns:=/x`, `__node:=n`), still accepted.
                    out.add_remap(other)?;
                }
                other => {
                    return Err(NodeError::RosArgs(format!(
                        "unknown ROS argument `{other}` (expected -p, -r, --params-file, \
                         --log-level, or `--` to end the ROS arguments)"
                    )));
                }
            }
        }
        Ok(out)
    }

    fn add_remap(&mut self, spec: &str) -> Result<()> {
        let remap = parse_remap(spec)?;
        match remap.from.as_str() {
            "__ns" => {
                let ns = normalise_namespace(&remap.to)?;
                self.namespace = Some(ns);
            }
            "__node" | "__name" => {
                check_base_name(&remap.to)?;
                self.node_name = Some(remap.to);
            }
            _ => self.remaps.push(remap),
        }
        Ok(())
    }

    /// The `-p` overrides that apply to the node `node_name` (base name) with fully qualified
    /// name `fqn`, in order.
    pub fn params_for<'a>(
        &'a self,
        node_name: &'a str,
        fqn: &'a str,
    ) -> impl Iterator<Item = &'a ParamOverride> + 'a {
        self.params.iter().filter(move |p| match &p.node {
            None => true,
            Some(n) => n == node_name || n == fqn,
        })
    }

    /// The remapping rules for the node `node_name` in namespace `namespace`, resolved.
    pub fn remapper(&self, namespace: &str, node_name: &str) -> Result<Remapper> {
        let fqn = fully_qualified(namespace, node_name);
        let mut rules = Vec::new();
        for r in &self.remaps {
            let applies = match &r.node {
                None => true,
                Some(n) => n == node_name || *n == fqn,
            };
            if applies {
                rules.push((
                    resolve_name(&r.from, namespace, node_name)?,
                    resolve_name(&r.to, namespace, node_name)?,
                ));
            }
        }
        Ok(Remapper {
            namespace: namespace.to_string(),
            node_name: node_name.to_string(),
            rules,
        })
    }
}

fn next_value<I: Iterator<Item = String>>(it: &mut I, flag: &str) -> Result<String> {
    it.next()
        .ok_or_else(|| NodeError::RosArgs(format!("`{flag}` needs a value")))
}

/// Splits `[node:]lhs:=rhs` (the node prefix ends at a single `:` before `:=`).
fn split_assignment(spec: &str) -> Result<(Option<String>, String, String)> {
    let (lhs, rhs) = spec
        .split_once(":=")
        .ok_or_else(|| NodeError::RosArgs(format!("`{spec}`: expected `name:=value`")))?;
    let (node, name) = match lhs.split_once(':') {
        Some((node, name)) if !node.is_empty() => (Some(node.to_string()), name.to_string()),
        _ => (None, lhs.to_string()),
    };
    if name.is_empty() {
        return Err(NodeError::RosArgs(format!("`{spec}`: empty name")));
    }
    Ok((node, name, rhs.to_string()))
}

/// Parses one `-p` argument, `[node:]name:=yaml_value`.
pub fn parse_param(spec: &str) -> Result<ParamOverride> {
    let (node, name, raw) = split_assignment(spec)?;
    if !name
        .chars()
        .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '.' || c == '/')
    {
        return Err(NodeError::RosArgs(format!(
            "-p {spec}: parameter names may contain only letters, digits, `_` and `.`"
        )));
    }
    let yaml: serde_yaml::Value = if raw.is_empty() {
        serde_yaml::Value::String(String::new())
    } else {
        serde_yaml::from_str(&raw).unwrap_or(serde_yaml::Value::String(raw.clone()))
    };
    let value =
        yaml_to_param(&yaml).map_err(|why| NodeError::RosArgs(format!("-p {spec}: {why}")))?;
    Ok(ParamOverride {
        node,
        name: name.replace('/', "."),
        value,
    })
}

/// Parses one `-r` argument, `[node:]from:=to`.
pub fn parse_remap(spec: &str) -> Result<Remap> {
    let (node, from, to) = split_assignment(spec)?;
    if to.is_empty() {
        return Err(NodeError::RosArgs(format!("-r {spec}: empty replacement")));
    }
    Ok(Remap { node, from, to })
}

/// Converts a YAML scalar or homogeneous sequence into a ROS 2 parameter value.
pub fn yaml_to_param(v: &serde_yaml::Value) -> std::result::Result<ParameterValue, String> {
    use serde_yaml::Value as Y;
    Ok(match v {
        Y::Null => ParameterValue::NotSet,
        Y::Bool(b) => ParameterValue::Boolean(*b),
        Y::Number(n) => {
            if let Some(i) = n.as_i64() {
                ParameterValue::Integer(i)
            } else if let Some(f) = n.as_f64() {
                ParameterValue::Double(f)
            } else {
                return Err(format!("number {n} out of range"));
            }
        }
        Y::String(s) => ParameterValue::String(s.clone()),
        Y::Sequence(items) => {
            if items.is_empty() {
                return Ok(ParameterValue::StringArray(Vec::new()));
            }
            if items.iter().all(|i| matches!(i, Y::Bool(_))) {
                ParameterValue::BooleanArray(items.iter().filter_map(Y::as_bool).collect())
            } else if items.iter().all(|i| i.as_i64().is_some()) {
                ParameterValue::IntegerArray(items.iter().filter_map(Y::as_i64).collect())
            } else if items.iter().all(|i| i.as_f64().is_some()) {
                ParameterValue::DoubleArray(items.iter().filter_map(Y::as_f64).collect())
            } else if items.iter().all(|i| i.is_string()) {
                ParameterValue::StringArray(
                    items
                        .iter()
                        .filter_map(|i| i.as_str().map(str::to_string))
                        .collect(),
                )
            } else {
                return Err("arrays must hold one type (bool, integer, double or string)".into());
            }
        }
        Y::Mapping(_) => return Err("a mapping is not a parameter value".into()),
        Y::Tagged(t) => return yaml_to_param(&t.value),
    })
}

/// Makes `ns` an absolute namespace without a trailing slash (`/` for the root).
pub fn normalise_namespace(ns: &str) -> Result<String> {
    let trimmed = ns.trim_end_matches('/');
    let abs = if trimmed.starts_with('/') {
        trimmed.to_string()
    } else {
        format!("/{trimmed}")
    };
    let abs = if abs.is_empty() { "/".to_string() } else { abs };
    for token in abs.split('/').skip(1) {
        if token.is_empty() && abs != "/" {
            return Err(NodeError::RosArgs(format!("namespace `{ns}`: empty token")));
        }
        if !token.is_empty() {
            check_token(token)
                .map_err(|why| NodeError::RosArgs(format!("namespace `{ns}`: {why}")))?;
        }
    }
    Ok(abs)
}

fn check_base_name(name: &str) -> Result<()> {
    check_token(name).map_err(|why| NodeError::RosArgs(format!("node name `{name}`: {why}")))
}

fn check_token(token: &str) -> std::result::Result<(), String> {
    let first = token.chars().next().ok_or("empty name")?;
    if first.is_ascii_digit() {
        return Err("must not start with a digit".into());
    }
    if !token.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
        return Err("only letters, digits and `_` are allowed".into());
    }
    if token.contains("__") {
        return Err("must not contain `__`".into());
    }
    Ok(())
}

/// The fully qualified name of a node (`/ns/name`, or `/name` in the root namespace).
pub fn fully_qualified(namespace: &str, node_name: &str) -> String {
    if namespace == "/" {
        format!("/{node_name}")
    } else {
        format!("{namespace}/{node_name}")
    }
}

/// Resolves a topic or service name as ROS 2 does: `/abs` stays, `~/x` becomes
/// `/ns/node/x`, `rel` becomes `/ns/rel`.
pub fn resolve_name(name: &str, namespace: &str, node_name: &str) -> Result<String> {
    let resolved = if name.starts_with('/') {
        name.to_string()
    } else if name == "~" {
        fully_qualified(namespace, node_name)
    } else if let Some(rest) = name.strip_prefix("~/") {
        format!("{}/{rest}", fully_qualified(namespace, node_name))
    } else if namespace == "/" {
        format!("/{name}")
    } else {
        format!("{namespace}/{name}")
    };
    if resolved.len() > 1 && resolved.ends_with('/') {
        return Err(NodeError::RosArgs(format!("name `{name}` ends with `/`")));
    }
    for token in resolved.split('/').skip(1) {
        check_token(token).map_err(|why| NodeError::RosArgs(format!("name `{name}`: {why}")))?;
    }
    Ok(resolved)
}

/// Resolves and remaps topic and service names for one node.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Remapper {
    namespace: String,
    node_name: String,
    rules: Vec<(String, String)>,
}

impl Remapper {
    /// A remapper with no rules, for the node `node_name` in `namespace`.
    pub fn identity(namespace: &str, node_name: &str) -> Remapper {
        Remapper {
            namespace: namespace.to_string(),
            node_name: node_name.to_string(),
            rules: Vec::new(),
        }
    }

    /// The node's namespace (absolute).
    pub fn namespace(&self) -> &str {
        &self.namespace
    }

    /// The node's base name.
    pub fn node_name(&self) -> &str {
        &self.node_name
    }

    /// Resolves `name` and applies the first matching remap rule (rcl semantics).
    pub fn resolve(&self, name: &str) -> Result<String> {
        let resolved = resolve_name(name, &self.namespace, &self.node_name)?;
        Ok(self
            .rules
            .iter()
            .find(|(from, _)| *from == resolved)
            .map(|(_, to)| to.clone())
            .unwrap_or(resolved))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(s: &str) -> Result<RosArgs> {
        RosArgs::parse(s.split_whitespace())
    }

    #[test]
    fn full_command_line() {
        let a = parse(
            "--seed 3 --ros-args --params-file a.yaml -p x:=1 --param y:=2.5 -r /a:=/b \
             --remap c:=d -r __ns:=/robot1 -r __node:=slip2 --params-file b.yaml -- tail",
        )
        .unwrap();
        assert_eq!(
            a.params_files,
            vec![PathBuf::from("a.yaml"), PathBuf::from("b.yaml")]
        );
        assert_eq!(a.params.len(), 2);
        assert_eq!(a.params[0].value, ParameterValue::Integer(1));
        assert_eq!(a.params[1].value, ParameterValue::Double(2.5));
        assert_eq!(a.remaps.len(), 2);
        assert_eq!(a.namespace.as_deref(), Some("/robot1"));
        assert_eq!(a.node_name.as_deref(), Some("slip2"));
        assert_eq!(a.unparsed, vec!["--seed", "3", "tail"]);
    }

    #[test]
    fn param_types_follow_yaml() {
        let v = |s: &str| parse_param(s).unwrap().value;
        assert_eq!(v("a:=true"), ParameterValue::Boolean(true));
        assert_eq!(v("a:=-7"), ParameterValue::Integer(-7));
        assert_eq!(v("a:=1e3"), ParameterValue::Double(1000.0));
        assert_eq!(v("a:=hello"), ParameterValue::String("hello".into()));
        assert_eq!(v("a:='42'"), ParameterValue::String("42".into()));
        assert_eq!(
            v("a:=/slipmap/costmap"),
            ParameterValue::String("/slipmap/costmap".into())
        );
        assert_eq!(v("a:=[1,2,3]"), ParameterValue::IntegerArray(vec![1, 2, 3]));
        assert_eq!(v("a:=[1.5,2]"), ParameterValue::DoubleArray(vec![1.5, 2.0]));
        assert_eq!(
            v("a:=[a,b]"),
            ParameterValue::StringArray(vec!["a".into(), "b".into()])
        );
        assert_eq!(v("a:="), ParameterValue::String(String::new()));
        assert!(parse_param("a:=[1,x]").is_err());
        assert!(parse_param("a:={b: 1}").is_err());
    }

    #[test]
    fn param_with_node_prefix_and_dots() {
        let p = parse_param("slipmap:topics.costmap:=/x").unwrap();
        assert_eq!(p.node.as_deref(), Some("slipmap"));
        assert_eq!(p.name, "topics.costmap");
        let a = parse("--ros-args -p other:k:=1 -p slipmap:k:=2 -p k:=3").unwrap();
        let mine: Vec<_> = a
            .params_for("slipmap", "/slipmap")
            .map(|p| p.value.clone())
            .collect();
        assert_eq!(
            mine,
            vec![ParameterValue::Integer(2), ParameterValue::Integer(3)]
        );
    }

    #[test]
    fn rejects_malformed_arguments() {
        assert!(parse("--ros-args -p").is_err());
        assert!(parse("--ros-args -p novalue").is_err());
        assert!(parse("--ros-args -p :=3").is_err());
        assert!(parse("--ros-args -p bad-name:=3").is_err());
        assert!(parse("--ros-args -r a:=").is_err());
        assert!(parse("--ros-args --params-file").is_err());
        assert!(parse("--ros-args --bogus").is_err());
        assert!(parse("--ros-args -r __ns:=/9bad").is_err());
        assert!(parse("--ros-args -r __node:=a/b").is_err());
        assert!(parse("--ros-args --log-level loud").is_err());
    }

    #[test]
    fn args_outside_ros_args_are_not_parsed() {
        let a = parse("-p x:=1 --ros-args -p y:=2 -- -p z:=3 --ros-args -p w:=4").unwrap();
        let names: Vec<_> = a.params.iter().map(|p| p.name.as_str()).collect();
        assert_eq!(names, vec!["y", "w"]);
        assert_eq!(a.unparsed, vec!["-p", "x:=1", "-p", "z:=3"]);
    }

    #[test]
    fn log_level_and_rosout_switches() {
        let a = parse("--ros-args --log-level DEBUG --disable-rosout-logs").unwrap();
        assert_eq!(a.log_level.as_deref(), Some("debug"));
        assert_eq!(a.rosout_logs, Some(false));
        let b = parse("--ros-args --log-level rcl:=warn --enable-rosout-logs").unwrap();
        assert_eq!(b.log_level.as_deref(), Some("warn"));
        assert_eq!(b.rosout_logs, Some(true));
    }

    #[test]
    fn bare_special_remaps_are_accepted() {
        let a = parse("--ros-args __ns:=robot __node:=n1").unwrap();
        assert_eq!(a.namespace.as_deref(), Some("/robot"));
        assert_eq!(a.node_name.as_deref(), Some("n1"));
    }

    #[test]
    fn namespaces_normalise() {
        assert_eq!(normalise_namespace("/").unwrap(), "/");
        assert_eq!(normalise_namespace("").unwrap(), "/");
        assert_eq!(normalise_namespace("a/b/").unwrap(), "/a/b");
        assert!(normalise_namespace("/a//b").is_err());
    }

    #[test]
    fn names_resolve_like_ros2() {
        assert_eq!(resolve_name("/x/y", "/ns", "n").unwrap(), "/x/y");
        assert_eq!(resolve_name("x", "/ns", "n").unwrap(), "/ns/x");
        assert_eq!(resolve_name("x", "/", "n").unwrap(), "/x");
        assert_eq!(
            resolve_name("~/save_model", "/", "slipmap").unwrap(),
            "/slipmap/save_model"
        );
        assert_eq!(
            resolve_name("~/save_model", "/r1", "slipmap").unwrap(),
            "/r1/slipmap/save_model"
        );
        assert!(resolve_name("x/", "/", "n").is_err());
        assert!(resolve_name("a//b", "/", "n").is_err());
        assert!(resolve_name("/1a", "/", "n").is_err());
    }

    #[test]
    fn remaps_apply_to_resolved_names() {
        let a = parse(
            "--ros-args -r /stereo/left/image_rect:=/cam/left -r odom:=/vo -r other:x:=/y \
             -r ~/costmap:=/cm",
        )
        .unwrap();
        let r = a.remapper("/robot", "slipmap").unwrap();
        assert_eq!(r.resolve("/stereo/left/image_rect").unwrap(), "/cam/left");
        assert_eq!(
            r.resolve("/stereo/right/image_rect").unwrap(),
            "/stereo/right/image_rect"
        );
        // `odom` resolves to /robot/odom on both sides of the rule.
        assert_eq!(r.resolve("odom").unwrap(), "/vo");
        assert_eq!(r.resolve("/odom").unwrap(), "/odom");
        // Rules for another node do not apply.
        assert_eq!(r.resolve("x").unwrap(), "/robot/x");
        assert_eq!(r.resolve("~/costmap").unwrap(), "/cm");
        assert_eq!(Remapper::identity("/", "n").resolve("a").unwrap(), "/a");
    }
}
