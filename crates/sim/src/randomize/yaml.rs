//! A compact yaml emitter for drawn worlds: block mappings at the top, flow style (`[..]`,
//! `{..}`) for small collections (points, polygons, hills, patches), null fields left out
//! (every optional field of the world yaml defaults to none). serde_yaml parses the text back
//! to the same values; scalars use serde_yaml's own formatting (shortest round-trip floats).

use serde_yaml::Value;

/// Longest flow text for a mapping value / a sequence item.
const FLOW_MAX: usize = 110;
const FLOW_ITEM_MAX: usize = 2000;

fn scalar(v: &Value) -> Option<String> {
    match v {
        Value::Null => Some("null".into()),
        Value::Bool(b) => Some(b.to_string()),
        Value::Number(n) => Some(n.to_string()),
        Value::String(_) => serde_yaml::to_string(v)
            .ok()
            .map(|s| s.trim_end().to_string()),
        _ => None,
    }
}

fn flow(v: &Value) -> Option<String> {
    match v {
        Value::Sequence(items) => {
            let parts: Option<Vec<String>> = items.iter().map(flow).collect();
            Some(format!("[{}]", parts?.join(", ")))
        }
        Value::Mapping(m) => {
            let mut parts = Vec::new();
            for (k, val) in m {
                if val.is_null() {
                    continue;
                }
                parts.push(format!("{}: {}", scalar(k)?, flow(val)?));
            }
            Some(format!("{{{}}}", parts.join(", ")))
        }
        Value::Tagged(_) => None,
        _ => scalar(v),
    }
}

fn block(v: &Value, indent: usize, out: &mut String) {
    let pad = " ".repeat(indent);
    match v {
        Value::Mapping(m) => {
            for (k, val) in m {
                if val.is_null() {
                    continue;
                }
                let key = scalar(k).unwrap_or_default();
                match flow(val).filter(|f| f.len() <= FLOW_MAX || !is_collection(val)) {
                    Some(f) if !is_big(val) => out.push_str(&format!("{pad}{key}: {f}\n")),
                    _ => {
                        out.push_str(&format!("{pad}{key}:\n"));
                        block(val, indent + 2, out);
                    }
                }
            }
        }
        Value::Sequence(items) => {
            for item in items {
                match flow(item).filter(|f| f.len() <= FLOW_ITEM_MAX) {
                    Some(f) => out.push_str(&format!("{pad}- {f}\n")),
                    None => {
                        let mut inner = String::new();
                        block(item, indent + 2, &mut inner);
                        out.push_str(&format!("{pad}- {}\n", inner.trim_start()));
                        out.truncate(out.trim_end_matches('\n').len());
                        out.push('\n');
                    }
                }
            }
        }
        other => out.push_str(&format!("{pad}{}\n", flow(other).unwrap_or_default())),
    }
}

fn is_collection(v: &Value) -> bool {
    matches!(v, Value::Sequence(_) | Value::Mapping(_))
}

/// Mappings holding mappings or lists of collections stay in block style at any length.
fn is_big(v: &Value) -> bool {
    match v {
        Value::Mapping(m) => m.iter().any(|(_, x)| match x {
            Value::Mapping(_) => true,
            Value::Sequence(s) => s.iter().any(|i| matches!(i, Value::Mapping(_))),
            _ => false,
        }),
        Value::Sequence(s) => s.iter().any(|i| matches!(i, Value::Mapping(_))),
        _ => false,
    }
}

/// The compact yaml text of a serialisable value.
pub fn to_compact_yaml<T: serde::Serialize>(v: &T) -> Result<String, serde_yaml::Error> {
    let value = serde_yaml::to_value(v)?;
    let mut out = String::new();
    block(&value, 0, &mut out);
    Ok(out)
}
