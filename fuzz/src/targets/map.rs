//! Map MCAP: read and validate, then interpolate inside, on the edges and outside
//! (`sample_at` clamps), as the localizers do.

use estimator::map::GridMap;

use super::{kind_of, Outcome};

pub const DICTIONARY: &[&str] = &[
    "magsim_map",
    "grid",
    "sigma",
    "format",
    "magsim grid map 1",
    "frame_id",
    "map",
    "units",
    "uT",
    "origin_m",
    "resolution_m",
    "nx",
    "ny",
    "heights_m",
    "layout",
    "source",
    "truth",
    "gp",
    "0,0",
    "0.1,0.2",
    "nan",
    "inf",
    "-0",
    "1e308",
    "18446744073709551615",
    "4294967296",
    "\u{0}\u{0}\u{0}\u{0}",
    "\u{ff}\u{ff}\u{ff}\u{ff}",
];

pub fn run(data: &[u8]) -> Outcome {
    let map = match GridMap::from_bytes(data) {
        Ok(m) => m,
        Err(e) => return kind_of(&e),
    };
    let [[x0, x1], [y0, y1]] = map.extent();
    let (z0, z1) = (map.heights_m[0], map.heights_m[map.heights_m.len() - 1]);
    for p in [
        [x0, y0, z0],
        [x1, y1, z1],
        [(x0 + x1) / 2.0, (y0 + y1) / 2.0, (z0 + z1) / 2.0],
        [x0 - 1.0, y1 + 1.0, z1 + 1.0],
    ] {
        let s = map.sample_at(p);
        assert!(
            s.b_ut.iter().chain(s.grad.iter()).all(|v| v.is_finite()) && s.sigma_ut.is_finite(),
            "a valid map interpolates to finite values at {p:?}: {s:?}"
        );
    }
    "Ok".into()
}
