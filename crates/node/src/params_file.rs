//! ROS 2 parameter files (`--params-file`): the YAML layout
//! `<node pattern>: { ros__parameters: { name: value, group: { name: value } } }`, node patterns
//! with `/**` and `*` wildcards, nested keys flattened with `.` (rclcpp semantics).

use std::path::Path;

use ros2_client::ParameterValue;

use crate::error::{NodeError, Result};
use crate::ros_args::yaml_to_param;

/// Reads the parameters of the node `fqn` (e.g. `/slipmap` or `/robot1/slipmap`) from a ROS 2
/// parameter file, in file order (later entries override earlier ones).
pub fn load_params_file(path: &Path, fqn: &str) -> Result<Vec<(String, ParameterValue)>> {
    let text = std::fs::read_to_string(path).map_err(|source| NodeError::Io {
        path: path.display().to_string(),
        source,
    })?;
    parse_params_yaml(&text, fqn).map_err(|source| NodeError::ParamsFile {
        path: path.display().to_string(),
        source,
    })
}

/// What is wrong in a parameter file.
#[derive(Debug, thiserror::Error)]
pub enum ParamsFileError {
    /// The text is not YAML (the parser error is the source).
    #[error("not valid YAML")]
    Yaml(#[from] serde_yaml::Error),
    /// YAML, but not the ROS 2 parameter-file layout.
    #[error("{0}")]
    Layout(String),
}

/// Parses parameter-file text for the node `fqn`; see [`load_params_file`].
pub fn parse_params_yaml(
    text: &str,
    fqn: &str,
) -> std::result::Result<Vec<(String, ParameterValue)>, ParamsFileError> {
    let doc: serde_yaml::Value = serde_yaml::from_str(text)?;
    let mut out = Vec::new();
    match &doc {
        serde_yaml::Value::Null => {}
        serde_yaml::Value::Mapping(_) => {
            walk_nodes(&doc, "", fqn, &mut out).map_err(ParamsFileError::Layout)?
        }
        _ => {
            return Err(ParamsFileError::Layout(
                "top level must be a mapping of node names".into(),
            ))
        }
    }
    Ok(out)
}

fn walk_nodes(
    v: &serde_yaml::Value,
    prefix: &str,
    fqn: &str,
    out: &mut Vec<(String, ParameterValue)>,
) -> std::result::Result<(), String> {
    let map = v
        .as_mapping()
        .ok_or_else(|| format!("`{prefix}`: expected a mapping"))?;
    for (k, child) in map {
        let key = k
            .as_str()
            .ok_or_else(|| format!("`{prefix}`: keys must be strings"))?;
        if key == "ros__parameters" {
            if node_pattern_matches(prefix, fqn) {
                flatten_params(child, "", out)?;
            }
            continue;
        }
        let path = if prefix.is_empty() {
            key.trim_matches('/').to_string()
        } else {
            format!("{prefix}/{}", key.trim_matches('/'))
        };
        walk_nodes(child, &path, fqn, out)?;
    }
    Ok(())
}

fn flatten_params(
    v: &serde_yaml::Value,
    prefix: &str,
    out: &mut Vec<(String, ParameterValue)>,
) -> std::result::Result<(), String> {
    let map = match v {
        serde_yaml::Value::Mapping(m) => m,
        serde_yaml::Value::Null => return Ok(()),
        _ => return Err(format!("ros__parameters{prefix}: expected a mapping")),
    };
    for (k, child) in map {
        let key = match k {
            serde_yaml::Value::String(s) => s.clone(),
            serde_yaml::Value::Number(n) => n.to_string(),
            serde_yaml::Value::Bool(b) => b.to_string(),
            _ => return Err(format!("ros__parameters{prefix}: keys must be scalars")),
        };
        let name = if prefix.is_empty() {
            key
        } else {
            format!("{prefix}.{key}")
        };
        if child.is_mapping() {
            flatten_params(child, &name, out)?;
        } else {
            let value = yaml_to_param(child).map_err(|why| format!("{name}: {why}"))?;
            out.push((name, value));
        }
    }
    Ok(())
}

/// True when a parameter-file node pattern (tokens separated by `/`, without the leading
/// slash; `*` matches one token, `**` any number) matches the fully qualified node name.
pub fn node_pattern_matches(pattern: &str, fqn: &str) -> bool {
    let pat: Vec<&str> = pattern
        .trim_matches('/')
        .split('/')
        .filter(|t| !t.is_empty())
        .collect();
    let name: Vec<&str> = fqn
        .trim_matches('/')
        .split('/')
        .filter(|t| !t.is_empty())
        .collect();
    glob_tokens(&pat, &name)
}

fn glob_tokens(pat: &[&str], name: &[&str]) -> bool {
    match pat.split_first() {
        None => name.is_empty(),
        Some((&"**", rest)) => (0..=name.len()).any(|skip| glob_tokens(rest, &name[skip..])),
        Some((p, rest)) => match name.split_first() {
            Some((n, name_rest)) => (*p == "*" || p == n) && glob_tokens(rest, name_rest),
            None => false,
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const FILE: &str = r#"
/**:
  ros__parameters:
    use_sim_time: false
    seed: 1
slipmap:
  ros__parameters:
    seed: 7
    topics:
      costmap: /slipmap/costmap2
    cell_m: 0.4
    basis: [u, u2]
other_node:
  ros__parameters:
    seed: 99
robot1:
  slipmap:
    ros__parameters:
      seed: 11
"#;

    #[test]
    fn selects_and_flattens_this_nodes_parameters() {
        let p = parse_params_yaml(FILE, "/slipmap").unwrap();
        assert_eq!(
            p,
            vec![
                ("use_sim_time".into(), ParameterValue::Boolean(false)),
                ("seed".into(), ParameterValue::Integer(1)),
                ("seed".into(), ParameterValue::Integer(7)),
                (
                    "topics.costmap".into(),
                    ParameterValue::String("/slipmap/costmap2".into())
                ),
                ("cell_m".into(), ParameterValue::Double(0.4)),
                (
                    "basis".into(),
                    ParameterValue::StringArray(vec!["u".into(), "u2".into()])
                ),
            ]
        );
    }

    #[test]
    fn namespaced_nodes_match_nested_and_wildcard_sections() {
        let p = parse_params_yaml(FILE, "/robot1/slipmap").unwrap();
        let seeds: Vec<_> = p
            .iter()
            .filter(|(n, _)| n == "seed")
            .map(|(_, v)| v.clone())
            .collect();
        assert_eq!(
            seeds,
            vec![ParameterValue::Integer(1), ParameterValue::Integer(11)]
        );
    }

    #[test]
    fn patterns() {
        assert!(node_pattern_matches("/**", "/a/b/c"));
        assert!(node_pattern_matches("**", "/a"));
        assert!(node_pattern_matches("/*/slipmap", "/r1/slipmap"));
        assert!(!node_pattern_matches("/*/slipmap", "/slipmap"));
        assert!(node_pattern_matches("/**/slipmap", "/slipmap"));
        assert!(node_pattern_matches("slipmap", "/slipmap"));
        assert!(!node_pattern_matches("slipmap", "/r1/slipmap"));
    }

    #[test]
    fn malformed_files_are_errors() {
        assert!(parse_params_yaml("- a\n- b\n", "/slipmap").is_err());
        assert!(parse_params_yaml("slipmap:\n  ros__parameters: 3\n", "/slipmap").is_err());
        assert!(parse_params_yaml("slipmap: [\n", "/slipmap").is_err());
        assert!(
            parse_params_yaml("slipmap:\n  ros__parameters:\n    a: [1, x]\n", "/slipmap").is_err()
        );
        assert_eq!(parse_params_yaml("", "/slipmap").unwrap(), vec![]);
    }

    #[test]
    fn a_bad_params_file_keeps_its_causes() {
        use std::error::Error;
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad.yaml");
        std::fs::write(&path, "slipmap:\n  ros__parameters: [\n").unwrap();
        let e = load_params_file(&path, "/slipmap").unwrap_err();
        assert!(matches!(e, NodeError::ParamsFile { .. }), "{e:?}");
        let inner = e.source().expect("the parse error is kept");
        assert!(inner.downcast_ref::<ParamsFileError>().is_some());
        let yaml = inner.source().expect("the YAML error is kept");
        assert!(yaml.downcast_ref::<serde_yaml::Error>().is_some());
        let chain = format!("{:#}", anyhow::Error::from(e));
        assert!(chain.starts_with("parameter file "), "{chain}");
        assert!(chain.contains(": not valid YAML: "), "{chain}");
        assert!(chain.contains("line "), "{chain}");
        // a layout error has no deeper cause
        std::fs::write(&path, "- a\n").unwrap();
        let e = load_params_file(&path, "/slipmap").unwrap_err();
        let inner = e.source().expect("the layout error is kept");
        assert!(inner.source().is_none());
        let missing = load_params_file(Path::new("/nonexistent/p.yaml"), "/slipmap");
        assert!(matches!(missing, Err(NodeError::Io { .. })));
    }
}
