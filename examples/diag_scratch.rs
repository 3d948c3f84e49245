use dogsync::diagnose::judge::diagnose;
use dogsync::diagnose::Recording;
use dogsync::params::Params;
use dogsync::plant::bench::{generate, BenchConfig};
fn main() {
    let p = Params::thesis();
    let text = std::env::args().nth(1).map(|f| std::fs::read_to_string(f).unwrap()).unwrap_or_default();
    let full = std::env::args().nth(2).is_some();
    let cfg = BenchConfig::from_toml_str(&text, "arg").unwrap();
    let (frames, _sum) = generate(&p, &cfg);
    let rec = Recording::from_bench_frames(&frames).unwrap();
    let d = diagnose(&rec, &p).unwrap();
    if full {
        println!("{}", serde_json::to_string_pretty(&d).unwrap());
    }
    println!("VERDICT {} effects {:?} secs {:.2}", d.verdict, d.effects.iter().map(|e| (e.id.clone(), e.params.clone())).collect::<Vec<_>>(), d.seconds);
    println!("nominal held rmse {:.3}  final {:.3}", d.nominal_heldout.rmse, d.final_heldout.rmse);
    for c in &d.candidates { println!("  {:24} gain {:8.1} z {:6.1} dbic {:8.1} {:?} acc {}", c.id, c.heldout_loglik_gain, c.z, c.delta_bic, c.params, c.accepted); }
    for c in &d.pairs { println!("  pair {:24} gain {:8.1} z {:6.1} dbic {:8.1} {:?} acc {}", c.id, c.heldout_loglik_gain, c.z, c.delta_bic, c.params, c.accepted); }
    for w in &d.whiteness { println!("  white {} q {:.1} q99 {:.1} rms {:.3}", w.signal, w.ljung_box_q, w.q99, w.rms_ratio); }
    for w in &d.final_whiteness { println!("  final white {} q {:.1} q99 {:.1} rms {:.3}", w.signal, w.ljung_box_q, w.q99, w.rms_ratio); }
    for l in &d.located { println!("  located {} {} {:.2} n {}", l.signal, l.phase, l.rms_ratio, l.samples); }
    for x in &d.duty_xcorr { println!("  xcorr {:?}", x); }
    println!("{}", d.explanation);
}
