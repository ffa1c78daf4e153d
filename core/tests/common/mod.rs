//! Shared by the native and the wasm fingerprint tests.
use catheter_core::protocol::{self, ProtocolSet};
use catheter_core::rig::effects::Effects;
use catheter_core::rig::{RigParams, Twin};

/// The reference run: three test-protocol trials on a twin with effects that exercise every
/// transcendental (lens distortion, camera rotation, drift, noise) as well as the nominal
/// hysteresis. Returns the fingerprint of all rows.
pub fn reference_fingerprint() -> u64 {
    let effects = Effects::parse("hysteresis,lens_distortion,camera_rotation,drift:ramp_s=30,noise,latency,backlash").unwrap();
    let mut twin = Twin::new(RigParams::with_effects(&effects), 42);
    let mut fp = catheter_core::log::Fingerprint::new();
    for spec in protocol::generate(ProtocolSet::Test, 3, 7) {
        for r in twin.run_trial(&spec).samples {
            for v in [r.t_s, r.servo1_deg, r.servo3_deg, r.x_mm, r.y_mm] {
                fp.add_f64(v);
            }
        }
    }
    fp.finish()
}

/// The fingerprint the native build computed, committed beside the tests.
pub const EXPECTED: &str = include_str!("../data/twin_fingerprint.txt");
