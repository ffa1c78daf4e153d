use catheter_core::{protocol, rig::*};
fn env(k: &str, d: f64) -> f64 { std::env::var(k).ok().map(|s| s.parse().unwrap()).unwrap_or(d) }
fn main() {
    let mut p = RigParams::default();
    if std::env::var("D").is_ok() {
    p.magnet_height_m = env("D", 0.02);
    p.magnet_pos_m[1] = env("YM", -0.21);
    p.mount_offset_deg = env("ALPHA", -45.0);
    let side = env("SIDE", 0.015);
    p.magnet_moment_am2 = 1.15e6 * side * side * side;
    p.camera.origin_mm[1] = env("OY", 128.0);
    }
    if std::env::var("MU").is_ok() {
        p.catheter.plate_mu = env("MU", 0.0);
        p.catheter.creep_ratio = env("CREEP", 0.0);
        p.catheter.creep_time_s = env("CREEPS", 1.5);
    }
    let mut t = Twin::new(p.clone(), 1);
    for spec in &protocol::hysteresis_test_paths() {
        let log = t.run_trial(spec);
        let s = log.samples.last().unwrap();
        println!("{:14} n={:3} end ({:.2}, {:.2}) cmd {:.1}", spec.name, log.samples.len(), s.x_mm, s.y_mm, s.servo1_deg);
    }
    p.catheter.plate_mu = 0.0; p.catheter.creep_ratio = 0.0;
    for s3 in [0.0, 22.0, 44.0, 66.0, 88.0] { if std::env::var("NOWS").is_ok() { break; }
        let mut t = Twin::new(p.clone(), 1);
        t.reset(ServoCommand::new(-175.0, s3));
        print!("s3={s3:3}: ");
        let mut a = -175.0;
        while a <= 85.0 {
            let last = t.step(ServoCommand::new(a, s3));
            if (a as i64 + 175) % 20 == 0 { print!("({:.0},{:.0},{:.0}) ", a, last[0], last[1]); }
            a += 2.0;
        }
        println!();
    }
}
