//! Seed corpora: the repository's own files (worlds/, robots/, the generated log
//! and map committed under fuzz/corpus/), plus seeds made here at run time: small
//! inputs that reach every section of a format, and MCAP files re-encoded without
//! compression or CRCs, so that mutations inside records reach the parser instead
//! of stopping at zstd or a checksum.

use std::collections::BTreeMap;
use std::io::Cursor;
use std::path::{Path, PathBuf};

use magsim_msgs as msgs;
use magsim_msgs::{RosMessage, Schema};

/// The fuzz crate's folder, for the committed corpus and the repository's files.
fn crate_dir() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// Every seed of a harness, in a fixed order.
pub fn seeds(harness: &str) -> Vec<Vec<u8>> {
    let repo = crate_dir().join("..");
    let mut out = Vec::new();
    let mut files = |dir: PathBuf, ext: &str| {
        let mut paths: Vec<PathBuf> = std::fs::read_dir(&dir)
            .map(|d| d.filter_map(|e| e.ok().map(|e| e.path())).collect())
            .unwrap_or_default();
        paths.retain(|p| p.extension().is_some_and(|e| e == ext));
        paths.sort();
        for p in paths {
            if let Ok(bytes) = std::fs::read(&p) {
                out.push(bytes);
            }
        }
    };
    match harness {
        "world" => files(repo.join("worlds"), "toml"),
        "urdf" => files(repo.join("robots"), "urdf"),
        "dataset_spec" => files(repo.join("docs"), "toml"),
        _ => {}
    }
    let committed = crate_dir().join("corpus").join(harness);
    for ext in ["toml", "urdf", "mcap"] {
        files(committed.clone(), ext);
    }
    match harness {
        "world" => out.push(SMALL_WORLD.as_bytes().to_vec()),
        "urdf" => out.push(SMALL_URDF.as_bytes().to_vec()),
        "calibration" => out.push(calibration_file().into_bytes()),
        "dataset_spec" => out.push(
            b"name = \"seed\"\nworlds = [\"warehouse\"]\nroutes = [\"aisles\", \"survey\"]\nseeds = { first = 0, count = 3 }\ndistortions = [\"default\", \"random\", \"identity\"]\nnoise_ut = [0.2, 0.0]\nduration_s = [1.0, 30.0]\n".to_vec(),
        ),
        "map" => {
            let reencoded: Vec<Vec<u8>> = out.iter().filter_map(|b| reencode(b, true)).collect();
            out.extend(reencoded);
            out.push(synthetic_map());
        }
        "log" => {
            // A log's attachments (world, URDF) are not what the estimator reads.
            let reencoded: Vec<Vec<u8>> = out.iter().filter_map(|b| reencode(b, false)).collect();
            out.extend(reencoded);
            out.push(synthetic_log());
        }
        _ => {}
    }
    out
}

/// A world with one of every part (racks, pillars, a conveyor with a motor, a floor
/// mesh, an open and a closed route), small enough to expand in a millisecond.
pub const SMALL_WORLD: &str = r#"name = "small"
size_m = [12.0, 10.0]
wall_height_m = 3.0
[earth]
field_ut = [0.0, 20.0, -44.0]
[magnetics]
seed = 3
spacing_m = 0.2
spacing_growth = 0.3
sensor_height_m = 0.2
[materials.steel]
susceptibility = 100.0
remanence_a_per_m = 1000.0
remanence_log_sigma = 0.5
remanence_patch_m = 1.0
[[racks]]
name = "r"
origin_m = [2.0, 6.0]
rows = 1
row_pitch_m = 3.0
bays = 2
bay_length_m = 2.0
depth_m = 1.0
height_m = 2.0
beam_levels_m = [0.5, 1.5]
upright_section_cm2 = 5.0
upright_width_m = 0.09
beam_section_cm2 = 4.0
beam_width_m = 0.1
material = "steel"
[[pillars]]
name = "p"
positions_m = [[9.0, 8.0]]
size_m = 0.4
height_m = 3.0
rebar_base_z_m = -0.5
bars = 4
bar_diameter_mm = 16.0
cover_m = 0.05
material = "steel"
[[conveyors]]
name = "c"
start_m = [2.0, 2.0]
end_m = [6.0, 2.0]
width_m = 0.6
height_m = 0.8
rail_section_cm2 = 3.0
rail_width_m = 0.1
leg_spacing_m = 1.5
leg_section_cm2 = 2.0
leg_width_m = 0.05
material = "steel"
[[conveyors.motors]]
at = 0.5
z_m = 0.5
moment_am2 = 2.0
[[floor_mesh]]
name = "m"
region_m = [[0.0, 4.0], [0.0, 4.0]]
depth_m = 0.05
cell_m = 0.5
bar_diameter_mm = 8.0
bar_pitch_m = 0.15
material = "steel"
[[routes]]
name = "line"
kind = "localization"
speed_mps = 1.0
waypoints_m = [[1.0, 4.0], [8.0, 4.0], [8.0, 5.0]]
[[routes]]
name = "loop"
kind = "survey"
closed = true
waypoints_m = [[1.0, 4.0], [10.0, 4.0], [10.0, 5.0], [1.0, 5.0]]
"#;

/// Two magnetometers and two wheels: the least a robot needs.
pub const SMALL_URDF: &str = r#"<?xml version="1.0"?>
<robot name="small">
  <link name="base_link">
    <inertial><mass value="10"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial>
    <collision><geometry><box size="0.5 0.4 0.2"/></geometry></collision>
  </link>
  <link name="wheel_l">
    <inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <collision><geometry><cylinder radius="0.1" length="0.05"/></geometry></collision>
  </link>
  <link name="wheel_r">
    <collision><geometry><cylinder radius="0.1" length="0.05"/></geometry></collision>
  </link>
  <joint name="jl" type="continuous">
    <parent link="base_link"/><child link="wheel_l"/>
    <origin xyz="0 0.2 0" rpy="0 0 0"/><axis xyz="0 1 0"/>
  </joint>
  <joint name="jr" type="continuous">
    <parent link="base_link"/><child link="wheel_r"/>
    <origin xyz="0 -0.2 0" rpy="0 0 0"/><axis xyz="0 1 0"/>
  </joint>
  <link name="mag_0"/>
  <link name="mag_1"/>
  <joint name="jm0" type="fixed">
    <parent link="base_link"/><child link="mag_0"/><origin xyz="0.2 0.1 0.1" rpy="0 0 0"/>
  </joint>
  <joint name="jm1" type="fixed">
    <parent link="base_link"/><child link="mag_1"/><origin xyz="0.2 -0.1 0.1" rpy="3.14159 0 0"/>
  </joint>
</robot>
"#;

/// The Scout Mini's eight sensors with mild distortions.
fn calibration_file() -> String {
    let thetas: Vec<(String, msgs::Calibration)> = (0..8)
        .map(|i| {
            let k = i as f64;
            let mut theta = msgs::Calibration::identity();
            theta.c[(0, 0)] = 1.0 + 0.01 * k;
            theta.c[(1, 2)] = 0.02;
            theta.b_ut = nalgebra::Vector3::new(k, -2.0, 0.5);
            (msgs::mag_frame(i), theta)
        })
        .collect();
    msgs::calibration::file_text(thetas.iter().map(|(f, t)| (f.as_str(), t)))
}

/// Plain MCAP options for seeds: no compression, no CRCs, small chunks.
fn plain() -> mcap::WriteOptions {
    mcap::WriteOptions::new()
        .profile("ros2")
        .compression(None)
        .chunk_size(Some(4096))
        .calculate_chunk_crcs(false)
        .calculate_data_section_crc(false)
        .calculate_summary_section_crc(false)
        .calculate_attachment_crcs(false)
}

/// An MCAP file's records written again with [`plain`] options (attachments only
/// if asked), or `None` if it does not read.
pub fn reencode(bytes: &[u8], attachments: bool) -> Option<Vec<u8>> {
    let mut w = plain().create(Cursor::new(Vec::new())).ok()?;
    let summary = mcap::Summary::read(bytes).ok().flatten()?;
    for index in &summary.metadata_indexes {
        let m = mcap::read::metadata(bytes, index).ok()?;
        w.write_metadata(&m).ok()?;
    }
    for index in summary.attachment_indexes.iter().filter(|_| attachments) {
        let a = mcap::read::attachment(bytes, index).ok()?;
        w.attach(&a).ok()?;
    }
    // Keep seeds small: the first few hundred messages are every topic already.
    for message in mcap::MessageStream::new(bytes).ok()?.take(400) {
        w.write(&message.ok()?).ok()?;
    }
    w.finish().ok()?;
    Some(w.into_inner().into_inner())
}

/// A log of two sensors over three instants, on every topic the estimator reads.
pub fn synthetic_log() -> Vec<u8> {
    let mut w = plain()
        .create(Cursor::new(Vec::new()))
        .expect("an in-memory MCAP writer");
    let mut channels: BTreeMap<&str, u16> = BTreeMap::new();
    let mut channel = |w: &mut mcap::Writer<Cursor<Vec<u8>>>, topic: &'static str, s: Schema| {
        *channels.entry(topic).or_insert_with(|| {
            let schema = w
                .add_schema(s.name, "ros2msg", s.text.as_bytes())
                .expect("schema");
            w.add_channel(schema, topic, "cdr", &BTreeMap::new())
                .expect("channel")
        })
    };
    let write = |w: &mut mcap::Writer<Cursor<Vec<u8>>>, id: u16, t: u64, data: Vec<u8>| {
        let header = mcap::records::MessageHeader {
            channel_id: id,
            sequence: 0,
            log_time: t,
            publish_time: t,
        };
        w.write_to_known_channel(&header, &data).expect("message");
    };
    let tf = channel(&mut w, msgs::topics::TF_STATIC, msgs::TfMessage::SCHEMA);
    let transforms = (0..2)
        .map(|i| msgs::TransformStamped {
            header: msgs::Header {
                frame_id: "base_link".into(),
                ..Default::default()
            },
            child_frame_id: msgs::mag_frame(i),
            transform: msgs::Transform {
                translation: msgs::Vector3 {
                    x: 0.2,
                    y: 0.1 - 0.2 * i as f64,
                    z: 0.1,
                },
                rotation: msgs::Quaternion {
                    x: 0.0,
                    y: 0.0,
                    z: 0.0,
                    w: 1.0,
                },
            },
        })
        .collect();
    write(&mut w, tf, 0, msgs::encode(&msgs::TfMessage { transforms }));
    let mags = ["/mag/0", "/mag/1"].map(|t| channel(&mut w, t, msgs::MagneticField::SCHEMA));
    let odom = channel(&mut w, msgs::topics::ODOM, msgs::Odometry::SCHEMA);
    let truth = channel(
        &mut w,
        msgs::topics::GROUND_TRUTH_POSE,
        msgs::PoseStamped::SCHEMA,
    );
    let calib = channel(
        &mut w,
        msgs::topics::TRUTH_CALIBRATION,
        msgs::MagnetometerCalibration::SCHEMA,
    );
    for k in 0..3u64 {
        let t = k * 10_000_000;
        for (i, &id) in mags.iter().enumerate() {
            let m = msgs::MagneticField {
                header: msgs::Header {
                    stamp: msgs::Time::from_nanos(t),
                    frame_id: msgs::mag_frame(i),
                },
                magnetic_field: msgs::Vector3 {
                    x: 20e-6,
                    y: 5e-6 * k as f64,
                    z: -44e-6,
                },
                ..Default::default()
            };
            write(&mut w, id, t, msgs::encode(&m));
        }
        let mut o = msgs::Odometry::default();
        o.pose.pose.position.x = 0.01 * k as f64;
        o.pose.pose.orientation.w = 1.0;
        write(&mut w, odom, t, msgs::encode(&o));
        let mut p = msgs::PoseStamped::default();
        p.pose.position.x = 0.01 * k as f64;
        p.pose.orientation.w = 1.0;
        write(&mut w, truth, t, msgs::encode(&p));
    }
    for i in 0..2 {
        let c = msgs::Calibration::identity().to_msg(&msgs::mag_frame(i));
        write(&mut w, calib, 0, msgs::encode(&c));
    }
    w.finish().expect("finish");
    w.into_inner().into_inner()
}

/// A 3 × 2 × 2 map with σ, written as `GridMap::write` lays it out, uncompressed.
pub fn synthetic_map() -> Vec<u8> {
    let (nx, ny, heights) = (3usize, 2usize, [0.1, 0.3]);
    let mut w = plain()
        .create(Cursor::new(Vec::new()))
        .expect("an in-memory MCAP writer");
    let meta: BTreeMap<String, String> = [
        ("format", "magsim grid map 1"),
        ("frame_id", "map"),
        ("units", "uT"),
        ("origin_m", "1,2"),
        ("resolution_m", "0.5"),
        ("nx", "3"),
        ("ny", "2"),
        ("heights_m", "0.1,0.3"),
        ("source", "truth"),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v.to_string()))
    .collect();
    w.write_metadata(&mcap::records::Metadata {
        name: estimator::map::MAP_METADATA.into(),
        metadata: meta,
    })
    .expect("metadata");
    let nodes = nx * ny * heights.len();
    let grid: Vec<u8> = (0..nodes * 3)
        .flat_map(|k| (20.0 - k as f64).to_le_bytes())
        .collect();
    let sigma: Vec<u8> = (0..nodes)
        .flat_map(|k| (0.1 * k as f64).to_le_bytes())
        .collect();
    for (name, data) in [("grid", grid), ("sigma", sigma)] {
        w.attach(&mcap::Attachment {
            log_time: 0,
            create_time: 0,
            name: name.into(),
            media_type: "application/octet-stream".into(),
            data: data.into(),
        })
        .expect("attachment");
    }
    w.finish().expect("finish");
    w.into_inner().into_inner()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn generated_seeds_load() {
        assert!(sim::world::World::from_str(SMALL_WORLD).is_ok());
        assert!(sim::robot::Robot::from_str(SMALL_URDF).is_ok());
        let frames: Vec<String> = (0..8).map(msgs::mag_frame).collect();
        assert!(msgs::calibration::from_str(&calibration_file(), &frames).is_ok());
        estimator::map::GridMap::from_bytes(&synthetic_map()).unwrap();
        let input = estimator::log::read_robot_input_bytes(&synthetic_log()).unwrap();
        assert_eq!((input.sensors.len(), input.frames.len()), (2, 3));
        estimator::log::read_truth_bytes(&synthetic_log()).unwrap();
    }

    /// The generated log (zstd chunks, as `magsim generate` writes) and its plain
    /// re-encoding read to the same readings and odometry.
    #[test]
    fn the_committed_log_reads_the_same_compressed_and_plain() {
        let log = std::fs::read(crate_dir().join("corpus/log/warehouse-0.1s.mcap")).unwrap();
        let zstd = estimator::log::read_robot_input_bytes(&log).unwrap();
        let plain =
            estimator::log::read_robot_input_bytes(&reencode(&log, false).unwrap()).unwrap();
        assert_eq!(zstd.sensors.len(), 8);
        assert!(zstd.frames.len() >= 9 && zstd.report.damage.is_none());
        assert_eq!(zstd.frames.len(), plain.frames.len());
        assert_eq!(zstd.odometry.len(), plain.odometry.len());
        assert_eq!(
            zstd.frames.last().map(|f| f.readings_ut.clone()),
            plain.frames.last().map(|f| f.readings_ut.clone())
        );
        let truth = estimator::log::read_truth_bytes(&log).unwrap();
        assert_eq!(truth.calibration().len(), 8);
    }
}
