//! Generator of `src/generated.rs` from the `.msg`/`.srv` texts in the workspace `msgs/` folder.
//!
//! `cargo test -p slipmap-msgs --test codegen` fails when the checked-in file is stale;
//! `SLIPMAP_REGEN=1 cargo test -p slipmap-msgs --test codegen` rewrites it.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed unwrap is a failed test

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// One field of a message definition.
#[derive(Debug, Clone)]
struct Field {
    base: String,
    array: Array,
    string_capacity: usize,
    name: String,
    default: Option<String>,
    doc: Vec<String>,
}

#[derive(Debug, Clone, PartialEq)]
enum Array {
    None,
    Unbounded,
    Bounded(usize),
    Fixed(usize),
}

/// One constant of a message definition.
#[derive(Debug, Clone)]
struct Constant {
    base: String,
    name: String,
    value: String,
    doc: Vec<String>,
}

/// One message type (a .msg file or one half of a .srv file).
#[derive(Debug, Clone)]
struct MsgDef {
    package: String,
    /// "msg" or "srv".
    kind: String,
    name: String,
    text: String,
    doc: Vec<String>,
    fields: Vec<Field>,
    constants: Vec<Constant>,
}

impl MsgDef {
    fn type_name(&self) -> String {
        format!("{}/{}/{}", self.package, self.kind, self.name)
    }
    fn short_name(&self) -> String {
        format!("{}/{}", self.package, self.name)
    }
}

const PRIMITIVES: &[(&str, &str)] = &[
    ("bool", "bool"),
    ("byte", "u8"),
    ("char", "u8"),
    ("int8", "i8"),
    ("uint8", "u8"),
    ("int16", "i16"),
    ("uint16", "u16"),
    ("int32", "i32"),
    ("uint32", "u32"),
    ("int64", "i64"),
    ("uint64", "u64"),
    ("float32", "f32"),
    ("float64", "f64"),
    ("string", "std::string::String"),
];

const KEYWORDS: &[&str] = &[
    "as", "break", "const", "continue", "crate", "else", "enum", "extern", "false", "fn", "for",
    "if", "impl", "in", "let", "loop", "match", "mod", "move", "mut", "pub", "ref", "return",
    "self", "static", "struct", "super", "trait", "true", "type", "unsafe", "use", "where",
    "while", "async", "await", "dyn", "abstract", "become", "box", "do", "final", "macro",
    "override", "priv", "typeof", "unsized", "virtual", "yield", "try",
];

fn rust_primitive(base: &str) -> Option<&'static str> {
    PRIMITIVES.iter().find(|(r, _)| *r == base).map(|(_, t)| *t)
}

fn ident(name: &str) -> String {
    if KEYWORDS.contains(&name) {
        format!("r#{name}")
    } else {
        name.to_string()
    }
}

/// Splits `float64[36]` into (`float64`, Fixed(36), 0); resolves package-less names. The third
/// value is the bound of a bounded string (`string<=8`), else 0.
fn parse_type(raw: &str, package: &str) -> (String, Array, usize) {
    let (base, array) = match raw.find('[') {
        None => (raw.to_string(), Array::None),
        Some(i) => {
            let inner = raw[i + 1..].trim_end_matches(']');
            let array = if inner.is_empty() {
                Array::Unbounded
            } else if let Some(n) = inner.strip_prefix("<=") {
                Array::Bounded(n.parse::<usize>().expect("bounded array size"))
            } else {
                Array::Fixed(inner.parse().expect("fixed array size"))
            };
            (raw[..i].to_string(), array)
        }
    };
    // Bounded strings are plain strings on the wire (the bound only enters the type hash).
    let (base, string_capacity) = match base.split_once("<=") {
        Some((b, n)) => (b.to_string(), n.parse::<usize>().expect("string bound")),
        None => (base, 0),
    };
    let base = if rust_primitive(&base).is_some() || base.contains('/') {
        base
    } else if base == "Header" {
        "std_msgs/Header".to_string()
    } else {
        format!("{package}/{base}")
    };
    assert!(base != "wstring", "wstring is not supported");
    (base, array, string_capacity)
}

fn parse_section(package: &str, kind: &str, name: &str, text: &str) -> MsgDef {
    let mut fields = Vec::new();
    let mut constants = Vec::new();
    let mut pending_doc: Vec<String> = Vec::new();
    let mut file_doc: Option<Vec<String>> = None;
    let mut seen_statement = false;
    for line in text.lines() {
        let trimmed = line.trim();
        if trimmed.is_empty() {
            if !seen_statement && file_doc.is_none() && !pending_doc.is_empty() {
                file_doc = Some(std::mem::take(&mut pending_doc));
            }
            pending_doc.clear();
            continue;
        }
        let (code, comment) = match trimmed.find('#') {
            Some(i) => (trimmed[..i].trim(), Some(trimmed[i + 1..].trim())),
            None => (trimmed, None),
        };
        if code.is_empty() {
            let c = comment.unwrap_or("");
            if !c.chars().all(|ch| ch == '#') {
                pending_doc.push(c.trim_matches('#').trim().to_string());
            }
            continue;
        }
        let mut doc = std::mem::take(&mut pending_doc);
        if let Some(c) = comment {
            if !c.is_empty() {
                doc.push(c.to_string());
            }
        }
        seen_statement = true;
        let (raw_type, rest) = code.split_once(char::is_whitespace).expect("type and name");
        let rest = rest.trim();
        let (base, array, string_capacity) = parse_type(raw_type, package);
        if let Some((cname, value)) = rest.split_once('=') {
            assert_eq!(array, Array::None, "array constants are not supported");
            constants.push(Constant {
                base,
                name: cname.trim().to_string(),
                value: value.trim().to_string(),
                doc,
            });
        } else {
            let mut parts = rest.splitn(2, char::is_whitespace);
            let fname = parts.next().expect("field name").to_string();
            let default = parts.next().map(|d| d.trim().to_string());
            fields.push(Field {
                base,
                array,
                string_capacity,
                name: fname,
                default,
                doc,
            });
        }
    }
    if kind == "srv" && fields.is_empty() {
        // ROS 2 rosidl adds this member to empty structures; an empty struct would be 0 bytes.
        fields.push(Field {
            base: "uint8".into(),
            array: Array::None,
            string_capacity: 0,
            name: "structure_needs_at_least_one_member".into(),
            default: None,
            doc: vec!["Dummy member that ROS 2 adds to empty structures (always 0).".into()],
        });
    }
    let mut text = text.trim_end().to_string();
    text.push('\n');
    if kind == "srv" && fields.len() == 1 && fields[0].name == "structure_needs_at_least_one_member"
    {
        // Readers build the type from the schema text, so it must hold the dummy member too.
        text = "uint8 structure_needs_at_least_one_member\n".to_string();
    }
    MsgDef {
        package: package.to_string(),
        kind: kind.to_string(),
        name: name.to_string(),
        text,
        doc: file_doc.unwrap_or_default(),
        fields,
        constants,
    }
}

fn workspace_msgs_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../msgs")
}

fn load_all(dir: &Path) -> BTreeMap<String, MsgDef> {
    let mut defs = BTreeMap::new();
    let mut packages: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    packages.sort();
    for pkg_dir in packages.into_iter().filter(|p| p.is_dir()) {
        let package = pkg_dir.file_name().unwrap().to_string_lossy().to_string();
        for kind in ["msg", "srv"] {
            let kdir = pkg_dir.join(kind);
            if !kdir.is_dir() {
                continue;
            }
            let mut files: Vec<_> = std::fs::read_dir(&kdir)
                .unwrap()
                .map(|e| e.unwrap().path())
                .collect();
            files.sort();
            for f in files {
                if f.extension().and_then(|e| e.to_str()) != Some(kind) {
                    continue;
                }
                let name = f.file_stem().unwrap().to_string_lossy().to_string();
                let text = std::fs::read_to_string(&f).unwrap();
                if kind == "msg" {
                    let d = parse_section(&package, "msg", &name, &text);
                    defs.insert(d.short_name(), d);
                } else {
                    let mut req = String::new();
                    let mut resp = String::new();
                    let mut in_resp = false;
                    for line in text.lines() {
                        if line.trim() == "---" {
                            in_resp = true;
                            continue;
                        }
                        let target = if in_resp { &mut resp } else { &mut req };
                        target.push_str(line);
                        target.push('\n');
                    }
                    for (suffix, body) in [("Request", req), ("Response", resp)] {
                        let d = parse_section(&package, "srv", &format!("{name}_{suffix}"), &body);
                        defs.insert(d.short_name(), d);
                    }
                }
            }
        }
    }
    defs
}

/// The ros2msg schema text: own text, then each dependency once, depth first in field order.
fn schema_text(root: &MsgDef, defs: &BTreeMap<String, MsgDef>) -> String {
    fn visit(
        d: &MsgDef,
        defs: &BTreeMap<String, MsgDef>,
        seen: &mut BTreeSet<String>,
        out: &mut String,
    ) {
        for f in &d.fields {
            if rust_primitive(&f.base).is_some() || !seen.insert(f.base.clone()) {
                continue;
            }
            let dep = defs
                .get(&f.base)
                .unwrap_or_else(|| panic!("unknown type {}", f.base));
            out.push_str(&"=".repeat(80));
            out.push('\n');
            let _ = writeln!(out, "MSG: {}", dep.short_name());
            out.push_str(&dep.text);
            visit(dep, defs, seen, out);
        }
    }
    let mut out = root.text.clone();
    let mut seen = BTreeSet::new();
    visit(root, defs, &mut seen, &mut out);
    out
}

/// rosidl type id of a field (REP 2011 / type_description_interfaces FieldType).
fn type_id(f: &Field) -> (u8, String) {
    let (base_id, nested) = match f.base.as_str() {
        "int8" => (2, String::new()),
        "uint8" => (3, String::new()),
        "int16" => (4, String::new()),
        "uint16" => (5, String::new()),
        "int32" => (6, String::new()),
        "uint32" => (7, String::new()),
        "int64" => (8, String::new()),
        "uint64" => (9, String::new()),
        "float32" => (10, String::new()),
        "float64" => (11, String::new()),
        "char" => (13, String::new()),
        "bool" => (15, String::new()),
        "byte" => (16, String::new()),
        "string" if f.string_capacity > 0 => (21, String::new()),
        "string" => (17, String::new()),
        other => {
            let (pkg, name) = other.split_once('/').unwrap();
            (1, format!("{pkg}/msg/{name}"))
        }
    };
    let inc = match f.array {
        Array::None => 0,
        Array::Fixed(_) => 48,
        Array::Bounded(_) => 96,
        Array::Unbounded => 144,
    };
    (base_id + inc, nested)
}

/// RIHS01 type hash (REP 2011): sha256 of the JSON type description (Python `json.dumps` format).
fn type_hash(root: &MsgDef, defs: &BTreeMap<String, MsgDef>) -> String {
    fn describe(d: &MsgDef) -> String {
        let fields: Vec<String> = d
            .fields
            .iter()
            .map(|f| {
                let (tid, nested) = type_id(f);
                let capacity = match f.array {
                    Array::Fixed(n) | Array::Bounded(n) => n,
                    _ => 0,
                };
                format!(
                    "{{\"name\": \"{}\", \"type\": {{\"type_id\": {tid}, \"capacity\": {capacity}, \"string_capacity\": {}, \"nested_type_name\": \"{nested}\"}}}}",
                    f.name, f.string_capacity
                )
            })
            .collect();
        format!(
            "{{\"type_name\": \"{}\", \"fields\": [{}]}}",
            d.type_name(),
            fields.join(", ")
        )
    }
    fn collect<'a>(
        d: &'a MsgDef,
        defs: &'a BTreeMap<String, MsgDef>,
        out: &mut BTreeMap<String, &'a MsgDef>,
    ) {
        for f in &d.fields {
            if rust_primitive(&f.base).is_none() {
                let dep = &defs[&f.base];
                if out.insert(dep.type_name(), dep).is_none() {
                    collect(dep, defs, out);
                }
            }
        }
    }
    let mut refs = BTreeMap::new();
    collect(root, defs, &mut refs);
    refs.remove(&root.type_name());
    let json = format!(
        "{{\"type_description\": {}, \"referenced_type_descriptions\": [{}]}}",
        describe(root),
        refs.values()
            .map(|d| describe(d))
            .collect::<Vec<_>>()
            .join(", ")
    );
    let digest: String = sha256(json.as_bytes())
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect();
    format!("RIHS01_{digest}")
}

/// SHA-256 (FIPS 180-4), for the type hash only.
fn sha256(data: &[u8]) -> [u8; 32] {
    const K: [u32; 64] = [
        0x428a2f98, 0x71374491, 0xb5c0fbcf, 0xe9b5dba5, 0x3956c25b, 0x59f111f1, 0x923f82a4,
        0xab1c5ed5, 0xd807aa98, 0x12835b01, 0x243185be, 0x550c7dc3, 0x72be5d74, 0x80deb1fe,
        0x9bdc06a7, 0xc19bf174, 0xe49b69c1, 0xefbe4786, 0x0fc19dc6, 0x240ca1cc, 0x2de92c6f,
        0x4a7484aa, 0x5cb0a9dc, 0x76f988da, 0x983e5152, 0xa831c66d, 0xb00327c8, 0xbf597fc7,
        0xc6e00bf3, 0xd5a79147, 0x06ca6351, 0x14292967, 0x27b70a85, 0x2e1b2138, 0x4d2c6dfc,
        0x53380d13, 0x650a7354, 0x766a0abb, 0x81c2c92e, 0x92722c85, 0xa2bfe8a1, 0xa81a664b,
        0xc24b8b70, 0xc76c51a3, 0xd192e819, 0xd6990624, 0xf40e3585, 0x106aa070, 0x19a4c116,
        0x1e376c08, 0x2748774c, 0x34b0bcb5, 0x391c0cb3, 0x4ed8aa4a, 0x5b9cca4f, 0x682e6ff3,
        0x748f82ee, 0x78a5636f, 0x84c87814, 0x8cc70208, 0x90befffa, 0xa4506ceb, 0xbef9a3f7,
        0xc67178f2,
    ];
    let mut h: [u32; 8] = [
        0x6a09e667, 0xbb67ae85, 0x3c6ef372, 0xa54ff53a, 0x510e527f, 0x9b05688c, 0x1f83d9ab,
        0x5be0cd19,
    ];
    let mut msg = data.to_vec();
    msg.push(0x80);
    while msg.len() % 64 != 56 {
        msg.push(0);
    }
    msg.extend_from_slice(&((data.len() as u64) * 8).to_be_bytes());
    for block in msg.chunks(64) {
        let mut w = [0u32; 64];
        for i in 0..16 {
            w[i] = u32::from_be_bytes([
                block[4 * i],
                block[4 * i + 1],
                block[4 * i + 2],
                block[4 * i + 3],
            ]);
        }
        for i in 16..64 {
            let s0 = w[i - 15].rotate_right(7) ^ w[i - 15].rotate_right(18) ^ (w[i - 15] >> 3);
            let s1 = w[i - 2].rotate_right(17) ^ w[i - 2].rotate_right(19) ^ (w[i - 2] >> 10);
            w[i] = w[i - 16]
                .wrapping_add(s0)
                .wrapping_add(w[i - 7])
                .wrapping_add(s1);
        }
        let mut v = h;
        for i in 0..64 {
            let s1 = v[4].rotate_right(6) ^ v[4].rotate_right(11) ^ v[4].rotate_right(25);
            let ch = (v[4] & v[5]) ^ (!v[4] & v[6]);
            let t1 = v[7]
                .wrapping_add(s1)
                .wrapping_add(ch)
                .wrapping_add(K[i])
                .wrapping_add(w[i]);
            let s0 = v[0].rotate_right(2) ^ v[0].rotate_right(13) ^ v[0].rotate_right(22);
            let maj = (v[0] & v[1]) ^ (v[0] & v[2]) ^ (v[1] & v[2]);
            let t2 = s0.wrapping_add(maj);
            v = [
                t1.wrapping_add(t2),
                v[0],
                v[1],
                v[2],
                v[3].wrapping_add(t1),
                v[4],
                v[5],
                v[6],
            ];
        }
        for i in 0..8 {
            h[i] = h[i].wrapping_add(v[i]);
        }
    }
    let mut out = [0u8; 32];
    for i in 0..8 {
        out[4 * i..4 * i + 4].copy_from_slice(&h[i].to_be_bytes());
    }
    out
}

#[test]
fn sha256_matches_fips_examples() {
    let hex = |d: [u8; 32]| d.iter().map(|b| format!("{b:02x}")).collect::<String>();
    assert_eq!(
        hex(sha256(b"abc")),
        "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
    );
    assert_eq!(
        hex(sha256(
            b"abcdbcdecdefdefgefghfghighijhijkijkljklmklmnlmnomnopnopq"
        )),
        "248d6a61d20638b8e5c026930c3e6039a33ce45964ff2167f6ecedd419db06c1"
    );
    assert_eq!(
        hex(sha256(b"")),
        "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855"
    );
}

fn rust_base(base: &str) -> String {
    match rust_primitive(base) {
        Some(t) => t.to_string(),
        None => {
            let (pkg, name) = base.split_once('/').unwrap();
            format!("crate::{pkg}::{name}")
        }
    }
}

fn rust_type(f: &Field) -> String {
    let b = rust_base(&f.base);
    match f.array {
        Array::None => b,
        Array::Unbounded | Array::Bounded(_) => format!("Vec<{b}>"),
        Array::Fixed(n) => format!("[{b}; {n}]"),
    }
}

fn literal(base: &str, value: &str) -> String {
    match base {
        "float32" | "float64" => {
            let v: f64 = value.parse().expect("float default");
            let suffix = if base == "float32" { "f32" } else { "f64" };
            format!("{v:?}_{suffix}")
        }
        "bool" => match value.to_ascii_lowercase().as_str() {
            "true" | "1" => "true".into(),
            _ => "false".into(),
        },
        "string" => {
            let v = value.trim_matches(|c| c == '"' || c == '\'');
            format!("{v:?}")
        }
        _ => {
            let v: i128 = value.parse().expect("integer value");
            format!("{v}_{}", rust_primitive(base).unwrap())
        }
    }
}

fn default_expr(f: &Field) -> String {
    if let Some(d) = &f.default {
        assert_eq!(f.array, Array::None, "array defaults are not supported");
        let lit = literal(&f.base, d);
        return if f.base == "string" {
            format!("std::string::String::from({lit})")
        } else {
            lit
        };
    }
    match f.array {
        Array::Fixed(n) => match rust_primitive(&f.base) {
            Some("std::string::String") | None => {
                "std::array::from_fn(|_| Default::default())".into()
            }
            Some(_) => format!("[Default::default(); {n}]"),
        },
        _ => "Default::default()".into(),
    }
}

fn doc_lines(out: &mut String, indent: &str, lines: &[String]) {
    for l in lines {
        let _ = writeln!(out, "{indent}#[doc = {:?}]", format!(" {l}"));
    }
}

fn generate(defs: &BTreeMap<String, MsgDef>) -> String {
    let mut out = String::new();
    out.push_str(
        "// @generated by crates/msgs/tests/codegen.rs from the workspace msgs/ folder.\n\
         // Do not edit: run `SLIPMAP_REGEN=1 cargo test -p slipmap-msgs --test codegen`.\n\n\
         #![allow(clippy::derivable_impls)]\n\
         // Docs are the ROS .msg comments verbatim ([m], URLs, HTML).\n\
         #![allow(rustdoc::broken_intra_doc_links, rustdoc::bare_urls, rustdoc::invalid_html_tags)]\n\n",
    );
    let mut by_pkg: BTreeMap<&str, Vec<&MsgDef>> = BTreeMap::new();
    for d in defs.values() {
        by_pkg.entry(d.package.as_str()).or_default().push(d);
    }
    for (pkg, list) in &by_pkg {
        let _ = writeln!(out, "/// Types of the ROS 2 package `{pkg}`.");
        let _ = writeln!(out, "pub mod {pkg} {{");
        for d in list {
            let tn = d.type_name();
            out.push('\n');
            let mut docs = vec![format!("`{tn}`.")];
            if !d.doc.is_empty() {
                docs.push(String::new());
                docs.extend(d.doc.iter().cloned());
            }
            doc_lines(&mut out, "    ", &docs);
            if d.name.contains('_') {
                out.push_str("    #[allow(non_camel_case_types)]\n");
            }
            out.push_str(
                "    #[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]\n",
            );
            let _ = writeln!(out, "    pub struct {} {{", d.name);
            for f in &d.fields {
                let mut docs = vec![format!(
                    "`{}{} {}`{}",
                    f.base,
                    match f.array {
                        Array::None => String::new(),
                        Array::Unbounded => "[]".into(),
                        Array::Bounded(n) => format!("[<={n}]"),
                        Array::Fixed(n) => format!("[{n}]"),
                    },
                    f.name,
                    if f.doc.is_empty() { "." } else { ":" }
                )];
                docs.extend(f.doc.iter().cloned());
                doc_lines(&mut out, "        ", &docs);
                let is_bytes = matches!(f.base.as_str(), "uint8" | "byte" | "char")
                    && matches!(f.array, Array::Unbounded | Array::Bounded(_));
                if is_bytes {
                    out.push_str("        #[serde(with = \"serde_bytes\")]\n");
                }
                if let Array::Fixed(n) = f.array {
                    if n > 32 {
                        out.push_str("        #[serde(with = \"serde_big_array::BigArray\")]\n");
                    }
                }
                let _ = writeln!(out, "        pub {}: {},", ident(&f.name), rust_type(f));
            }
            out.push_str("    }\n\n");
            if !d.constants.is_empty() {
                let _ = writeln!(out, "    impl {} {{", d.name);
                for c in &d.constants {
                    let mut docs = vec![format!("Constant `{} {}={}`.", c.base, c.name, c.value)];
                    docs.extend(c.doc.iter().cloned());
                    doc_lines(&mut out, "        ", &docs);
                    let ty = match rust_primitive(&c.base) {
                        Some("std::string::String") => "&'static str",
                        Some(t) => t,
                        None => panic!("constant of non-primitive type"),
                    };
                    let _ = writeln!(
                        out,
                        "        pub const {}: {} = {};",
                        c.name,
                        ty,
                        literal(&c.base, &c.value)
                    );
                }
                out.push_str("    }\n\n");
            }
            let _ = writeln!(out, "    impl Default for {} {{", d.name);
            out.push_str("        fn default() -> Self {\n            Self {\n");
            for f in &d.fields {
                let _ = writeln!(
                    out,
                    "                {}: {},",
                    ident(&f.name),
                    default_expr(f)
                );
            }
            out.push_str("            }\n        }\n    }\n\n");
            let _ = writeln!(out, "    impl crate::RosMessage for {} {{", d.name);
            let _ = writeln!(out, "        const TYPE_NAME: &'static str = {tn:?};");
            let _ = writeln!(
                out,
                "        const SCHEMA_TEXT: &'static str = {:?};",
                schema_text(d, defs)
            );
            let _ = writeln!(
                out,
                "        const TYPE_HASH: &'static str = {:?};",
                type_hash(d, defs)
            );
            out.push_str("    }\n\n");
            out.push_str("    #[cfg(feature = \"ros2\")]\n");
            let _ = writeln!(out, "    impl ros2_client::Message for {} {{}}", d.name);
        }
        out.push_str("}\n\n");
    }
    out.push_str(
        "/// Every generated message type: (ROS 2 type name, full ros2msg schema text).\n",
    );
    out.push_str("pub const ALL_TYPES: &[(&str, &str)] = &[\n");
    for d in defs.values() {
        let _ = writeln!(
            out,
            "    (<{pkg}::{n} as crate::RosMessage>::TYPE_NAME, <{pkg}::{n} as crate::RosMessage>::SCHEMA_TEXT),",
            pkg = d.package,
            n = d.name
        );
    }
    out.push_str("];\n\n");
    out.push_str(
        "/// Calls `$m!(path::Type)` once for every generated message type (for tests and registries).\n\
         #[macro_export]\nmacro_rules! for_each_message_type {\n    ($m:ident) => {\n",
    );
    for d in defs.values() {
        let _ = writeln!(out, "        $m!($crate::{}::{});", d.package, d.name);
    }
    out.push_str("    };\n}\n");
    out
}

fn generated_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("src/generated.rs")
}

#[test]
fn generated_code_is_fresh() {
    let defs = load_all(&workspace_msgs_dir());
    assert!(
        defs.len() >= 40,
        "expected all message types, found {}",
        defs.len()
    );
    let code = generate(&defs);
    let path = generated_path();
    if std::env::var("SLIPMAP_REGEN").is_ok_and(|v| v == "1") {
        std::fs::write(&path, &code).unwrap();
        let status = std::process::Command::new("rustfmt")
            .args(["--edition", "2021"])
            .arg(&path)
            .status()
            .unwrap();
        assert!(status.success());
        eprintln!("regenerated {}", path.display());
        return;
    }
    // Compare after formatting the fresh code the same way the checked-in file was formatted.
    let tmp = std::env::temp_dir().join(format!("slipmap_generated_{}.rs", std::process::id()));
    std::fs::write(&tmp, &code).unwrap();
    let status = std::process::Command::new("rustfmt")
        .args(["--edition", "2021"])
        .arg(&tmp)
        .status()
        .unwrap();
    assert!(status.success());
    let fresh = std::fs::read_to_string(&tmp).unwrap();
    let _ = std::fs::remove_file(&tmp);
    let current = std::fs::read_to_string(&path).unwrap_or_default();
    assert!(
        fresh == current,
        "src/generated.rs is stale: run `SLIPMAP_REGEN=1 cargo test -p slipmap-msgs --test codegen`"
    );
}

#[test]
fn parser_handles_arrays_defaults_constants_and_services() {
    let d = parse_section(
        "p",
        "msg",
        "T",
        "# doc\n\nbyte OK=0\nfloat64[36] c # cov\nuint8[] data\nstring<=8[<=3] s\nfloat64 w 1\nOther o\nHeader h\n",
    );
    assert_eq!(d.doc, vec!["doc".to_string()]);
    assert_eq!(d.constants.len(), 1);
    assert_eq!(d.constants[0].value, "0");
    assert_eq!(d.fields.len(), 6);
    assert_eq!(d.fields[0].array, Array::Fixed(36));
    assert_eq!(d.fields[0].doc, vec!["cov".to_string()]);
    assert_eq!(d.fields[1].array, Array::Unbounded);
    assert_eq!(d.fields[2].base, "string");
    assert_eq!(d.fields[2].array, Array::Bounded(3));
    assert_eq!(d.fields[2].string_capacity, 8);
    assert_eq!(d.fields[3].default.as_deref(), Some("1"));
    assert_eq!(d.fields[4].base, "p/Other");
    assert_eq!(d.fields[5].base, "std_msgs/Header");
    let empty = parse_section("std_srvs", "srv", "Trigger_Request", "\n");
    assert_eq!(empty.fields.len(), 1);
    assert_eq!(empty.fields[0].name, "structure_needs_at_least_one_member");
}
