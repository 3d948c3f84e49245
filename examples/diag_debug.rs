//! Debug: print segments and the nominal model's residuals of a recording.
use dogsync::diagnose::fit::Ctx;
use dogsync::diagnose::identify::identify;
use dogsync::diagnose::Recording;
use dogsync::params::Params;
fn main() {
    let path = std::env::args().nth(1).unwrap();
    let show: usize = std::env::args()
        .nth(2)
        .map(|s| s.parse().unwrap())
        .unwrap_or(0);
    let (rec, _) = Recording::load(std::path::Path::new(&path)).unwrap();
    let p = Params::thesis();
    let id = identify(&rec, &p).unwrap();
    let ctx = Ctx::new(&rec, &id.consts, id.noise);
    println!("noise {:?}", id.noise);
    for (k, s) in id.segments.iter().enumerate() {
        let r = ctx.resid(&id.refined.params, s);
        let rms = (r.sse() / r.n() as f64).sqrt();
        println!(
            "seg {k}: {:.3}-{:.3} s n={} rms={rms:.2} status0={:?}",
            rec.t[s.i0],
            rec.t[s.i1 - 1],
            s.len(),
            rec.status.as_ref().map(|st| st[s.i0])
        );
        if k == show {
            for i in 0..s.len() {
                let j = s.i0 + i;
                println!("  t={:.4} duty={:.2} w={:.3} wsim={:.3} rw={:.2} p={:.0} psim={:.0} rp={:.2} st={:?}", rec.t[j], rec.duty_at(rec.t[j]), rec.w_is[j], r.sim.w_is[i], r.w[i], rec.p.as_ref().map(|p| p[j]).unwrap_or(0.0), r.sim.p[i], r.p.get(i).copied().unwrap_or(0.0), rec.status.as_ref().map(|st| st[j]));
            }
        }
    }
}
