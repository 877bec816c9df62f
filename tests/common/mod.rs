//! Shared by the closed-loop tests: generate runs into a temporary folder and read
//! logs back with the mcap crate and the log contract's types.

#![allow(dead_code)]

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use magsim_msgs as msgs;
use sim::run::{RunConfig, RunSummary};

/// `MAGSIM_SKIP_PYTHON` is set: the tests that need the Python tools skip (and say
/// so); without it they require them (`pip install -r tests/python/requirements.txt`).
pub fn python_skipped() -> bool {
    let skipped = std::env::var_os("MAGSIM_SKIP_PYTHON").is_some();
    if skipped {
        eprintln!("MAGSIM_SKIP_PYTHON set: skipped");
    }
    skipped
}

/// Run the magsim program: (success, stdout, stderr).
pub fn magsim(args: &[&str]) -> (bool, String, String) {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_magsim"))
        .args(args)
        .output()
        .expect("magsim runs");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into(),
        String::from_utf8_lossy(&out.stderr).into(),
    )
}

/// `magsim generate --world WORLD --duration 1 --out OUT`, which must be refused
/// with one line and write nothing: that line.
pub fn refused_world(world: &Path, out: &Path) -> String {
    let (ok, _, err) = magsim(&[
        "generate",
        "--world",
        world.to_str().unwrap(),
        "--duration",
        "1",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!ok, "{} was accepted", world.display());
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(!out.exists(), "{} written", out.display());
    err
}

/// `magsim score --log LOG --estimate ESTIMATE --json EXTRA...`, which must
/// succeed: its JSON.
pub fn score_json(log: &Path, estimate: &Path, extra: &[&str]) -> serde_json::Value {
    let mut args = vec![
        "score",
        "--log",
        log.to_str().unwrap(),
        "--estimate",
        estimate.to_str().unwrap(),
        "--json",
    ];
    args.extend_from_slice(extra);
    let (ok, out, err) = magsim(&args);
    assert!(
        ok && !err.contains("panicked"),
        "magsim {}: {err}",
        args.join(" ")
    );
    serde_json::from_str(&out).expect("score JSON")
}

/// Generate a warehouse run into `dir/name`.
pub fn generate(dir: &Path, name: &str, config: &RunConfig) -> (PathBuf, RunSummary) {
    let out = dir.join(name);
    let summary = lab::recipe::Scene::warehouse()
        .generate(config, &out)
        .expect("generation succeeds");
    (out, summary)
}

/// Every message of a log, by topic: (log time ns, schema name, payload).
pub struct Log {
    pub topics: BTreeMap<String, Vec<(u64, String, Vec<u8>)>>,
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    pub attachments: BTreeMap<String, Vec<u8>>,
}

pub fn read_log(path: &Path) -> Log {
    let bytes = std::fs::read(path).expect("log readable");
    let mut topics: BTreeMap<String, Vec<(u64, String, Vec<u8>)>> = BTreeMap::new();
    for message in mcap::MessageStream::new(&bytes).expect("valid MCAP") {
        let message = message.expect("message decodes");
        let schema = message
            .channel
            .schema
            .as_ref()
            .map(|s| s.name.clone())
            .unwrap_or_default();
        assert_eq!(message.channel.message_encoding, "cdr");
        topics
            .entry(message.channel.topic.clone())
            .or_default()
            .push((message.log_time, schema, message.data.into_owned()));
    }
    let summary = mcap::Summary::read(&bytes)
        .expect("summary")
        .expect("has a summary");
    let mut metadata = BTreeMap::new();
    for index in &summary.metadata_indexes {
        let m = mcap::read::metadata(&bytes, index).expect("metadata");
        metadata.insert(m.name.clone(), m.metadata.clone());
    }
    let mut attachments = BTreeMap::new();
    for index in &summary.attachment_indexes {
        let a = mcap::read::attachment(&bytes, index).expect("attachment");
        attachments.insert(a.name.clone(), a.data.into_owned());
    }
    Log {
        topics,
        metadata,
        attachments,
    }
}

pub fn decode_all<M: msgs::RosMessage>(log: &Log, topic: &str) -> Vec<(u64, M)> {
    log.topics
        .get(topic)
        .unwrap_or_else(|| panic!("topic {topic} present"))
        .iter()
        .map(|(t, schema, data)| {
            assert_eq!(
                schema,
                M::SCHEMA.name,
                "{topic} has type {}",
                M::SCHEMA.name
            );
            (
                *t,
                msgs::decode::<M>(data).unwrap_or_else(|e| panic!("{topic}: {e}")),
            )
        })
        .collect()
}

pub fn vec3(v: &msgs::Vector3) -> nalgebra::Vector3<f64> {
    nalgebra::Vector3::new(v.x, v.y, v.z)
}
