//! Benchmark: full diagnosis (identification, every candidate of the library with multi-start refits,
//! pairs, held-out judging) of a 60 s bench recording with a pressure sensor, and of 60 s of closed-loop
//! synchronizations recorded by dogsync (config/sync/), from the candump bytes. Target ≤ 5 s.

use dogsync_diagnose::judge::{diagnose, diagnose_rig};
use dogsync_diagnose::Recording;
use dogsync_physics::params::Params;
use dogsync_plant::bench::{generate, to_candump, BenchConfig};
use std::time::Instant;

fn main() {
    let p = Params::thesis();
    for (name, toml) in [
        ("null (no hidden effect)", "[session]\nseed = 11\nduration_s = 60.0\n"),
        (
            "valve dead time",
            "[session]\nseed = 21\nduration_s = 60.0\n[effects.valve_dead_time]\nload_s = 0.0003\nexhaust_s = 0.0002\n",
        ),
        (
            "thermal chamber",
            "[session]\nseed = 29\nduration_s = 60.0\n[effects.thermal_chamber]\ntau_s = 0.0006\n",
        ),
    ] {
        let cfg = BenchConfig::from_toml_str(toml, name).expect("scenario");
        let (frames, _) = generate(&p, &cfg);
        let log = to_candump(&frames, "vcan1").expect("encode");
        let t0 = Instant::now();
        let (rec, _) = Recording::from_candump(&log[..], name).expect("read");
        let d = diagnose(&rec, &p).expect("diagnose");
        let secs = t0.elapsed().as_secs_f64();
        println!(
            "diagnose 60 s recording, {name}: {secs:.2} s (target <= 5 s), {} candidates + {} pairs, verdict {} {:?}",
            d.candidates.len(),
            d.pairs.len(),
            d.verdict,
            d.effects.iter().map(|e| e.id.as_str()).collect::<Vec<_>>()
        );
    }
    closed_loop(&p);
}

/// 60 s of recorded synchronizations (launches and upshifts) with the thesis synchronizer.
fn closed_loop(p: &Params) {
    use dogsync::replay::closed_loop::to_candump;
    use dogsync::replay::session::{record, SyncSessionConfig};
    use dogsync_sync::lut::{default_path, Lut};
    use dogsync_sync::synchronizer::Thesis;
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let lut = Lut::load(&default_path(&dir.join("config/lut"), p), p).expect("committed LUT");
    for name in ["null", "dead_time", "leak", "output_load"] {
        let cfg = SyncSessionConfig::load(&dir.join(format!("config/sync/{name}.toml")))
            .expect("session");
        let ctl = Thesis::thesis(p, &lut, cfg.session.rig).expect("controller");
        let frames = record(
            p,
            Box::new(ctl),
            &cfg,
            std::time::Duration::from_secs(1_702_468_800),
        )
        .expect("record");
        let log = to_candump(&frames);
        let t0 = Instant::now();
        let (rec, _) = Recording::from_candump(&log[..], name).expect("read");
        let d = diagnose_rig(&rec, p, cfg.session.rig).expect("diagnose");
        let secs = t0.elapsed().as_secs_f64();
        println!(
            "diagnose 60 s of closed-loop synchronizations, {name} ({} segments): {secs:.2} s (target <= 5 s), {} candidates + {} pairs, verdict {} {:?}",
            d.segments,
            d.candidates.len(),
            d.pairs.len(),
            d.verdict,
            d.effects.iter().map(|e| e.id.as_str()).collect::<Vec<_>>()
        );
    }
}
