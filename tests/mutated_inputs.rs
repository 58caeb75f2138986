//! Mutated whole bags through `slipmap replay` and mutated sample tables through `slipmap train`
//! and `slipmap eval` (issue: reliability): every run must end with success or a clear error
//! (exit 1, an `error:` line), never a panic (exit 101), a signal or a hang (a time limit per
//! run). Mutants come from the fuzzing crate's deterministic mutator, so a failure names a seed
//! that reproduces it. `SLIPMAP_MUTATIONS` sets the number of bags and of tables (default 6
//! each, as CI runs it; the campaign in docs/reliability.md ran 200 + 200).

mod common;

#[path = "../crates/fuzzing/src/mutate.rs"]
#[allow(dead_code)]
mod mutate;

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::{shared_data, simulate, slipmap_bin, workspace_root};
use slipmap_bag::{BagReader, RawMessage};

const DEFAULT_MUTANTS: usize = 6;
/// A mutated 20 s tiny bag (one model trained) replays in about 2 s; a hang is far beyond this.
const RUN_LIMIT: Duration = Duration::from_secs(120);

fn mutants() -> usize {
    std::env::var("SLIPMAP_MUTATIONS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(DEFAULT_MUTANTS)
}

/// How one run ended.
#[derive(Debug, Default)]
struct Tally {
    ok: usize,
    clear_error: usize,
}

/// Runs `slipmap ARGS`, asserting it ends within [`RUN_LIMIT`] with exit 0, or exit 1 and an
/// `error:` line on stderr; `what` names the mutant in a failure.
fn run_checked(args: &[&std::ffi::OsStr], what: &str, tally: &mut Tally) {
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{what}: {e}"));
    let stderr_path = dir.path().join("stderr.txt");
    let stderr = std::fs::File::create(&stderr_path).unwrap_or_else(|e| panic!("{what}: {e}"));
    let mut child = Command::new(slipmap_bin())
        .args(args)
        .current_dir(workspace_root())
        .env("NO_COLOR", "1")
        .env("RUST_LOG", "warn")
        .stdout(Stdio::null())
        .stderr(Stdio::from(stderr))
        .spawn()
        .unwrap_or_else(|e| panic!("{what}: starting slipmap: {e}"));
    let start = Instant::now();
    let status = loop {
        if let Some(st) = child.try_wait().unwrap_or_else(|e| panic!("{what}: {e}")) {
            break st;
        }
        if start.elapsed() > RUN_LIMIT {
            let _ = child.kill();
            let _ = child.wait();
            panic!("{what}: still running after {RUN_LIMIT:?} (a hang)");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let text = std::fs::read_to_string(&stderr_path).unwrap_or_default();
    assert!(!text.contains("panicked"), "{what}: a panic: {text}");
    match status.code() {
        Some(0) => tally.ok += 1,
        Some(1) if text.contains("error: ") => {
            tally.clear_error += 1;
            let line = text
                .lines()
                .find(|l| l.contains("error: "))
                .unwrap_or_default();
            eprintln!("{what}: {}", line.chars().take(200).collect::<String>());
        }
        other => panic!("{what}: exit {other:?} (a signal when None): {text}"),
    }
}

#[test]
fn mutated_bags_replay_or_fail_with_a_clear_error() {
    if shared_data().is_none() {
        eprintln!("skipped: ../shared/data not found (the tiny world's textures)");
        return;
    }
    let dir = tempfile::tempdir().expect("tempdir");
    let seed_bag = dir.path().join("seed.mcap");
    // uncompressed, so that mutations reach message headers and CDR fields, not only a chunk
    simulate(
        "config/worlds/tiny.yaml",
        "20",
        &["--compression", "none"],
        &seed_bag,
    );
    let bytes = std::fs::read(&seed_bag).expect("seed bag");
    let messages: Vec<RawMessage> = BagReader::open(&seed_bag)
        .and_then(|r| r.messages(None)?.collect())
        .expect("seed bag messages");
    let mut tally = Tally::default();
    for m in 0..mutants() {
        let seed = 0xba6_0000 + m as u64;
        let mut rng = mutate::Rng::new(seed);
        let bag = dir.path().join(format!("mutant_{m}.mcap"));
        if m % 2 == 0 {
            // bytes of the file: records, chunk framing, headers, payloads
            let mutant = mutate::mutated(&bytes, &[], 32, &mut rng);
            std::fs::write(&bag, &mutant).expect("write mutant");
        } else {
            // messages of a well-formed bag: payloads, drops, repeats, stamps out of order
            mutated_messages(&messages, &bag, &mut rng);
        }
        let out = dir.path().join(format!("out_{m}"));
        run_checked(
            &[
                "replay".as_ref(),
                bag.as_os_str(),
                "--out".as_ref(),
                out.as_os_str(),
            ],
            &format!("replay of mutant bag seed {seed:#x}"),
            &mut tally,
        );
        let _ = std::fs::remove_dir_all(&out);
        let _ = std::fs::remove_file(&bag);
    }
    eprintln!(
        "{} mutated bags: {} replayed, {} clear errors",
        mutants(),
        tally.ok,
        tally.clear_error
    );
    assert_eq!(tally.ok + tally.clear_error, mutants());
}

/// Writes a bag of `messages` with some payloads mutated (about one non-image message in 8, one
/// image in 100), some dropped or repeated, and some stamped up to 2 s back (out of order).
fn mutated_messages(messages: &[RawMessage], path: &std::path::Path, rng: &mut mutate::Rng) {
    let mut w = common::bag_writer_for(path, messages);
    let image = |m: &RawMessage| m.type_name.contains("Image");
    for m in messages {
        let roll = rng.below(1000);
        if roll < 20 {
            continue;
        }
        let mut data = m.data.clone();
        let mutate_per_mille = if image(m) { 10 } else { 125 };
        if rng.below(1000) < mutate_per_mille {
            data = mutate::mutated(&data, &[], 6, rng);
        }
        let mut t = m.log_time_ns;
        if rng.below(1000) < 20 {
            t = t.saturating_sub(rng.below(2_000_000_000) as u64);
        }
        w.write_raw(&m.topic, t, &data).expect("write");
        if roll >= 990 {
            w.write_raw(&m.topic, t, &data).expect("write");
        }
    }
    w.finish().expect("finish mutant bag");
}

/// A mutant of a sample table by cells: numbers turned into NaN, infinities, huge, empty or
/// text values, a column made constant, or only the first few rows kept.
fn mutated_cells(text: &str, rng: &mut mutate::Rng) -> String {
    let mut rows: Vec<Vec<String>> = text
        .lines()
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect();
    let tokens = [
        "nan", "NaN", "inf", "-inf", "1e308", "-1e308", "1e-320", "0", "", "x", "-0",
    ];
    for _ in 0..1 + rng.below(6) {
        let (r, width) = (1 + rng.below(rows.len() - 1), rows[0].len());
        let c = rng.below(width);
        match rng.below(4) {
            0 | 1 => rows[r][c] = tokens[rng.below(tokens.len())].to_string(),
            2 => {
                let v = tokens[rng.below(tokens.len())].to_string();
                for row in rows.iter_mut().skip(1) {
                    if let Some(cell) = row.get_mut(c) {
                        cell.clone_from(&v);
                    }
                }
            }
            _ => rows.truncate(1 + rng.below(4)),
        }
        if rows.len() < 2 {
            break;
        }
    }
    rows.iter().map(|r| r.join(",") + "\n").collect()
}

#[test]
fn mutated_tables_train_and_eval_or_fail_with_a_clear_error() {
    let table = workspace_root().join("fuzz/corpus/sample_table/table1.csv");
    let bytes = std::fs::read(&table).unwrap_or_else(|e| panic!("{}: {e}", table.display()));
    let dir = tempfile::tempdir().expect("tempdir");
    let mut tally = Tally::default();
    for m in 0..mutants() {
        let seed = 0x7ab_0000 + m as u64;
        let mut rng = mutate::Rng::new(seed);
        let mutant = if m % 2 == 0 {
            mutate::mutated(&bytes, &[], 8, &mut rng)
        } else {
            mutated_cells(&String::from_utf8_lossy(&bytes), &mut rng).into_bytes()
        };
        let csv = dir.path().join(format!("mutant_{m}.csv"));
        std::fs::write(&csv, &mutant).expect("write mutant");
        let model = dir.path().join(format!("model_{m}.json"));
        let csv = csv.as_os_str();
        let what = format!("mutant table seed {seed:#x}");
        run_checked(
            &["train".as_ref(), csv, "--out".as_ref(), model.as_os_str()],
            &format!("train on {what}"),
            &mut tally,
        );
        run_checked(
            &["eval".as_ref(), csv, "--classes".as_ref(), "3".as_ref()],
            &format!("eval on {what}"),
            &mut tally,
        );
    }
    eprintln!(
        "{} mutated tables: {} runs succeeded, {} clear errors",
        mutants(),
        tally.ok,
        tally.clear_error
    );
    assert_eq!(tally.ok + tally.clear_error, 2 * mutants());
}

#[test]
fn the_mutator_changes_the_seed_bag_bytes() {
    // the test above would pass vacuously if mutants equalled their seed
    let input: Vec<u8> = (0..4096u32).map(|i| (i * 7) as u8).collect();
    let changed = (0..20)
        .filter(|&m| mutate::mutated(&input, &[], 32, &mut mutate::Rng::new(m)) != input)
        .count();
    assert!(changed >= 19, "{changed} of 20");
}
