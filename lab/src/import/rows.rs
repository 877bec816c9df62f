//! The CSV tables of `magsim import csv` (README "Importing CSV data"), read with the
//! `csv` crate and serde: readings `t_s,sensor,bx_ut,by_ut,bz_ut`; poses and
//! odometry `t_s,x_m,y_m,yaw_rad` with optional `z_m,roll_rad,pitch_rad`.
//!
//! Every fault is one error naming the file and the line: a missing or unknown
//! column (line 1), a value that is not a number, NaN or infinite, a negative
//! time, time going back (readings: per file, several sensors may share an
//! instant; poses and odometry: strictly increasing).

use std::path::Path;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// One magnetometer reading as the CSV has it.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
pub struct ReadingRow {
    pub t_s: f64,
    /// The sensor: its index in the sensors file (0-based) or its `frame_id`.
    pub sensor: String,
    pub bx_ut: f64,
    pub by_ut: f64,
    pub bz_ut: f64,
}

/// One pose (of `base_link` in `map` for poses, in `odom` for odometry).
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
pub struct PoseRow {
    pub t_s: f64,
    pub x_m: f64,
    pub y_m: f64,
    pub yaw_rad: f64,
    #[serde(default)]
    pub z_m: Option<f64>,
    #[serde(default)]
    pub roll_rad: Option<f64>,
    #[serde(default)]
    pub pitch_rad: Option<f64>,
}

impl PoseRow {
    /// The pose as a rigid transform (missing z, roll, pitch are 0).
    pub fn isometry(&self) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(self.x_m, self.y_m, self.z_m.unwrap_or(0.0)),
            UnitQuaternion::from_euler_angles(
                self.roll_rad.unwrap_or(0.0),
                self.pitch_rad.unwrap_or(0.0),
                self.yaw_rad,
            ),
        )
    }

    /// A row for `pose` at `t_ns` with all six degrees of freedom.
    pub fn of_isometry(t_ns: u64, pose: &Isometry3<f64>) -> Self {
        let (roll, pitch, yaw) = pose.rotation.euler_angles();
        let p = pose.translation.vector;
        Self {
            t_s: seconds_of(t_ns),
            x_m: p.x,
            y_m: p.y,
            yaw_rad: yaw,
            z_m: Some(p.z),
            roll_rad: Some(roll),
            pitch_rad: Some(pitch),
        }
    }
}

impl ReadingRow {
    pub fn field_ut(&self) -> Vector3<f64> {
        Vector3::new(self.bx_ut, self.by_ut, self.bz_ut)
    }
}

/// Columns of the readings table, all required.
pub const READING_COLUMNS: [&str; 5] = ["t_s", "sensor", "bx_ut", "by_ut", "bz_ut"];
/// Required columns of a pose or odometry table.
pub const POSE_COLUMNS: [&str; 4] = ["t_s", "x_m", "y_m", "yaw_rad"];
/// Optional columns of a pose or odometry table.
pub const POSE_OPTIONAL_COLUMNS: [&str; 3] = ["z_m", "roll_rad", "pitch_rad"];

/// A CSV time in seconds as ns: finite, ≥ 0 (a log's stamps are unsigned ns) and
/// below 2³¹ s (ROS `Time` has int32 seconds: Unix times up to 2038 fit).
pub fn nanos_of(t_s: f64) -> Option<u64> {
    (t_s.is_finite() && t_s >= 0.0 && t_s < f64::from(i32::MAX)).then(|| (t_s * 1e9).round() as u64)
}

/// A stamp in ns as CSV seconds (exact to the ns for any run shorter than ~100 days:
/// f64 holds 15.9 significant digits).
pub fn seconds_of(t_ns: u64) -> f64 {
    t_ns as f64 * 1e-9
}

/// A row read, with its line in the file.
pub struct Lined<T> {
    pub line: u64,
    pub t_ns: u64,
    pub row: T,
}

/// What a row must satisfy beyond decoding: its numbers (all must be finite).
trait Numbers {
    fn t_s(&self) -> f64;
    fn numbers(&self) -> Vec<(&'static str, f64)>;
}

impl Numbers for ReadingRow {
    fn t_s(&self) -> f64 {
        self.t_s
    }
    fn numbers(&self) -> Vec<(&'static str, f64)> {
        vec![
            ("bx_ut", self.bx_ut),
            ("by_ut", self.by_ut),
            ("bz_ut", self.bz_ut),
        ]
    }
}

impl Numbers for PoseRow {
    fn t_s(&self) -> f64 {
        self.t_s
    }
    fn numbers(&self) -> Vec<(&'static str, f64)> {
        [
            ("x_m", Some(self.x_m)),
            ("y_m", Some(self.y_m)),
            ("yaw_rad", Some(self.yaw_rad)),
            ("z_m", self.z_m),
            ("roll_rad", self.roll_rad),
            ("pitch_rad", self.pitch_rad),
        ]
        .into_iter()
        .filter_map(|(k, v)| Some((k, v?)))
        .collect()
    }
}

/// The readings of `path`, in file order, time never going back.
pub fn read_readings(path: &Path) -> Result<Vec<Lined<ReadingRow>>> {
    read_table(path, &READING_COLUMNS, &[], false)
}

/// The poses (or odometry) of `path`, time strictly increasing.
pub fn read_poses(path: &Path) -> Result<Vec<Lined<PoseRow>>> {
    read_table(path, &POSE_COLUMNS, &POSE_OPTIONAL_COLUMNS, true)
}

fn read_table<T: for<'de> Deserialize<'de> + Numbers>(
    path: &Path,
    required: &[&str],
    optional: &[&str],
    strictly_increasing: bool,
) -> Result<Vec<Lined<T>>> {
    let at = |line: u64, message: String| Error::Input {
        path: path.into(),
        line: Some(line as usize),
        message,
    };
    let file = std::fs::File::open(path).map_err(Error::file("read", path))?;
    let mut reader = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .comment(Some(b'#'))
        .from_reader(std::io::BufReader::new(file));
    let headers = reader
        .headers()
        .map_err(|e| at(csv_line(&e).unwrap_or(1), csv_message(&e)))?
        .clone();
    let header_line = headers.position().map_or(1, |p| p.line());
    if let Some(missing) = required.iter().find(|c| !headers.iter().any(|h| h == **c)) {
        return Err(at(
            header_line,
            format!(
                "missing column {missing} (the header has {}; required: {})",
                headers.iter().collect::<Vec<_>>().join(","),
                required.join(",")
            ),
        ));
    }
    if let Some(unknown) = headers
        .iter()
        .find(|h| !required.contains(h) && !optional.contains(h))
    {
        let known: Vec<&str> = required.iter().chain(optional).copied().collect();
        return Err(at(
            header_line,
            format!(
                "unknown column '{unknown}' (columns are {})",
                known.join(",")
            ),
        ));
    }
    let mut rows: Vec<Lined<T>> = Vec::new();
    for record in reader.records() {
        let record = record.map_err(|e| at(csv_line(&e).unwrap_or(0), csv_message(&e)))?;
        let line = record.position().map(|p| p.line()).unwrap_or(0);
        let row: T = record
            .deserialize(Some(&headers))
            .map_err(|e| at(line, csv_message_in(&e, Some(&headers))))?;
        let t_ns = nanos_of(row.t_s()).ok_or_else(|| {
            at(
                line,
                format!("t_s {} is not a time in [0, 2³¹) s", row.t_s()),
            )
        })?;
        if let Some((column, v)) = row.numbers().into_iter().find(|(_, v)| !v.is_finite()) {
            return Err(at(line, format!("{column} {v} is not a finite number")));
        }
        if let Some(last) = rows.last() {
            let back = if strictly_increasing {
                t_ns <= last.t_ns
            } else {
                t_ns < last.t_ns
            };
            if back {
                return Err(at(
                    line,
                    format!(
                        "t_s {} does not {} the previous row's {} (line {})",
                        row.t_s(),
                        if strictly_increasing {
                            "increase on"
                        } else {
                            "follow"
                        },
                        seconds_of(last.t_ns),
                        last.line
                    ),
                ));
            }
        }
        rows.push(Lined { line, t_ns, row });
    }
    if rows.is_empty() {
        return Err(at(header_line, "no rows after the header".into()));
    }
    Ok(rows)
}

/// The line a csv error is at, if it has one.
fn csv_line(e: &csv::Error) -> Option<u64> {
    match e.kind() {
        csv::ErrorKind::Deserialize { pos: Some(p), .. }
        | csv::ErrorKind::UnequalLengths { pos: Some(p), .. }
        | csv::ErrorKind::Utf8 { pos: Some(p), .. } => Some(p.line()),
        _ => None,
    }
}

/// A csv error's message without the position (the caller names file and line).
fn csv_message(e: &csv::Error) -> String {
    csv_message_in(e, None)
}

/// [`csv_message`], naming the column of a value that does not decode.
fn csv_message_in(e: &csv::Error, headers: Option<&csv::StringRecord>) -> String {
    match e.kind() {
        csv::ErrorKind::Deserialize { err, .. } => {
            let column = err
                .field()
                .and_then(|f| headers?.get(f as usize))
                .map(|name| format!("column {name}: "))
                .unwrap_or_default();
            format!("{column}{}", err.kind())
        }
        csv::ErrorKind::UnequalLengths {
            expected_len, len, ..
        } => format!("{len} fields where the header has {expected_len}"),
        csv::ErrorKind::Utf8 { err, .. } => format!("not UTF-8: {err}"),
        csv::ErrorKind::Io(err) => err.to_string(),
        _ => e.to_string(),
    }
}

/// `rows` as CSV text (header first).
pub fn csv_text<T: Serialize>(rows: impl IntoIterator<Item = T>) -> Result<Vec<u8>> {
    let mut writer = csv::Writer::from_writer(Vec::new());
    for row in rows {
        writer
            .serialize(row)
            .map_err(|e| Error::invalid(format!("writing CSV: {e}")))?;
    }
    writer
        .into_inner()
        .map_err(|e| Error::invalid(format!("writing CSV: {e}")))
}
