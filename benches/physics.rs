//! Physics benchmark: one engagement simulation with the fast event-driven model against the SciPy
//! LSODA peer of the same equations (benches/peer_scipy.py), the tight-tolerance reference of the
//! thesis formulation for P, and the thesis' 400 × 198 probability map. Prints figures.
//!
//! `cargo bench --bench physics` (installs scipy with pip if it is missing).

use dogsync_physics::map::{self, Grid, MapSpec};
use dogsync_physics::numerical::{self, Case, Duty, Options, Start};
use dogsync_physics::params::{rpm_to_rad_s, Params, Rig};
use dogsync_physics::{analytical, reference};
use serde_json::json;
use std::io::Write;
use std::process::{Command, Stdio};
use std::time::Instant;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    v[v.len() / 2]
}

fn ensure_scipy() -> bool {
    let ok = |py: &str| {
        Command::new(py)
            .args(["-c", "import scipy, numpy"])
            .status()
            .map(|s| s.success())
            .unwrap_or(false)
    };
    if ok("python3") {
        return true;
    }
    eprintln!("scipy missing: pip install scipy");
    let _ = Command::new("python3")
        .args(["-m", "pip", "install", "--quiet", "scipy"])
        .status();
    ok("python3")
}

fn main() {
    let p = Params::thesis();
    let o = Options::default();
    let cases: Vec<(&str, Case)> = {
        let g = |n: u8| p.gear(n).unwrap();
        let w2 = |n: u8, rpm: f64| rpm_to_rad_s(rpm) / (g(n).i_sp * g(n).i_ma);
        vec![
            (
                "gear 5 bench, dw 3.6, p_amb (stats case)",
                Case::at_t1(g(5), Rig::Bench, 0.0, 3.6, 1.04e5),
            ),
            (
                "gear 1 vehicle, dw 2, 3 bar",
                Case::at_t1(g(1), Rig::Vehicle, 0.0, 2.0, 3e5),
            ),
            (
                "gear 5 vehicle 6 rpm, dw -0.3, 4 bar",
                Case::at_t1(g(5), Rig::Vehicle, w2(5, 6.0), -0.3, 4e5),
            ),
            (
                "gear 3 vehicle 50 rpm, dw 0.5, 2 bar",
                Case::at_t1(g(3), Rig::Vehicle, w2(3, 50.0), 0.5, 2e5),
            ),
            (
                "gear 1 vehicle 9 rpm, from t0, dw 7.3, 4.9 bar",
                Case {
                    gear: g(1),
                    rig: Rig::Vehicle,
                    w2_rad_s: w2(1, 9.0),
                    start: Start::T0,
                    dw0_rad_s: 7.28,
                    p0_pa: 4.9e5,
                    duty: Duty::Const(0.0),
                },
            ),
        ]
    };
    // SciPy peer request: identical derived constants
    let pp = json!({
        "sigma": p.numerics.sigma, "k_f": p.dog.k_f_n_m, "d_f": p.dog.d_f_ns_m, "m2": p.dog.m2_kg,
        "f_act": p.dog.f_act_n, "arm": p.face_friction_arm(), "p_amb": p.pneumatics.p_amb_pa,
        "p_sup": p.pneumatics.p_sup_pa, "kappa": p.pneumatics.kappa, "r_gas": p.pneumatics.r_gas_j_kgk,
        "t_sup": p.pneumatics.t_sup_k, "v_csb": p.pneumatics.v_csb_m3, "a_load": p.pneumatics.a_load_m2,
        "a_exh": p.pneumatics.a_exh_m2, "v1": p.dog.v1_m_s, "p_min": analytical::p_min(&p),
        "z": p.dog.z_teeth as f64,
    });
    let jcases: Vec<_> = cases
        .iter()
        .map(|(_, c)| {
            let off = if c.start == Start::T1 { p.dog.t_fly_s } else { 0.0 };
            json!({
                "t1": p.dog.t_fly_s - off, "t_end": o.t_end_s - off, "dw0": c.dw0_rad_s, "w2": c.w2_rad_s,
                "p0": c.p0_pa, "u": 0.0, "j1": p.j1(&c.gear), "j2": p.j2(&c.gear, c.rig), "i_ma": c.gear.i_ma,
                "a": p.losses.a_nm, "b": p.losses.b_nms_rad, "cb": p.losses.c_csb_nm_pa,
            })
        })
        .collect();
    let have_scipy = ensure_scipy();
    let run_peer = |rtol: f64| -> Option<serde_json::Value> {
        if !have_scipy {
            return None;
        }
        let script = concat!(env!("CARGO_MANIFEST_DIR"), "/benches/peer_scipy.py");
        let req =
            json!({"params": pp, "cases": jcases, "repeat": 5, "rtol": rtol, "atol": rtol * 1e-3});
        let mut child = Command::new("python3")
            .arg(script)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .spawn()
            .ok()?;
        child
            .stdin
            .take()?
            .write_all(req.to_string().as_bytes())
            .ok()?;
        let out = child.wait_with_output().ok()?;
        serde_json::from_slice::<serde_json::Value>(&out.stdout).ok()
    };
    if !have_scipy {
        eprintln!("SciPy peer unavailable: ratio not measured");
    }

    // fast model: median and min over 21 batches of 200 simulations each
    let mut p_ref = Vec::new();
    let mut fast = Vec::new();
    for (_, c) in &cases {
        p_ref.push(reference::engage(&p, c, &o, 1e-10).p_engage);
        let mut f = numerical::engage(&p, c, &o);
        let mut batches = Vec::new();
        for _ in 0..21 {
            let t = Instant::now();
            for _ in 0..200 {
                f = numerical::engage(&p, std::hint::black_box(c), &o);
            }
            batches.push(t.elapsed().as_secs_f64() / 200.0);
        }
        let mn = batches.iter().cloned().fold(f64::INFINITY, f64::min);
        fast.push((f.p_engage, median(batches), mn));
    }
    println!("one engagement simulation: fast event-driven model vs SciPy LSODA (same equations), wall time per simulation");
    println!("P_ref: DOPRI5 of the thesis formulation at rtol 1e-10; LSODA atol = rtol * 1e-3 (scaled per state)");
    let mut headline: Option<(f64, f64, f64)> = None;
    for rtol in [1e-3, 1e-4, 1e-6] {
        let Some(peer) = run_peer(rtol) else { break };
        println!();
        println!("LSODA rtol {rtol:e}");
        println!(
            "{:<48} {:>8} {:>8} {:>8} {:>10} {:>10} {:>8} {:>8}",
            "case", "P_ref", "P_fast", "P_lsoda", "fast [us]", "lsoda [ms]", "ratio", "ratio*"
        );
        let (mut rm, mut rn, mut tl_all) = (Vec::new(), Vec::new(), Vec::new());
        let mut worst: f64 = 0.0;
        for (k, (name, _)) in cases.iter().enumerate() {
            let v = &peer["results"][k];
            let (pl, tl) = (
                v["P"].as_f64().unwrap_or(f64::NAN),
                v["median_s"].as_f64().unwrap_or(f64::NAN),
            );
            let tlmin = v["min_s"].as_f64().unwrap_or(tl);
            worst = worst.max((pl - p_ref[k]).abs());
            let (pf, tf, tfmin) = fast[k];
            rm.push(tl / tf);
            rn.push(tlmin / tfmin);
            tl_all.push(tl);
            println!(
                "{:<48} {:>8.5} {:>8.5} {:>8.5} {:>10.2} {:>10.2} {:>8.0} {:>8.0}",
                name,
                p_ref[k],
                pf,
                pl,
                tf * 1e6,
                tl * 1e3,
                tl / tf,
                tlmin / tfmin
            );
        }
        let fm = median(fast.iter().map(|f| f.1).collect());
        println!(
            "median: fast {:.2} us, LSODA {:.2} ms, ratio of medians {:.0}x (median per-case ratio {:.0}x; ratio* = min/min {:.0}x); LSODA worst |P - P_ref| {:.1e}",
            fm * 1e6,
            median(tl_all.clone()) * 1e3,
            median(tl_all.clone()) / fm,
            median(rm.clone()),
            median(rn.clone()),
            worst
        );
        if worst <= 0.005 && headline.is_none() {
            headline = Some((rtol, median(tl_all) / fm, worst));
        }
    }
    let fw = fast
        .iter()
        .zip(&p_ref)
        .map(|(f, r)| (f.0 - r).abs())
        .fold(0.0, f64::max);
    println!("fast model worst |P - P_ref| {fw:.1e}");
    if let Some((rtol, ratio, _)) = headline {
        println!("=> at the same P (fast and LSODA within 0.005 of P_ref; loosest such LSODA rtol = {rtol:e}): ratio of medians {ratio:.0}x (target >= 1000x)");
    }

    // the thesis' 400 x 198 map (gear 1, vehicle, not moving, Δω 0..12, p_amb..5 bar)
    let spec = MapSpec {
        gear: p.gear(1).unwrap(),
        rig: Rig::Vehicle,
        w_is4_rpm: 0.0,
        start: Start::T1,
        dw: Grid {
            lo: 0.0,
            hi: 12.0,
            n: 400,
        },
        p: Grid {
            lo: 1.04e5,
            hi: 5e5,
            n: 198,
        },
        options: o.clone(),
    };
    let mut times = Vec::new();
    for _ in 0..3 {
        let t = Instant::now();
        let m = map::compute(&p, &spec, &|_| {});
        std::hint::black_box(&m);
        times.push(t.elapsed().as_secs_f64());
    }
    println!(
        "map 400 x 198 (79200 simulations), {} threads: median {:.3} s (target <= 3 s)",
        rayon::current_num_threads(),
        median(times)
    );
}
