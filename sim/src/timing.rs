//! Recorder timing: a run's log rewritten the way a recorder on a real robot
//! writes its bag (`magsim generate --timing recorder|FILE`).
//!
//! An ideal log has every message of a step at one instant, log time = stamp. A
//! recorder logs each message when it receives it, so:
//!
//! - every message's log time is its stamp plus a delivery latency drawn
//!   uniformly from `[latency_min_ms, latency_max_ms]`;
//! - sensor `i`'s stamps run `i × sensor_skew_ms` behind sensor 0's plus a
//!   Gaussian jitter of σ `stamp_jitter_ms` (sensors read in sequence on one bus,
//!   each stamped by the driver). The value is the one sampled at the step's
//!   instant: the offset is a clock offset, and what it leaves in the data is
//!   offset × speed (0.5 ms × 7 sensors at 1 m/s: 3.5 mm), below the estimators'
//!   error. Re-sampling the field at each sensor's own instant is not modelled;
//! - a fraction `drop_fraction` of the readings (`/mag/<i>`) and of the odometry
//!   messages never arrives;
//! - odometry is published at its own rate and phase (`odom_rate_hz`,
//!   `odom_phase_ms`): the wheel-odometry pose is interpolated (linear in position,
//!   slerp in rotation) from the ideal 50 Hz samples to those instants — the
//!   integrator's pose between its updates — with the twist of the sample before.
//!
//! Everything else (`/tf_static`, `/truth/calibration`, the metadata and the
//! attachments) is copied; ground truth keeps its stamps and gets a latency. The
//! draws come from their own ChaCha8 stream ([`TIMING_STREAM`]) of the run's seed,
//! so the ideal log's bytes, which use the seed's stream 0, do not change.

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::path::Path;

use nalgebra::{Isometry3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use magsim_msgs as msgs;
use msgs::topics;

use crate::error::{Error, Result};

/// The ChaCha8 stream of the run's seed the timing draws come from ("time").
pub const TIMING_STREAM: u64 = 0x7469_6d65;

/// How a run's messages are timed.
#[derive(Clone, Debug, PartialEq)]
pub enum Timing {
    /// Every message of a step at the step's instant, log time = stamp.
    Ideal,
    Recorder(RecorderTiming),
}

impl Timing {
    /// `ideal`, `recorder` (the documented defaults) or a TOML file of
    /// [`RecorderTiming`] fields (the rest keep their defaults).
    pub fn parse(arg: &str) -> Result<Self> {
        match arg {
            "ideal" => Ok(Timing::Ideal),
            "recorder" => Ok(Timing::Recorder(RecorderTiming::default())),
            path => {
                let path = Path::new(path);
                let text = std::fs::read_to_string(path).map_err(|e| Error::Invalid {
                    what: format!(
                        "--timing {}: not ideal, recorder or a readable TOML file ({e})",
                        path.display()
                    ),
                })?;
                let timing: RecorderTiming = toml::from_str(&text).map_err(|e| Error::Invalid {
                    what: format!("{}: {}", path.display(), e.message()),
                })?;
                timing.check().map_err(|what| Error::Invalid {
                    what: format!("{}: {what}", path.display()),
                })?;
                Ok(Timing::Recorder(timing))
            }
        }
    }
}

/// The recorder's parameters. Defaults: what the issue measured a recorder doing
/// (0–3 ms latency, 0.5 ms between sensors on a bus, 1 % drops), a jitter of a
/// tenth of the skew, and odometry at the simulator's 50 Hz with a 7 ms phase (not
/// a multiple of the 10 ms reading period, so its instants never meet the
/// readings', as with two free-running clocks).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RecorderTiming {
    pub latency_min_ms: f64,
    pub latency_max_ms: f64,
    pub sensor_skew_ms: f64,
    pub stamp_jitter_ms: f64,
    pub drop_fraction: f64,
    pub odom_rate_hz: f64,
    pub odom_phase_ms: f64,
}

impl Default for RecorderTiming {
    fn default() -> Self {
        Self {
            latency_min_ms: 0.0,
            latency_max_ms: 3.0,
            sensor_skew_ms: 0.5,
            stamp_jitter_ms: 0.05,
            drop_fraction: 0.01,
            odom_rate_hz: 50.0,
            odom_phase_ms: 7.0,
        }
    }
}

impl RecorderTiming {
    fn check(&self) -> std::result::Result<(), String> {
        let ms = [
            ("latency_min_ms", self.latency_min_ms),
            ("latency_max_ms", self.latency_max_ms),
            ("sensor_skew_ms", self.sensor_skew_ms),
            ("stamp_jitter_ms", self.stamp_jitter_ms),
            ("odom_phase_ms", self.odom_phase_ms),
        ];
        if let Some((name, v)) = ms.iter().find(|(_, v)| !(v.is_finite() && *v >= 0.0)) {
            return Err(format!("{name} must be finite and ≥ 0, got {v}"));
        }
        if self.latency_max_ms < self.latency_min_ms {
            return Err("latency_max_ms must be ≥ latency_min_ms".into());
        }
        if !(0.0..1.0).contains(&self.drop_fraction) {
            return Err(format!(
                "drop_fraction must be in [0, 1), got {}",
                self.drop_fraction
            ));
        }
        if !(self.odom_rate_hz.is_finite() && self.odom_rate_hz > 0.0) {
            return Err(format!(
                "odom_rate_hz must be > 0, got {}",
                self.odom_rate_hz
            ));
        }
        Ok(())
    }

    /// The parameters as a metadata record's entries.
    fn entries(&self, seed: u64) -> BTreeMap<String, String> {
        let value = toml::Value::try_from(self).expect("plain numbers serialise");
        let mut entries: BTreeMap<String, String> = value
            .as_table()
            .expect("a struct is a table")
            .iter()
            .map(|(k, v)| (k.clone(), v.to_string()))
            .collect();
        entries.insert("seed".into(), seed.to_string());
        entries.insert("stream".into(), TIMING_STREAM.to_string());
        entries
    }
}

/// Name of the metadata record a retimed log carries.
pub const METADATA_NAME: &str = "magsim_timing";

/// What a rewrite did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RetimeSummary {
    pub messages: u64,
    pub dropped_readings: u64,
    pub dropped_odometry: u64,
}

/// One message of the output, before sorting by log time.
struct Out<'a> {
    log_time: u64,
    channel: u16,
    data: Cow<'a, [u8]>,
}

/// Rewrite the ideal log `input` into `output` with `timing`, seeded by `seed`.
pub fn retime(
    input: &Path,
    output: &Path,
    timing: &RecorderTiming,
    seed: u64,
) -> Result<RetimeSummary> {
    timing.check().map_err(|what| Error::Invalid { what })?;
    let log_error = |message: String| Error::Invalid {
        what: format!("{}: {message}", input.display()),
    };
    let bytes = std::fs::read(input).map_err(|source| Error::Io {
        path: input.into(),
        source,
    })?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(TIMING_STREAM);
    let jitter = Normal::new(0.0, timing.stamp_jitter_ms * 1e6).expect("checked ≥ 0");
    let ms = |v: f64| (v * 1e6).round() as u64;
    let (lat_min, lat_max) = (ms(timing.latency_min_ms), ms(timing.latency_max_ms));
    let latency = |rng: &mut rand_chacha::ChaCha8Rng| rng.random_range(lat_min..=lat_max);

    let mut schemas: Vec<(u16, String, String, Vec<u8>)> = Vec::new();
    let mut channels: BTreeMap<u16, mcap::records::Channel> = BTreeMap::new();
    let mut attachments = Vec::new();
    let mut metadata = Vec::new();
    let mut out: Vec<Out> = Vec::new();
    let mut odometry: Vec<(u64, msgs::Odometry)> = Vec::new();
    let mut odom_channel = None;
    let mut summary = RetimeSummary::default();
    let records = mcap::read::ChunkFlattener::new(&bytes).map_err(|e| log_error(e.to_string()))?;
    for record in records {
        match record.map_err(|e| log_error(e.to_string()))? {
            mcap::records::Record::Schema { header, data } => {
                schemas.push((header.id, header.name, header.encoding, data.into_owned()))
            }
            mcap::records::Record::Channel(c) => {
                channels.insert(c.id, c);
            }
            mcap::records::Record::Attachment { header, data, .. } => {
                attachments.push((header, data))
            }
            mcap::records::Record::Metadata(m) => metadata.push(m),
            mcap::records::Record::Message { header, data } => {
                let topic = channels
                    .get(&header.channel_id)
                    .map(|c| c.topic.as_str())
                    .ok_or_else(|| log_error("a message before its channel".into()))?;
                let t = header.log_time;
                let decode_error = |e: msgs::DecodeError| log_error(format!("{topic}: {e}"));
                if let Some(index) = topic
                    .strip_prefix(topics::MAG_PREFIX)
                    .and_then(|s| s.parse::<u64>().ok())
                {
                    let drop = rng.random::<f64>() < timing.drop_fraction;
                    let skew = index * ms(timing.sensor_skew_ms);
                    let stamp = (t + skew).saturating_add_signed(jitter.sample(&mut rng) as i64);
                    let log_time = stamp + latency(&mut rng);
                    if drop {
                        summary.dropped_readings += 1;
                        continue;
                    }
                    let mut m: msgs::MagneticField = msgs::decode(&data).map_err(decode_error)?;
                    m.header.stamp = msgs::Time::from_nanos(stamp);
                    out.push(Out {
                        log_time,
                        channel: header.channel_id,
                        data: msgs::encode(&m).into(),
                    });
                } else if topic == topics::ODOM {
                    odom_channel = Some(header.channel_id);
                    odometry.push((t, msgs::decode(&data).map_err(decode_error)?));
                } else {
                    // Stamps kept; what is timed by steps (truth, joint states,
                    // the truth readings) arrives with a latency.
                    let latched = topic == topics::TF_STATIC || topic == topics::TRUTH_CALIBRATION;
                    let log_time = if latched { t } else { t + latency(&mut rng) };
                    out.push(Out {
                        log_time,
                        channel: header.channel_id,
                        data,
                    });
                }
            }
            _ => {}
        }
    }
    if let Some(channel) = odom_channel {
        for (t, o) in resample_odometry(&odometry, timing) {
            let log_time = t + latency(&mut rng);
            if rng.random::<f64>() < timing.drop_fraction {
                summary.dropped_odometry += 1;
                continue;
            }
            out.push(Out {
                log_time,
                channel,
                data: msgs::encode(&o).into(),
            });
        }
    }
    // A recorder writes in order of receipt (stable: equal log times keep their
    // order in the ideal log).
    out.sort_by_key(|m| m.log_time);
    summary.messages = out.len() as u64;
    let written = write(
        &schemas,
        &channels,
        &attachments,
        &metadata,
        &out,
        timing,
        seed,
    )
    .map_err(|e| Error::Invalid {
        what: format!("{}: {e}", output.display()),
    })?;
    msgs::atomic::write_atomic(output, &written)?;
    Ok(summary)
}

/// The odometry poses at `odom_phase_ms + k / odom_rate_hz` within the ideal
/// samples' span, stamped there.
fn resample_odometry(
    ideal: &[(u64, msgs::Odometry)],
    timing: &RecorderTiming,
) -> Vec<(u64, msgs::Odometry)> {
    let (Some(first), Some(last)) = (ideal.first(), ideal.last()) else {
        return Vec::new();
    };
    let period_s = 1.0 / timing.odom_rate_hz;
    let phase_ns = timing.odom_phase_ms * 1e6;
    let mut samples = Vec::new();
    let mut k = ((first.0 as f64 - phase_ns) / (period_s * 1e9))
        .ceil()
        .max(0.0) as u64;
    loop {
        let t = (phase_ns + k as f64 * period_s * 1e9).round() as u64;
        if t > last.0 {
            break;
        }
        k += 1;
        let i = ideal.partition_point(|(ti, _)| *ti <= t);
        let (ta, a) = &ideal[i.saturating_sub(1)];
        let (tb, b) = ideal.get(i).unwrap_or(&ideal[ideal.len() - 1]);
        let w = if tb > ta {
            (t - ta) as f64 / (tb - ta) as f64
        } else {
            0.0
        };
        let (pa, pb) = (a.pose.pose.to_isometry(), b.pose.pose.to_isometry());
        let rotation: UnitQuaternion<f64> = pa
            .rotation
            .try_slerp(&pb.rotation, w, 1e-12)
            .unwrap_or(pa.rotation);
        let position: Vector3<f64> = pa.translation.vector.lerp(&pb.translation.vector, w);
        let mut o = a.clone();
        o.header.stamp = msgs::Time::from_nanos(t);
        o.pose.pose = msgs::Pose::from_isometry(&Isometry3::from_parts(position.into(), rotation));
        samples.push((t, o));
    }
    samples
}

/// The retimed log's bytes: the same options as [`msgs::LogWriter`] (zstd level
/// 1, single-threaded, so the bytes do not depend on the machine).
fn write(
    schemas: &[(u16, String, String, Vec<u8>)],
    channels: &BTreeMap<u16, mcap::records::Channel>,
    attachments: &[(mcap::records::AttachmentHeader, Cow<[u8]>)],
    metadata: &[mcap::records::Metadata],
    out: &[Out],
    timing: &RecorderTiming,
    seed: u64,
) -> mcap::McapResult<Vec<u8>> {
    let mut w = mcap::WriteOptions::new()
        .profile("ros2")
        .library(concat!("magsim ", env!("CARGO_PKG_VERSION")))
        .compression(Some(mcap::Compression::Zstd))
        .compression_level(1)
        .compression_threads(0)
        .create(std::io::Cursor::new(Vec::new()))?;
    let mut schema_ids = BTreeMap::new();
    for (id, name, encoding, data) in schemas {
        schema_ids.insert(*id, w.add_schema(name, encoding, data)?);
    }
    let mut channel_ids = BTreeMap::new();
    for (id, c) in channels {
        let schema = schema_ids.get(&c.schema_id).copied().unwrap_or(0);
        channel_ids.insert(
            *id,
            w.add_channel(schema, &c.topic, &c.message_encoding, &c.metadata)?,
        );
    }
    for m in metadata {
        w.write_metadata(m)?;
    }
    w.write_metadata(&mcap::records::Metadata {
        name: METADATA_NAME.into(),
        metadata: timing.entries(seed),
    })?;
    for (header, data) in attachments {
        w.attach(&mcap::Attachment {
            log_time: header.log_time,
            create_time: header.create_time,
            name: header.name.clone(),
            media_type: header.media_type.clone(),
            data: Cow::Borrowed(data),
        })?;
    }
    let mut sequence: BTreeMap<u16, u32> = BTreeMap::new();
    for m in out {
        let channel_id = channel_ids[&m.channel];
        let seq = sequence.entry(channel_id).or_default();
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence: *seq,
            log_time: m.log_time,
            publish_time: m.log_time,
        };
        *seq += 1;
        w.write_to_known_channel(&header, &m.data)?;
    }
    w.finish()?;
    Ok(w.into_inner().into_inner())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_timing_file_is_read_and_bad_values_name_the_file() {
        assert_eq!(Timing::parse("ideal").unwrap(), Timing::Ideal);
        let dir = std::env::temp_dir().join(format!("magsim-timing-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("t.toml");
        std::fs::write(&file, "drop_fraction = 0.05\nodom_rate_hz = 30.0\n").unwrap();
        let Timing::Recorder(t) = Timing::parse(file.to_str().unwrap()).unwrap() else {
            panic!("a file is recorder timing");
        };
        assert_eq!((t.drop_fraction, t.odom_rate_hz), (0.05, 30.0));
        assert_eq!(t.latency_max_ms, RecorderTiming::default().latency_max_ms);
        for bad in ["drop_fraction = 1.5", "latency_min_ms = -1.0", "skew = 2.0"] {
            std::fs::write(&file, bad).unwrap();
            let e = Timing::parse(file.to_str().unwrap())
                .unwrap_err()
                .to_string();
            assert!(e.starts_with(&file.display().to_string()), "{e}");
        }
        let e = Timing::parse("no/such.toml").unwrap_err().to_string();
        assert!(e.contains("no/such.toml"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn odometry_is_resampled_at_its_own_phase() {
        let sample = |t_ms: u64, x: f64| {
            let mut o = msgs::Odometry::default();
            o.header.stamp = msgs::Time::from_nanos(t_ms * 1_000_000);
            o.pose.pose.position.x = x;
            o.pose.pose.orientation.w = 1.0;
            (t_ms * 1_000_000, o)
        };
        let ideal: Vec<_> = (0..5).map(|k| sample(k * 20, k as f64)).collect();
        let out = resample_odometry(&ideal, &RecorderTiming::default());
        let t_ms: Vec<u64> = out.iter().map(|(t, _)| t / 1_000_000).collect();
        assert_eq!(t_ms, [7, 27, 47, 67]);
        // Linear between the samples either side: 7 ms is 0.35 of the first step.
        assert!((out[0].1.pose.pose.position.x - 0.35).abs() < 1e-12);
        assert_eq!(out[0].1.header.stamp, msgs::Time::from_nanos(7_000_000));
    }
}
