//! `magsim inspect --log`: what a log holds (`estimator::log::inspect`) as TOML
//! comments, followed by a suggested input profile, so the output can be saved
//! and given to `--profile` as it is.

use anyhow::Result;
use estimator::log::inspect::{inspect, suggest_profile};

use crate::args::InspectArgs;

pub fn run(args: InspectArgs) -> Result<()> {
    let inspection = inspect(&args.log)?;
    let profile = suggest_profile(&inspection);
    if args.json {
        let value = serde_json::json!({
            "log": args.log.display().to_string(),
            "inspection": inspection,
            "suggested_profile": profile,
        });
        outln!("{}", serde_json::to_string_pretty(&value)?);
        return Ok(());
    }
    let opt = |v: Option<f64>, digits: usize| {
        v.map(|v| format!("{v:.digits$}"))
            .unwrap_or_else(|| "—".into())
    };
    outln!("# magsim inspect --log {}", args.log.display());
    if let Some(damage) = &inspection.damage {
        outln!("# damaged: {damage} (summarised up to it)");
    }
    outln!(
        "# {:<32} {:<40} {:>8} {:>9} {:>11} {:>11} {:>5} {:>9}  frames",
        "topic",
        "type",
        "messages",
        "rate Hz",
        "offset ms",
        "max ms",
        "gaps",
        "longest s"
    );
    for t in &inspection.topics {
        outln!(
            "# {:<32} {:<40} {:>8} {:>9} {:>11} {:>11} {:>5} {:>9}  {}",
            t.topic,
            t.schema,
            t.messages,
            opt(t.rate_hz, 2),
            opt(t.stamp_offset_ms_median, 3),
            opt(t.stamp_offset_ms_max, 3),
            t.gaps,
            opt(t.longest_gap_s, 3),
            t.frame_ids.iter().cloned().collect::<Vec<_>>().join(",")
        );
    }
    outln!(
        "# offset: log time − header stamp (median, largest); gaps: steps over {} median periods",
        estimator::log::inspect::GAP_PERIODS
    );
    if inspection.tf.is_empty() {
        outln!("# tf: none");
    }
    for e in &inspection.tf {
        outln!("# tf {}: {} → {}", e.topic, e.parent, e.child);
    }
    for (name, entries) in &inspection.metadata {
        let text: Vec<String> = entries.iter().map(|(k, v)| format!("{k}={v}")).collect();
        outln!("# metadata {name}: {}", text.join(" "));
    }
    outln!("#\n# Suggested input profile (--profile FILE); check the frames and units.");
    out!("{}", profile.to_text());
    Ok(())
}
