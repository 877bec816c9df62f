//! Magnetic grid maps: B (µT, `map` frame) on a regular grid over the floor at a
//! few heights, read by bilinear interpolation in (x, y) and linear in z (paper
//! IV-A: "bilinear interpolation on the grid"). The gradient is the model's own
//! where the map holds it (a fitted GP map stores the posterior mean's analytic
//! Jacobian at every node, interpolated like the values), else the interpolant's
//! exact gradient. Where it holds the gradient, each corner's value is first
//! carried halfway along it to the point, which makes the blend exact for a
//! field quadratic in (x, y) ([`interp`]).
//!
//! A map file is an MCAP with a metadata record `magsim_map` (what it is: extent,
//! resolution, heights, units, frame, how it was made) and an attachment `grid`
//! holding the values as little-endian f64, index order (z, y, x, component), and
//! optionally `sigma` (one σ per node) and `gradient` (nine ∂B_a/∂p_b per node,
//! row-major). It is validated when loaded.

use std::collections::BTreeMap;
use std::path::Path;

pub use interp::MapSample;

use crate::error::{Error, Result, IN_MEMORY};

mod header;
mod interp;

use header::Header;
pub use header::{
    MAX_MAP_COORD_M, MAX_MAP_FIELD_UT, MAX_MAP_NODES, MAX_MAP_RESOLUTION_M, MIN_MAP_RESOLUTION_M,
};

/// Name of the map's metadata record and attachment.
pub const MAP_METADATA: &str = "magsim_map";
const GRID_ATTACHMENT: &str = "grid";
/// Optional: the per-node σ (µT), f64 little-endian, index (z * ny + y) * nx + x.
const SIGMA_ATTACHMENT: &str = "sigma";
/// Optional: the per-node Jacobian (µT/m), nine f64 per node, `∂B_a/∂p_b` at
/// `a * 3 + b`, same node order.
const GRADIENT_ATTACHMENT: &str = "gradient";
/// Largest gradient a map may hold, µT/m (a field's largest value over the least
/// node spacing would overflow nothing, but no magnetic floor comes near 10⁹).
const MAX_MAP_GRADIENT_UT_PER_M: f64 = 1e9;

/// The map's σ off its extent, µT: the largest field a map may hold, so a
/// reading's weight there (σ_reading² / σ², 2.5·10⁻¹³ for 0.5 µT) is nil and an
/// estimator off the map follows odometry.
pub const OFF_MAP_SIGMA_UT: f64 = MAX_MAP_FIELD_UT;

/// A dense grid map.
#[derive(Clone, Debug, PartialEq)]
pub struct GridMap {
    /// (x, y) of node (0, 0), m.
    pub origin_m: [f64; 2],
    /// Node spacing, m.
    pub resolution_m: f64,
    pub nx: usize,
    pub ny: usize,
    /// Heights of the layers, m, increasing.
    pub heights_m: Vec<f64>,
    /// B in µT, index ((iz · ny + iy) · nx + ix).
    pub values_ut: Vec<[f64; 3]>,
    /// How the map was made (`truth`, `gp`), free text.
    pub source: String,
    /// Standard deviation of each node's value, µT (same index as `values_ut`, one
    /// per node for all three components), where the map knows it (a GP map);
    /// `None` for an exact map.
    pub sigma_ut: Option<Vec<f64>>,
    /// The model's Jacobian at each node, `∂B_a/∂p_b` at `a * 3 + b` (µT/m), where
    /// the model gives it analytically (a fitted GP map); `None` uses the
    /// interpolant's own gradient.
    pub gradient_ut_per_m: Option<Vec<[f64; 9]>>,
}

/// Whether (x, y) lies in an extent [[x0, x1], [y0, y1]] ([`GridMap::extent`]).
pub fn within(&[[x0, x1], [y0, y1]]: &[[f64; 2]; 2], x: f64, y: f64) -> bool {
    x >= x0 && x <= x1 && y >= y0 && y <= y1
}

impl GridMap {
    /// Sample `field_ut(p)` at every node.
    pub fn sample(
        origin_m: [f64; 2],
        resolution_m: f64,
        nx: usize,
        ny: usize,
        heights_m: Vec<f64>,
        source: &str,
        field_ut: impl Fn([f64; 3]) -> [f64; 3] + Sync,
    ) -> Self {
        use rayon::prelude::*;
        let points: Vec<[f64; 3]> = heights_m
            .iter()
            .flat_map(|&z| {
                (0..ny).flat_map(move |iy| {
                    (0..nx).map(move |ix| {
                        [
                            origin_m[0] + ix as f64 * resolution_m,
                            origin_m[1] + iy as f64 * resolution_m,
                            z,
                        ]
                    })
                })
            })
            .collect();
        let values_ut = points
            .par_iter()
            .with_min_len(64)
            .map(|&p| field_ut(p))
            .collect();
        Self {
            origin_m,
            resolution_m,
            nx,
            ny,
            heights_m,
            values_ut,
            source: source.into(),
            sigma_ut: None,
            gradient_ut_per_m: None,
        }
    }

    /// Extent [[x0, x1], [y0, y1]] covered by nodes, m.
    pub fn extent(&self) -> [[f64; 2]; 2] {
        [
            [
                self.origin_m[0],
                self.origin_m[0] + (self.nx - 1) as f64 * self.resolution_m,
            ],
            [
                self.origin_m[1],
                self.origin_m[1] + (self.ny - 1) as f64 * self.resolution_m,
            ],
        ]
    }

    /// Whether (x, y) lies inside the grid.
    pub fn contains(&self, x: f64, y: f64) -> bool {
        within(&self.extent(), x, y)
    }

    /// Write the map as an MCAP file (temporary name, then renamed).
    pub fn write(&self, path: &Path, extra: BTreeMap<String, String>) -> Result<()> {
        let map_err = |e: mcap::McapError| Error::Log {
            path: path.into(),
            message: e.to_string(),
        };
        // The whole map is built in memory (tens of MB at most) and written through
        // the shared temporary-file-and-rename, so no half map is ever under `path`.
        let mut w = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .compression_threads(0)
            .create(std::io::Cursor::new(Vec::new()))
            .map_err(map_err)?;
        let mut meta = extra;
        meta.insert("format".into(), "magsim grid map 1".into());
        meta.insert("frame_id".into(), "map".into());
        meta.insert("units".into(), "uT".into());
        meta.insert(
            "origin_m".into(),
            format!("{},{}", self.origin_m[0], self.origin_m[1]),
        );
        meta.insert("resolution_m".into(), self.resolution_m.to_string());
        meta.insert("nx".into(), self.nx.to_string());
        meta.insert("ny".into(), self.ny.to_string());
        meta.insert(
            "heights_m".into(),
            self.heights_m
                .iter()
                .map(|h| h.to_string())
                .collect::<Vec<_>>()
                .join(","),
        );
        meta.insert(
            "layout".into(),
            "f64 little-endian, index ((z * ny + y) * nx + x) * 3 + component".into(),
        );
        meta.insert("source".into(), self.source.clone());
        w.write_metadata(&mcap::records::Metadata {
            name: MAP_METADATA.into(),
            metadata: meta,
        })
        .map_err(map_err)?;
        let mut data = Vec::with_capacity(self.values_ut.len() * 24);
        for v in &self.values_ut {
            for c in v {
                data.extend_from_slice(&c.to_le_bytes());
            }
        }
        w.attach(&mcap::Attachment {
            log_time: 0,
            create_time: 0,
            name: GRID_ATTACHMENT.into(),
            media_type: "application/octet-stream".into(),
            data: data.into(),
        })
        .map_err(map_err)?;
        if let Some(sigma) = &self.sigma_ut {
            let data: Vec<u8> = sigma.iter().flat_map(|v| v.to_le_bytes()).collect();
            w.attach(&mcap::Attachment {
                log_time: 0,
                create_time: 0,
                name: SIGMA_ATTACHMENT.into(),
                media_type: "application/octet-stream".into(),
                data: data.into(),
            })
            .map_err(map_err)?;
        }
        if let Some(gradient) = &self.gradient_ut_per_m {
            let data: Vec<u8> = gradient
                .iter()
                .flat_map(|g| g.iter().flat_map(|v| v.to_le_bytes()))
                .collect();
            w.attach(&mcap::Attachment {
                log_time: 0,
                create_time: 0,
                name: GRADIENT_ATTACHMENT.into(),
                media_type: "application/octet-stream".into(),
                data: data.into(),
            })
            .map_err(map_err)?;
        }
        w.finish().map_err(map_err)?;
        let bytes = w.into_inner().into_inner();
        Ok(magsim_msgs::atomic::write_atomic(path, &bytes)?)
    }

    /// Load and validate a map file.
    pub fn read(path: &Path) -> Result<Self> {
        let bytes = std::fs::read(path).map_err(|source| Error::Io {
            path: path.into(),
            source,
        })?;
        Self::from_bytes(&bytes).map_err(|e| e.in_file(path))
    }

    /// Validate a map file's bytes (errors name the file as [`IN_MEMORY`]).
    pub fn from_bytes(bytes: &[u8]) -> Result<Self> {
        let bad = |what: String| Error::Map {
            path: IN_MEMORY.into(),
            what,
        };
        crate::mcap_check::summary(bytes).map_err(bad)?;
        let summary = mcap::Summary::read(bytes)
            .map_err(|e| bad(e.to_string()))?
            .ok_or_else(|| bad("no summary section (truncated?)".into()))?;
        let meta_index = summary
            .metadata_indexes
            .iter()
            .find(|m| m.name == MAP_METADATA)
            .ok_or_else(|| bad(format!("no '{MAP_METADATA}' metadata record")))?;
        // The indexed records are read here, checked, not through
        // `mcap::read::{metadata, attachment}`, which overflow on a damaged index
        // (found by the fuzz `map` harness).
        let indexed = |offset: u64| -> Result<mcap::records::Record<'_>> {
            let (opcode, body) = crate::mcap_check::record_at(bytes, offset).map_err(bad)?;
            mcap::parse_record(opcode, body).map_err(|e| bad(e.to_string()))
        };
        let meta = match indexed(meta_index.offset)? {
            mcap::records::Record::Metadata(m) if m.name == MAP_METADATA => m.metadata,
            _ => {
                return Err(bad(format!(
                    "the '{MAP_METADATA}' index points at another record"
                )))
            }
        };
        let header = Header::parse(&meta).map_err(bad)?;
        let nodes = header.nx * header.ny * header.heights_m.len();
        let attachment = |name: &str, per_node: usize| -> Result<Option<Vec<f64>>> {
            let Some(index) = summary.attachment_indexes.iter().find(|a| a.name == name) else {
                return Ok(None);
            };
            let data = match indexed(index.offset)? {
                mcap::records::Record::Attachment { header, data, .. } if header.name == name => {
                    data
                }
                _ => return Err(bad(format!("the '{name}' index points at another record"))),
            };
            let expected = nodes * per_node * 8;
            if data.len() != expected {
                return Err(bad(format!(
                    "{name} holds {} bytes, {} × {} × {} nodes need {expected}",
                    data.len(),
                    header.nx,
                    header.ny,
                    header.heights_m.len()
                )));
            }
            Ok(Some(
                data.chunks_exact(8)
                    .map(|c| f64::from_le_bytes(c.try_into().unwrap_or([0; 8])))
                    .collect(),
            ))
        };
        let values = attachment(GRID_ATTACHMENT, 3)?
            .ok_or_else(|| bad(format!("no '{GRID_ATTACHMENT}' attachment")))?;
        if let Some(i) = values
            .iter()
            .position(|v| !(-MAX_MAP_FIELD_UT..=MAX_MAP_FIELD_UT).contains(v))
        {
            return Err(bad(format!(
                "grid value {i} is {:e}, not a field within ±{MAX_MAP_FIELD_UT} µT",
                values[i]
            )));
        }
        let sigma_ut = attachment(SIGMA_ATTACHMENT, 1)?;
        if sigma_ut
            .as_ref()
            .is_some_and(|s| s.iter().any(|v| !(0.0..=MAX_MAP_FIELD_UT).contains(v)))
        {
            return Err(bad(format!(
                "sigma values must be in [0, {MAX_MAP_FIELD_UT}] µT"
            )));
        }
        let gradient = attachment(GRADIENT_ATTACHMENT, 9)?;
        if let Some(i) = gradient.as_ref().and_then(|g| {
            g.iter()
                .position(|v| !(-MAX_MAP_GRADIENT_UT_PER_M..=MAX_MAP_GRADIENT_UT_PER_M).contains(v))
        }) {
            return Err(bad(format!(
                "gradient value {i} is not within ±{MAX_MAP_GRADIENT_UT_PER_M:e} µT/m"
            )));
        }
        Ok(Self {
            origin_m: header.origin_m,
            resolution_m: header.resolution_m,
            nx: header.nx,
            ny: header.ny,
            heights_m: header.heights_m,
            values_ut: values.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
            source: meta.get("source").cloned().unwrap_or_default(),
            sigma_ut,
            gradient_ut_per_m: gradient.map(|g| {
                g.chunks_exact(9)
                    .map(|c| std::array::from_fn(|k| c[k]))
                    .collect()
            }),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    /// A smooth analytic field to test interpolation against.
    fn field(p: [f64; 3]) -> [f64; 3] {
        [
            20.0 + 3.0 * (p[0] * 0.7).sin() + p[2],
            -5.0 + 2.0 * (p[1] * 0.9).cos() * p[0] * 0.1,
            -44.0 + 0.5 * p[0] * p[1] - 2.0 * p[2],
        ]
    }

    #[test]
    fn map_gradient_matches_finite_differences() {
        let map = GridMap::sample([0.0, 0.0], 0.1, 60, 50, vec![0.1, 0.2, 0.3], "test", field);
        let h = 1e-6;
        // Points off the nodes: the bilinear gradient jumps across cell edges.
        for p in [[1.234, 2.345, 0.17], [4.01, 0.33, 0.26], [2.53, 4.57, 0.12]] {
            let s = map.sample_at(p);
            for j in 0..3 {
                let (mut pp, mut pm) = (p, p);
                pp[j] += h;
                pm[j] -= h;
                let fd = (map.sample_at(pp).b_ut - map.sample_at(pm).b_ut) / (2.0 * h);
                for a in 0..3 {
                    assert!(
                        (s.grad[(a, j)] - fd[a]).abs() < 1e-5,
                        "∂B{a}/∂p{j}: {} vs {}",
                        s.grad[(a, j)],
                        fd[a]
                    );
                }
            }
            // The interpolant reproduces a smooth field to second order in the spacing.
            let b = field(p);
            assert!((s.b_ut - Vector3::from(b)).norm() < 0.02);
        }
    }

    /// With the model's Jacobian at every node, the blend is exact for a field
    /// quadratic in (x, y) and, on a field that bends over a few cells, far
    /// closer than the values' bilinear blend, which flattens it.
    #[test]
    fn finer_than_the_values_blend_where_the_field_bends() {
        // An n × n grid at spacing h, one layer at 0.2 m, holding f's values and
        // its Jacobian at every node.
        let with_jacobian =
            |h: f64, n: usize, f: &(dyn Fn(f64, f64) -> ([f64; 3], [f64; 9]) + Sync)| {
                let mut map =
                    GridMap::sample([0.0, 0.0], h, n, n, vec![0.2], "test", |p| f(p[0], p[1]).0);
                let nodes = (0..n * n).map(|k| ((k % n) as f64 * h, (k / n) as f64 * h));
                map.gradient_ut_per_m = Some(nodes.map(|(x, y)| f(x, y).1).collect());
                map
            };
        let quadratic = |x: f64, y: f64| {
            let b = [
                3.0 * x * x - 2.0 * x * y + y,
                -y * y + 0.5 * x,
                1.5 * x * y - 4.0,
            ];
            let j = [6.0 * x - 2.0 * y, 1.0 - 2.0 * x, 0.0, 0.5, -2.0 * y, 0.0];
            (
                b,
                [j[0], j[1], 0.0, j[3], j[4], 0.0, 1.5 * y, 1.5 * x, j[5]],
            )
        };
        let map = with_jacobian(0.1, 30, &quadratic);
        for (x, y) in [(0.537, 1.211), (2.049, 0.333), (1.5, 1.55)] {
            let b = Vector3::from(quadratic(x, y).0);
            assert!((map.sample_at([x, y, 0.2]).b_ut - b).norm() < 1e-9);
        }
        // A bump of ℓ = 0.33 m on 0.1 m cells.
        let l2 = 0.33f64.powi(2);
        let bump = |x: f64, y: f64| {
            let (dx, dy) = (x - 1.52, y - 1.47);
            let e = 10.0 * (-(dx * dx + dy * dy) / (2.0 * l2)).exp();
            let (gx, gy) = (-e * dx / l2, -e * dy / l2);
            ([e, 0.0, -e], [gx, gy, 0.0, 0.0, 0.0, 0.0, -gx, -gy, 0.0])
        };
        let map = with_jacobian(0.1, 30, &bump);
        let values_only = GridMap {
            gradient_ut_per_m: None,
            ..map.clone()
        };
        let (mut err, mut err_values) = (0.0, 0.0);
        for k in 0..400 {
            let (x, y) = (0.9 + 0.031 * (k % 20) as f64, 0.9 + 0.029 * (k / 20) as f64);
            let b = Vector3::from(bump(x, y).0);
            err += (map.sample_at([x, y, 0.2]).b_ut - b).norm_squared();
            err_values += (values_only.sample_at([x, y, 0.2]).b_ut - b).norm_squared();
        }
        // Bilinear: ~h²/8ℓ² of the bump's 10 µT where it bends most; the
        // corners' half-tangents leave a third-order error.
        assert!(
            err_values.sqrt() > 10.0 * err.sqrt(),
            "{err_values} vs {err}"
        );
    }

    #[test]
    fn map_file_round_trips_and_is_validated() {
        let dir = std::env::temp_dir().join(format!("magsim-map-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("m.mcap");
        let mut map = GridMap::sample([1.0, 2.0], 0.5, 4, 3, vec![0.2], "truth", field);
        map.write(&path, BTreeMap::new()).unwrap();
        assert_eq!(GridMap::read(&path).unwrap(), map);
        // With σ and the model's Jacobian per node too.
        map.sigma_ut = Some((0..12).map(|k| 0.1 * k as f64).collect());
        map.gradient_ut_per_m = Some(
            (0..12)
                .map(|k| std::array::from_fn(|i| (k * 9 + i) as f64))
                .collect(),
        );
        map.write(&path, BTreeMap::new()).unwrap();
        assert_eq!(GridMap::read(&path).unwrap(), map);
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
        assert!(GridMap::read(&path)
            .unwrap_err()
            .to_string()
            .contains("m.mcap"));
        std::fs::write(&path, b"not a map").unwrap();
        assert!(GridMap::read(&path).is_err());
        // A map in another frame is refused, naming the frame.
        let mut w = mcap::WriteOptions::new()
            .create(std::io::BufWriter::new(
                std::fs::File::create(&path).unwrap(),
            ))
            .unwrap();
        let mut meta = BTreeMap::new();
        for (k, v) in [
            ("frame_id", "odom"),
            ("units", "uT"),
            ("origin_m", "0,0"),
            ("resolution_m", "0.1"),
            ("nx", "2"),
            ("ny", "2"),
            ("heights_m", "0.2"),
        ] {
            meta.insert(k.to_string(), v.to_string());
        }
        w.write_metadata(&mcap::records::Metadata {
            name: MAP_METADATA.into(),
            metadata: meta,
        })
        .unwrap();
        w.finish().unwrap();
        drop(w);
        let e = GridMap::read(&path).unwrap_err().to_string();
        assert!(e.contains("'odom'") && e.contains("m.mcap"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }

    /// A metadata index whose offset and length add past 2⁶⁴ panicked inside
    /// `mcap::read::metadata` (found by the fuzz `map` harness's CI smoke).
    #[test]
    fn a_damaged_index_is_an_error_not_a_panic() {
        let dir = std::env::temp_dir().join(format!("magsim-map-index-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("m.mcap");
        GridMap::sample([0.0, 0.0], 0.5, 3, 3, vec![0.2], "truth", field)
            .write(&path, BTreeMap::new())
            .unwrap();
        let mut bytes = std::fs::read(&path).unwrap();
        std::fs::remove_dir_all(&dir).ok();
        // The index (offset u64, length u64, name) is the last "magsim_map" in the file.
        let name = b"\x0a\x00\x00\x00magsim_map";
        let at = (0..bytes.len() - name.len())
            .rev()
            .find(|&i| &bytes[i..i + name.len()] == name)
            .unwrap();
        bytes[at - 16..at - 8].copy_from_slice(&(u64::MAX - 4).to_le_bytes());
        bytes[at - 8..at].copy_from_slice(&10u64.to_le_bytes());
        let e = GridMap::from_bytes(&bytes).unwrap_err().to_string();
        assert!(e.starts_with("<input>: not a valid magsim map"), "{e}");
    }

    /// Sizes read from a file are whole numbers and bounded before anything is
    /// allocated (a map declaring 1.5 or 10¹² nodes once went through `as usize`).
    #[test]
    fn a_map_header_with_a_bad_or_huge_size_is_refused() {
        let meta = |nx: &str, ny: &str| -> BTreeMap<String, String> {
            [
                ("frame_id", "map"),
                ("units", "uT"),
                ("origin_m", "0,0"),
                ("resolution_m", "0.1"),
                ("nx", nx),
                ("ny", ny),
                ("heights_m", "0.1,0.2"),
            ]
            .into_iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect()
        };
        assert!(Header::parse(&meta("4", "3")).is_ok());
        let e = Header::parse(&meta("2.5", "3")).unwrap_err();
        assert!(e.contains("'nx' is not a whole number"), "{e}");
        let e = Header::parse(&meta("1000000", "1000000")).unwrap_err();
        assert!(e.contains("more than a map may hold"), "{e}");
        let e = Header::parse(&meta("18446744073709551615", "3")).unwrap_err();
        assert!(
            e.contains("more than a map may hold") || e.contains("reaches past"),
            "{e}"
        );
    }

    /// Values that are finite but absurd overflowed the interpolation or its
    /// gradient to infinity: a node spacing of 1e-300, layers 1e-300 apart, a field
    /// of 1e308 µT. Each is now refused with the range it must be in.
    #[test]
    fn absurd_spacings_and_values_are_refused() {
        let meta = |res: &str, heights: &str| -> BTreeMap<String, String> {
            [
                ("frame_id", "map"),
                ("units", "uT"),
                ("origin_m", "0,0"),
                ("resolution_m", res),
                ("nx", "3"),
                ("ny", "3"),
                ("heights_m", heights),
            ]
            .into_iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect()
        };
        let e = Header::parse(&meta("1e-300", "0.1")).unwrap_err();
        assert!(e.contains("resolution in [0.000001, 1000] m"), "{e}");
        let e = Header::parse(&meta("0.1", "0.1,0.1000000000000001")).unwrap_err();
        assert!(e.contains("increasing by at least"), "{e}");
        let dir = std::env::temp_dir().join(format!("magsim-map-big-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("m.mcap");
        let mut map = GridMap::sample([0.0, 0.0], 0.5, 2, 2, vec![0.2], "truth", field);
        map.values_ut[3][1] = 1e308;
        map.write(&path, BTreeMap::new()).unwrap();
        let e = GridMap::read(&path).unwrap_err().to_string();
        std::fs::remove_dir_all(&dir).ok();
        assert!(e.contains("grid value 10 is 1e308"), "{e}");
    }
}
