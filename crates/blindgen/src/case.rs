//! One blind case: conditions, true nominal values and hidden effects drawn from a seed, each effect's
//! magnitude log-uniform from the smallest this recording can reveal to 4× that, and the recording.

use crate::plant::{Drifting, Hidden, Nominal, Physics, WALL_TAU_NUISANCE_S};
use crate::rng::Rand;
use crate::session::{run, Kind, Recorded, Sample, Setup};

/// Effect ids the diagnosis library can name and their parameters (the `diagnose --json` contract).
pub const LIBRARY: [(&str, &[&str]); 9] = [
    ("valve_dead_time", &["load_s", "exhaust_s"]),
    ("spring_preload", &["dp_pa"]),
    ("quadratic_drag", &["c_nms2"]),
    ("pressure_sensor_lag", &["tau_s"]),
    ("speed_sensor_lag", &["tau_s"]),
    ("chamber_leak", &["area_m2"]),
    ("supply_pressure_offset", &["dp_pa"]),
    ("thermal_chamber", &["tau_s"]),
    ("output_shaft_load", &["torque_nm"]),
];

/// Effects outside the library (a diagnosis must call them `unexplained`).
pub const OUTSIDE: [&str; 4] = [
    "drift_loss_constant",
    "drift_brake_constant",
    "countershaft_ripple",
    "stick_slip",
];

/// What a case hides.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Class {
    /// No hidden effect: the nominal model with drawn parameters.
    Null,
    /// One effect of the diagnosis library.
    Single,
    /// Two library effects at once.
    Pair,
    /// One effect outside the library.
    Outside,
}

impl Class {
    /// The class as reports name it: `none`, `single`, `pair`, `outside`.
    pub fn name(&self) -> &'static str {
        match self {
            Class::Null => "none",
            Class::Single => "single",
            Class::Pair => "pair",
            Class::Outside => "outside",
        }
    }
}

/// A hidden effect with its true parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct Effect {
    /// Identifier of the effect (the diagnosis library's id for library effects).
    pub id: &'static str,
    /// Whether the diagnosis library has this effect.
    pub in_library: bool,
    /// True parameters in the diagnosis' names and units (library effects), or descriptive ones.
    pub params: Vec<(&'static str, f64)>,
    /// The magnitude drawn and the smallest this recording reveals (same unit: the first parameter's).
    pub magnitude: f64,
    /// The smallest magnitude this recording reveals ([`REVEAL_CHI2`]).
    pub smallest: f64,
}

/// Shape parameters of an effect that are drawn once per case (ratio, sign, harmonic, phase, scale).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Shape {
    ratio: f64,
    sign: f64,
    per_rev: f64,
    phase: f64,
    speed: f64,
}

/// A generated case.
#[derive(Debug, Clone)]
pub struct Case {
    /// Index of the case within the benchmark.
    pub index: u64,
    /// The case's own seed, derived from the benchmark seed and the index.
    pub seed: u64,
    /// The recording's conditions.
    pub setup: Setup,
    /// The true nominal parameters (within ±15 % of the configured ones).
    pub truth: Nominal,
    /// What the case hides.
    pub class: Class,
    /// The hidden effects with their true parameters.
    pub effects: Vec<Effect>,
    /// Everything the plant simulated with.
    pub physics: Physics,
    /// The recording: frames, noise-free samples, commands.
    pub recorded: Recorded,
    /// Replays run to find the smallest revealable magnitudes.
    pub replays: u32,
}

/// Signature energy (χ², noise units) a recording must carry, after the nominal parameters have absorbed
/// what they can, for an effect to count as revealed: a 5σ matched-filter detection.
pub const REVEAL_CHI2: f64 = 25.0;

/// A first guess of each effect's magnitude (only the start of the search).
fn guess(id: &str, kind: Kind) -> f64 {
    match id {
        "valve_dead_time" => 1e-3,
        "spring_preload" => 5e3,
        "quadratic_drag" => 5e-5,
        "pressure_sensor_lag" => 1e-3,
        "speed_sensor_lag" => 1e-3,
        "chamber_leak" => 1e-5,
        "supply_pressure_offset" => 5e3,
        "thermal_chamber" => 5e-4,
        "output_shaft_load" => {
            if kind == Kind::Bench {
                0.05
            } else {
                100.0
            }
        }
        "drift_loss_constant" | "drift_brake_constant" => 0.05,
        "countershaft_ripple" => 1.0,
        "stick_slip" => 1.0,
        _ => 1.0,
    }
}

/// Largest magnitude still taken as physical; an effect that needs more to be seen is redrawn.
fn cap(id: &str, kind: Kind) -> f64 {
    match id {
        "valve_dead_time" => 0.02,
        "spring_preload" => 1e5,
        "quadratic_drag" => 1e-2,
        "pressure_sensor_lag" | "speed_sensor_lag" => 0.02,
        "chamber_leak" => 1e-4,
        "supply_pressure_offset" => 1e5,
        "thermal_chamber" => 0.02,
        "output_shaft_load" => {
            if kind == Kind::Bench {
                5.0
            } else {
                2000.0
            }
        }
        "drift_loss_constant" | "drift_brake_constant" => 0.5,
        "countershaft_ripple" => 20.0,
        "stick_slip" => 30.0,
        _ => f64::INFINITY,
    }
}

/// Switch effect `id` at magnitude `m` into the hidden physics.
fn apply(fx: &mut Hidden, id: &str, m: f64, sh: &Shape) {
    match id {
        "valve_dead_time" => {
            fx.dead_load_s = m;
            fx.dead_exhaust_s = m * sh.ratio;
        }
        "spring_preload" => fx.preload_pa = m,
        "quadratic_drag" => fx.quad_drag_nms2 = m,
        "pressure_sensor_lag" => fx.p_lag_s = m,
        "speed_sensor_lag" => fx.w_lag_s = m,
        "chamber_leak" => fx.leak_m2 = m,
        "supply_pressure_offset" => fx.supply_dp_pa = sh.sign * m,
        "thermal_chamber" => fx.wall_tau_s = m,
        "output_shaft_load" => fx.output_load_nm = m,
        "drift_loss_constant" => fx.drift = Some((Drifting::LossConstant, sh.sign * m)),
        "drift_brake_constant" => fx.drift = Some((Drifting::BrakeConstant, sh.sign * m)),
        "countershaft_ripple" => fx.ripple = Some((m, sh.per_rev, sh.phase)),
        "stick_slip" => fx.stick = Some((m, sh.speed)),
        _ => {}
    }
}

fn params_of(id: &'static str, m: f64, sh: &Shape) -> Vec<(&'static str, f64)> {
    match id {
        "valve_dead_time" => vec![("load_s", m), ("exhaust_s", m * sh.ratio)],
        "spring_preload" => vec![("dp_pa", m)],
        "quadratic_drag" => vec![("c_nms2", m)],
        "pressure_sensor_lag" | "speed_sensor_lag" | "thermal_chamber" => vec![("tau_s", m)],
        "chamber_leak" => vec![("area_m2", m)],
        "supply_pressure_offset" => vec![("dp_pa", sh.sign * m)],
        "output_shaft_load" => vec![("torque_nm", m)],
        "drift_loss_constant" | "drift_brake_constant" => vec![("relative_change", sh.sign * m)],
        "countershaft_ripple" => vec![("amplitude_nm", m), ("per_rev", sh.per_rev)],
        "stick_slip" => vec![("breakaway_nm", m), ("speed_rad_s", sh.speed)],
        _ => vec![],
    }
}

/// Noise-free observations of the modelled samples (speeds (rad/s), pressure (Pa)) and, from the
/// reference replay, the standard deviation of each: sensor noise, quantisation, and the timing scatter
/// (sampling and stamp jitter) times the signal's slope.
fn observe(s: &Setup, base: &[Sample], rec: &Recorded) -> Vec<f64> {
    let mut y = Vec::new();
    for (b, r) in base.iter().zip(&rec.samples) {
        if !b.modelled {
            continue;
        }
        y.push(r.w_is);
        y.push(r.w_os);
        if s.pressure_sensor {
            y.push(r.p);
        }
    }
    y
}

fn sigmas(s: &Setup, base: &[Sample], rec: &Recorded) -> Vec<f64> {
    let rpm = std::f64::consts::PI / 30.0;
    let var_w = (s.speed_noise_rpm * rpm).powi(2) + (0.125 * rpm).powi(2) / 12.0;
    let var_p = (s.pressure_noise_kpa * 1000.0).powi(2) + 50.0f64.powi(2) / 12.0;
    let var_t = (s.sample_jitter_s.powi(2) + s.stamp_jitter_s.powi(2)) / 3.0;
    let sm = &rec.samples;
    let mut out = Vec::new();
    for (i, b) in base.iter().enumerate() {
        if !b.modelled {
            continue;
        }
        let (lo, hi) = (i.saturating_sub(1), (i + 1).min(sm.len() - 1));
        let dt = (sm[hi].t - sm[lo].t).max(1e-3);
        let slope = |f: fn(&Sample) -> f64| (f(&sm[hi]) - f(&sm[lo])) / dt;
        out.push((var_w + var_t * slope(|x| x.w_is).powi(2)).sqrt());
        out.push((var_w + var_t * slope(|x| x.w_os).powi(2)).sqrt());
        if s.pressure_sensor {
            out.push((var_p + var_t * slope(|x| x.p).powi(2)).sqrt());
        }
    }
    out
}

/// Energy of `d` outside the span of the columns `cols` (least squares, normal equations).
// The Gram matrix and its Cholesky factor are filled element by element: indices, not iterators.
#[allow(clippy::needless_range_loop)]
fn energy_outside(d: &[f64], cols: &[Vec<f64>]) -> f64 {
    let n = cols.len();
    let mut g = vec![vec![0.0; n]; n];
    let mut r = vec![0.0; n];
    for i in 0..n {
        for j in 0..n {
            g[i][j] = cols[i].iter().zip(&cols[j]).map(|(a, b)| a * b).sum();
        }
        r[i] = cols[i].iter().zip(d).map(|(a, b)| a * b).sum();
    }
    // Cholesky with a small ridge
    let tr: f64 = (0..n).map(|i| g[i][i]).sum::<f64>() / n.max(1) as f64;
    for i in 0..n {
        g[i][i] += 1e-10 * tr + 1e-300;
    }
    let mut l = vec![vec![0.0; n]; n];
    for i in 0..n {
        for j in 0..=i {
            let mut s = g[i][j];
            for kk in 0..j {
                s -= l[i][kk] * l[j][kk];
            }
            if i == j {
                l[i][i] = s.max(1e-300).sqrt();
            } else {
                l[i][j] = s / l[j][j];
            }
        }
    }
    let mut z = vec![0.0; n];
    for i in 0..n {
        let mut s = r[i];
        for kk in 0..i {
            s -= l[i][kk] * z[kk];
        }
        z[i] = s / l[i][i];
    }
    let mut c = vec![0.0; n];
    for i in (0..n).rev() {
        let mut s = z[i];
        for kk in i + 1..n {
            s -= l[kk][i] * c[kk];
        }
        c[i] = s / l[i][i];
    }
    let mut e = 0.0;
    for (k, dk) in d.iter().enumerate() {
        let mut fit = 0.0;
        for i in 0..n {
            fit += c[i] * cols[i][k];
        }
        e += (dk - fit).powi(2);
    }
    e
}

/// Mix a benchmark seed and a case index into the case's seed.
pub fn case_seed(seed: u64, index: u64) -> u64 {
    let mut x =
        seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ index.wrapping_mul(0xD1B5_4A32_D192_ED03);
    x ^= x >> 31;
    x = x.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x ^ (x >> 29)
}

/// The draws of a case made before any simulation: conditions, true nominal values, class.
#[derive(Debug, Clone)]
pub struct Draft {
    /// The recording's conditions.
    pub setup: Setup,
    /// The true nominal parameters.
    pub truth: Nominal,
    /// What the case hides.
    pub class: Class,
    shape: Shape,
    rand: Rand,
    seed: u64,
}

/// Draw case `index` of benchmark seed `seed` (cheap: no simulation).
pub fn draw(seed: u64, index: u64, length_s: f64) -> Draft {
    let cs = case_seed(seed, index);
    let mut r = Rand::new(cs);
    let kind = if r.chance(0.5) {
        Kind::Bench
    } else {
        Kind::Vehicle
    };
    let setup = Setup {
        kind,
        pressure_sensor: r.chance(0.5),
        split_high: r.chance(0.3),
        speed_noise_rpm: r.between(0.3, 0.8),
        pressure_noise_kpa: r.between(0.2, 0.5),
        sample_jitter_s: r.between(0.0, 5e-4),
        stamp_jitter_s: r.between(0.0, 8e-5),
        loss: r.between(0.0, 0.01),
        length_s,
        output_rpm: if kind == Kind::Bench && r.chance(0.3) {
            r.between(150.0, 400.0)
        } else {
            0.0
        },
        clutch_travel_s: r.between(0.10, 0.18),
        clutch_kiss_pct: r.between(70.0, 90.0),
        engine_tau_s: r.between(0.25, 0.45),
        idle_rpm: r.between(580.0, 640.0),
        seed: r.next_u64(),
    };
    let c = Nominal::CONFIG.to_array();
    let truth = Nominal::from_array(std::array::from_fn(|i| c[i] * r.between(0.85, 1.15)));
    let u = r.unit();
    let class = if u < 0.2 {
        Class::Null
    } else if u < 0.6 {
        Class::Single
    } else if u < 0.8 {
        Class::Pair
    } else {
        Class::Outside
    };
    let shape = Shape {
        ratio: r.between(0.5, 1.0),
        sign: if r.chance(0.7) { -1.0 } else { 1.0 },
        per_rev: (1 + r.index(3)) as f64,
        phase: r.between(0.0, std::f64::consts::TAU),
        speed: r.between(1.5, 4.0),
    };
    Draft {
        setup,
        truth,
        class,
        shape,
        rand: r,
        seed: cs,
    }
}

/// Draw and generate case `index` of benchmark seed `seed` with recordings of `length_s` seconds.
pub fn generate(seed: u64, index: u64, length_s: f64) -> Case {
    let Draft {
        mut setup,
        truth,
        class,
        shape,
        rand: mut r,
        seed: cs,
    } = draw(seed, index, length_s);
    let lib: Vec<&'static str> = LIBRARY.iter().map(|x| x.0).collect();
    let mut pool: Vec<&'static str> = match class {
        Class::Null => vec![],
        Class::Outside => OUTSIDE.to_vec(),
        _ => lib.clone(),
    };
    let want = match class {
        Class::Null => 0,
        Class::Single | Class::Outside => 1,
        Class::Pair => 2,
    };
    // a bench output load needs a turning output shaft
    let mut chosen: Vec<&'static str> = Vec::new();
    let base_phys = Physics {
        nom: truth,
        fx: Hidden {
            wall_tau_s: WALL_TAU_NUISANCE_S,
            ..Default::default()
        },
        length_s,
    };
    let mut replays = 0u32;
    let mut effects = Vec::new();
    // the recording without effects, its replay's observations, their sigmas, the nominal directions
    type Linearised = (Recorded, Vec<f64>, Vec<f64>, Vec<Vec<f64>>);
    let mut ctx: Option<Linearised> = None;
    while chosen.len() < want && !pool.is_empty() {
        let id = pool.remove(r.index(pool.len()));
        if id == "output_shaft_load" && setup.kind == Kind::Bench && setup.output_rpm == 0.0 {
            setup.output_rpm = r.between(150.0, 400.0);
            ctx = None;
        }
        if ctx.is_none() {
            // the recording without effects, its noise-free replay and the nominal directions
            let base = run(&setup, &base_phys, None);
            let rep0 = run(&setup, &base_phys, Some(&base.script));
            let y0 = observe(&setup, &base.samples, &rep0);
            let sig = sigmas(&setup, &base.samples, &rep0);
            let mut cols = Vec::new();
            for j in 0..5 {
                let mut x = truth.to_array();
                x[j] *= 1.02;
                let ph = Physics {
                    nom: Nominal::from_array(x),
                    ..base_phys
                };
                let yj = observe(&setup, &base.samples, &run(&setup, &ph, Some(&base.script)));
                cols.push(
                    yj.iter()
                        .zip(&y0)
                        .zip(&sig)
                        .map(|((a, b), s)| (a - b) / s)
                        .collect::<Vec<f64>>(),
                );
            }
            replays += 7;
            ctx = Some((base, y0, sig, cols));
        }
        let (base, y0, sig, cols) = ctx.as_ref().unwrap();
        let signature = |m: f64| {
            let mut ph = base_phys;
            apply(&mut ph.fx, id, m, &shape);
            let y = observe(&setup, &base.samples, &run(&setup, &ph, Some(&base.script)));
            let d: Vec<f64> = y
                .iter()
                .zip(y0)
                .zip(sig)
                .map(|((a, b), s)| (a - b) / s)
                .collect();
            energy_outside(&d, cols)
        };
        let mut m = guess(id, setup.kind);
        let mut ok = false;
        for _ in 0..4 {
            let e = signature(m);
            replays += 1;
            if e.is_nan() || e <= 1e-12 {
                break;
            }
            let next = m * (REVEAL_CHI2 / e).sqrt();
            let close = (next / m - 1.0).abs() < 0.1;
            m = next.min(cap(id, setup.kind) * 1.5);
            if close {
                ok = true;
                break;
            }
            ok = true;
        }
        if !ok || m.is_nan() || m > cap(id, setup.kind) {
            continue;
        }
        let smallest = m;
        let magnitude = r.log_between(smallest, 4.0 * smallest);
        chosen.push(id);
        effects.push(Effect {
            id,
            in_library: lib.contains(&id),
            params: params_of(id, magnitude, &shape),
            magnitude,
            smallest,
        });
    }
    let class = if effects.len() < want {
        // nothing drawable was revealed by this recording: a null case
        effects.clear();
        Class::Null
    } else {
        class
    };
    let mut physics = base_phys;
    for e in &effects {
        apply(&mut physics.fx, e.id, e.magnitude, &shape);
    }
    let recorded = run(&setup, &physics, None);
    Case {
        index,
        seed: cs,
        setup,
        truth,
        class,
        effects,
        physics,
        recorded,
        replays,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn projection_removes_what_the_columns_explain() {
        let cols = vec![vec![1.0, 0.0, 0.0], vec![0.0, 1.0, 0.0]];
        assert!((energy_outside(&[3.0, -2.0, 0.5], &cols) - 0.25).abs() < 1e-9);
    }
}
