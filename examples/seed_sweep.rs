use dogsync_diagnose::judge::diagnose;
use dogsync_diagnose::Recording;
use dogsync_physics::params::Params;
use dogsync_plant::bench::{generate, BenchConfig};
fn main() {
    let p = Params::thesis();
    let seeds: Vec<u64> = vec![101, 202, 303];
    for f in std::env::args().skip(1) {
        let text = std::fs::read_to_string(&f).unwrap();
        for s in &seeds {
            let mut cfg = BenchConfig::from_toml_str(&text, &f).unwrap();
            cfg.session.seed = *s;
            let (frames, _) = generate(&p, &cfg);
            let rec = Recording::from_bench_frames(&frames).unwrap();
            let d = diagnose(&rec, &p).unwrap();
            let rms: Vec<String> = d
                .whiteness
                .iter()
                .map(|w| format!("{:.2}", w.rms_ratio))
                .collect();
            println!(
                "{:40} seed {:4} {:12} {:?} rms {:?}",
                f,
                s,
                d.verdict,
                d.effects
                    .iter()
                    .map(|e| (
                        e.id.clone(),
                        e.params
                            .values()
                            .map(|v| format!("{v:.3e}"))
                            .collect::<Vec<_>>()
                    ))
                    .collect::<Vec<_>>(),
                rms
            );
        }
    }
}
