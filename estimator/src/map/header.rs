//! A map file's metadata: the grid it declares, validated before anything is
//! allocated or read (sizes whole and bounded, coordinates, spacings and layer
//! gaps in range).

use std::collections::BTreeMap;

/// Most nodes a map file may declare (all layers): 10⁹ nodes are 24 GB of field
/// values, more than any floor at any sensible resolution needs.
pub const MAX_MAP_NODES: usize = 1_000_000_000;

/// Largest field value or σ a map may hold, µT (1 T: Earth's is 65 µT, and a
/// value near f64::MAX overflows the interpolation to infinity).
pub const MAX_MAP_FIELD_UT: f64 = 1e6;
/// Largest coordinate in a map (origin, heights), m.
pub const MAX_MAP_COORD_M: f64 = 1e6;
/// Node spacing range, m, and the least gap between layers: the interpolant's
/// gradient divides by both.
pub const MIN_MAP_RESOLUTION_M: f64 = 1e-6;
pub const MAX_MAP_RESOLUTION_M: f64 = 1e3;

/// The grid a map file's metadata declares, validated.
#[derive(Debug)]
pub(super) struct Header {
    pub(super) origin_m: [f64; 2],
    pub(super) resolution_m: f64,
    pub(super) nx: usize,
    pub(super) ny: usize,
    pub(super) heights_m: Vec<f64>,
}

impl Header {
    pub(super) fn parse(meta: &BTreeMap<String, String>) -> std::result::Result<Self, String> {
        let get = |k: &str| meta.get(k).ok_or_else(|| format!("metadata lacks '{k}'"));
        if get("frame_id")? != "map" || get("units")? != "uT" {
            return Err(format!(
                "map is in frame '{}' with units '{}'; expected 'map' and 'uT'",
                get("frame_id")?,
                get("units")?
            ));
        }
        let list = |k: &str| -> std::result::Result<Vec<f64>, String> {
            get(k)?
                .split(',')
                .map(|s| s.trim().parse::<f64>())
                .collect::<std::result::Result<_, _>>()
                .map_err(|_| format!("bad {k}"))
        };
        let count = |k: &str| -> std::result::Result<usize, String> {
            get(k)?
                .trim()
                .parse::<usize>()
                .map_err(|_| format!("'{k}' is not a whole number of nodes"))
        };
        let (origin, heights_m) = (list("origin_m")?, list("heights_m")?);
        let resolution_m = get("resolution_m")?
            .parse::<f64>()
            .map_err(|_| "'resolution_m' is not a number".to_string())?;
        let (nx, ny) = (count("nx")?, count("ny")?);
        let coordinate = |v: &f64| v.abs() <= MAX_MAP_COORD_M;
        if origin.len() != 2
            || !origin.iter().all(coordinate)
            || !(MIN_MAP_RESOLUTION_M..=MAX_MAP_RESOLUTION_M).contains(&resolution_m)
            || nx < 2
            || ny < 2
        {
            return Err(format!("origin must be within ±{MAX_MAP_COORD_M} m, resolution in [{MIN_MAP_RESOLUTION_M}, {MAX_MAP_RESOLUTION_M}] m, with at least 2 × 2 nodes"));
        }
        if heights_m.is_empty()
            || heights_m
                .windows(2)
                .any(|w| !(MIN_MAP_RESOLUTION_M..=f64::INFINITY).contains(&(w[1] - w[0])))
            || !heights_m.iter().all(coordinate)
        {
            return Err(format!(
                "heights must be within ±{MAX_MAP_COORD_M} m and increasing by at least {MIN_MAP_RESOLUTION_M} m"
            ));
        }
        // The far corner too: origin + (n − 1) · resolution.
        let far = |o: f64, n: usize| o + (n - 1) as f64 * resolution_m;
        if !coordinate(&far(origin[0], nx)) || !coordinate(&far(origin[1], ny)) {
            return Err(format!("the grid reaches past ±{MAX_MAP_COORD_M} m"));
        }
        nx.checked_mul(ny)
            .and_then(|n| n.checked_mul(heights_m.len()))
            .filter(|&n| n <= MAX_MAP_NODES)
            .ok_or_else(|| {
                format!(
                    "{nx} × {ny} × {} nodes is more than a map may hold ({MAX_MAP_NODES})",
                    heights_m.len()
                )
            })?;
        Ok(Self {
            origin_m: [origin[0], origin[1]],
            resolution_m,
            nx,
            ny,
            heights_m,
        })
    }
}
