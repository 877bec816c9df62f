//! The named sensor models, with the datasheet figures they come from.
//!
//! Where a datasheet gives no figure (drift for most parts), the value is marked
//! as an assumption and sized from the range for the class of part
//! ("tens of nT to µT for consumer parts"); override it with a model file.

use super::{Drift, SensorModel, TemperatureProfile};

/// The names `--sensor-model` accepts besides `ideal` and a file.
pub const BUILTIN_NAMES: [&str; 4] = ["rm3100", "mmc5983ma", "lis3mdl", "bmm150"];

/// The named model, if `name` is one.
pub fn builtin(name: &str) -> Option<SensorModel> {
    Some(match name {
        "rm3100" => rm3100(),
        "mmc5983ma" => mmc5983ma(),
        "lis3mdl" => lis3mdl(),
        "bmm150" => bmm150(),
        _ => return None,
    })
}

/// PNI RM3100 at cycle count 200: ~15 nT RMS noise, 75 LSB/µT (13.3 nT/LSB),
/// ±800 µT, ~147 Hz for all three axes, which are measured one after another
/// (RM3100 datasheet; noise also Regoli et al. 2018). Bias tempco ~0.5 nT/°C
/// (datasheet, preliminary). No random walk is specified: none is modelled.
fn rm3100() -> SensorModel {
    SensorModel {
        name: "rm3100".into(),
        noise_rms_ut: [0.015; 3],
        lsb_ut: 1.0 / 75.0,
        range_ut: [800.0; 3],
        rate_hz: Some(147.0),
        sequential_axes: true,
        drift: Drift {
            random_walk_ut_per_sqrt_s: [0.0; 3],
            tempco_ut_per_c: [0.0005; 3],
        },
        temperature: TemperatureProfile::default(),
    }
}

/// MEMSIC MMC5983MA: 18 bit, 6.25 nT/LSB, ~40 nT RMS, ±800 µT, up to 1 kHz
/// (datasheet). Its SET/RESET cycle removes the offset and its drift, so none is
/// modelled. Sampled every physics step (its 1 kHz is above the step rate).
fn mmc5983ma() -> SensorModel {
    SensorModel {
        name: "mmc5983ma".into(),
        noise_rms_ut: [0.040; 3],
        lsb_ut: 0.00625,
        range_ut: [800.0; 3],
        rate_hz: None,
        sequential_axes: false,
        drift: Drift::default(),
        temperature: TemperatureProfile::default(),
    }
}

/// ST LIS3MDL at ±4 G: 6842 LSB/G (100 µT / 6842 = 14.6 nT/LSB), full scale
/// ±400 µT, RMS noise 3.2 mG x/y and 4.1 mG z in ultra-high-performance mode
/// (datasheet table 3: 0.32 / 0.41 µT), ODR 80 Hz (the fastest of the ordinary
/// rates). Drift is an assumption: 10 nT/°C and a 2 nT/√s random walk, within
/// "tens of nT to µT" for consumer parts.
fn lis3mdl() -> SensorModel {
    SensorModel {
        name: "lis3mdl".into(),
        noise_rms_ut: [0.32, 0.32, 0.41],
        lsb_ut: 100.0 / 6842.0,
        range_ut: [400.0; 3],
        rate_hz: Some(80.0),
        sequential_axes: false,
        drift: Drift {
            random_walk_ut_per_sqrt_s: [0.002; 3],
            tempco_ut_per_c: [0.01; 3],
        },
        temperature: TemperatureProfile::default(),
    }
}

/// Bosch BMM150: ~0.3 µT resolution, ±1300 µT (x, y) and ±2500 µT (z)
/// (datasheet). Noise is an assumption, the resolution's order (0.3 µT RMS); rate
/// 30 Hz, also assumed (the part's regular presets run at 10–30 Hz). Drift as for
/// the LIS3MDL (assumed).
fn bmm150() -> SensorModel {
    SensorModel {
        name: "bmm150".into(),
        noise_rms_ut: [0.3; 3],
        lsb_ut: 0.3,
        range_ut: [1300.0, 1300.0, 2500.0],
        rate_hz: Some(30.0),
        sequential_axes: false,
        drift: Drift {
            random_walk_ut_per_sqrt_s: [0.002; 3],
            tempco_ut_per_c: [0.01; 3],
        },
        temperature: TemperatureProfile::default(),
    }
}
