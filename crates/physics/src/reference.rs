//! Reference integration of the thesis formulation of the numerical model (eq 30–45 with the sigmoid
//! sgn (58) and the contact spring-damper ODE), by an adaptive Dormand–Prince 5(4) integrator at tight
//! tolerance. Slow (tens of ms per case) and trusted: the yardstick for [`crate::numerical`].

use crate::analytical;
use crate::numerical::{Case, Options, Start};
use crate::params::Params;
use crate::pneumatics::dpdt;
use std::f64::consts::PI;

/// Result of one reference simulation.
#[derive(Debug, Clone, PartialEq)]
pub struct RefOutcome {
    /// Engagement probability (eq 24, 45).
    pub p_engage: f64,
    /// Relative turning after face contact (rad) (eq 45).
    pub dphi_max_rad: f64,
    /// Mismatch speed at face contact t1 (rad/s).
    pub dw1_rad_s: f64,
    /// Chamber pressure at face contact t1 [Pa, absolute].
    pub p1_pa: f64,
    /// Accepted and rejected steps.
    pub steps: (usize, usize),
}

/// Sigmoid sgn(x) ≈ 2/(1 + e^(−σx)) − 1 (eq 58).
#[inline]
pub fn sgn_sigmoid(x: f64, sigma: f64) -> f64 {
    2.0 / (1.0 + (-sigma * x).exp()) - 1.0
}

const N: usize = 6; // ω1, ω2, θ1−θ2 (after t1), x = s − s1, ṡ, p

struct Rhs<'a> {
    p: &'a Params,
    c: &'a Case,
    j1: f64,
    j2: f64,
    arm: f64,
    a: f64,
    b: f64,
    cb: f64,
}

impl Rhs<'_> {
    fn f(&self, contact: bool, y: &[f64; N], u: f64) -> [f64; N] {
        let p = self.p;
        let sig = p.numerics.sigma;
        let (w1, w2, _th, x, v, pr) = (y[0], y[1], y[2], y[3], y[4], y[5]);
        // contact force (35): spring-damper while the faces touch
        let ff = if contact && x > 0.0 {
            (p.dog.k_f_n_m * x + p.dog.d_f_ns_m * v).max(0.0)
        } else {
            0.0
        };
        let dw = w1 - w2;
        let tf = self.arm * ff; // (36)
        let i_ma = self.c.gear.i_ma;
        let tcsb = self.cb * (pr - p.pneumatics.p_amb_pa).max(0.0); // (38)
        let tloss = self.a + self.b * i_ma * w1.abs(); // (37)
        let s_dw = sgn_sigmoid(dw, sig);
        let s_w1 = sgn_sigmoid(w1, sig);
        [
            (-s_dw * tf - s_w1 * i_ma * (tcsb + tloss)) / self.j1, // (30)
            s_dw * tf / self.j2,                                   // (31)
            if contact { dw } else { 0.0 },                        // (45)
            v,                                                     // (32)
            if contact {
                (p.dog.f_act_n - ff) / p.dog.m2_kg // (34)
            } else {
                0.0 // (32): constant v1 during free fly
            },
            dpdt(&p.pneumatics, pr, u), // (39)–(44)
        ]
    }
}

/// Integrate the thesis formulation (eq 30–45, sigmoid sgn of eq 58) with relative tolerance `rtol` (e.g. 1e-9).
pub fn engage(p: &Params, c: &Case, o: &Options, rtol: f64) -> RefOutcome {
    let t_fly = p.dog.t_fly_s;
    let offset = if c.start == Start::T1 { t_fly } else { 0.0 };
    let t_end = o.t_end_s - offset;
    let t1 = t_fly - offset;
    let rhs = Rhs {
        p,
        c,
        j1: p.j1(&c.gear),
        j2: p.j2(&c.gear, c.rig),
        arm: p.face_friction_arm(),
        a: if o.losses { p.losses.a_nm } else { 0.0 },
        b: if o.losses { p.losses.b_nms_rad } else { 0.0 },
        cb: if o.brake { p.losses.c_csb_nm_pa } else { 0.0 },
    };
    let v1 = p.dog.v1_m_s;
    let mut y = [
        c.w2_rad_s + c.dw0_rad_s,
        c.w2_rad_s,
        0.0,
        -v1 * t1,
        v1,
        c.p0_pa,
    ];
    // breakpoints: contact and duty switches
    let mut bps: Vec<f64> = c.duty.steps().iter().map(|s| s.0).collect();
    bps.push(t1);
    bps.push(t_end);
    bps.retain(|&b| b > 0.0 && b <= t_end);
    bps.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let pmin = analytical::p_min(p);
    let z = p.dog.z_teeth as f64;
    let full = (1.0 - pmin) * 2.0 * PI / z;
    let (mut th_min, mut th_max) = (0.0f64, 0.0f64);
    let mut dw1 = if t1 <= 0.0 { c.dw0_rad_s } else { f64::NAN };
    let mut p1 = if t1 <= 0.0 { c.p0_pa } else { f64::NAN };
    let mut t = 0.0;
    let mut h: f64 = 1e-7;
    let (mut acc, mut rej) = (0usize, 0usize);
    let atol = [1e-9, 1e-9, 1e-12, 1e-14, 1e-10, 1e-3];
    'outer: for &bp in &bps {
        let u = c.duty.at(0.5 * (t + bp).max(t));
        // phases are separated by breakpoints: the contact force switches on exactly at t1
        let contact = t >= t1 - 1e-15;
        while t < bp - 1e-15 {
            let hh = h.min(bp - t);
            let (yn, err) = dopri_step(&rhs, contact, &y, hh, u, rtol, &atol);
            if err <= 1.0 {
                t = if hh == bp - t { bp } else { t + hh };
                y = yn;
                acc += 1;
                th_min = th_min.min(y[2]);
                th_max = th_max.max(y[2]);
                if th_max - th_min >= full {
                    break 'outer;
                }
            } else {
                rej += 1;
            }
            let fac = if err == 0.0 {
                5.0
            } else {
                (0.9 * err.powf(-0.2)).clamp(0.2, 5.0)
            };
            h = (hh * fac).max(1e-12);
            if acc + rej > 50_000_000 {
                break 'outer;
            }
        }
        if (bp - t1).abs() < 1e-15 {
            dw1 = y[0] - y[1];
            p1 = y[5];
            y[3] = 0.0;
            h = h.min(1e-8);
        }
    }
    let dphi = th_max - th_min;
    RefOutcome {
        p_engage: (pmin + z * dphi / (2.0 * PI)).min(1.0),
        dphi_max_rad: dphi,
        dw1_rad_s: dw1,
        p1_pa: p1,
        steps: (acc, rej),
    }
}

/// One Dormand–Prince 5(4) step: (y_new, scaled error norm).
fn dopri_step(
    r: &Rhs,
    contact: bool,
    y: &[f64; N],
    h: f64,
    u: f64,
    rtol: f64,
    atol: &[f64; N],
) -> ([f64; N], f64) {
    const A: [[f64; 6]; 7] = [
        [0.0; 6],
        [0.2, 0.0, 0.0, 0.0, 0.0, 0.0],
        [3.0 / 40.0, 9.0 / 40.0, 0.0, 0.0, 0.0, 0.0],
        [44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0, 0.0, 0.0, 0.0],
        [
            19372.0 / 6561.0,
            -25360.0 / 2187.0,
            64448.0 / 6561.0,
            -212.0 / 729.0,
            0.0,
            0.0,
        ],
        [
            9017.0 / 3168.0,
            -355.0 / 33.0,
            46732.0 / 5247.0,
            49.0 / 176.0,
            -5103.0 / 18656.0,
            0.0,
        ],
        [
            35.0 / 384.0,
            0.0,
            500.0 / 1113.0,
            125.0 / 192.0,
            -2187.0 / 6784.0,
            11.0 / 84.0,
        ],
    ];
    const B5: [f64; 7] = [
        35.0 / 384.0,
        0.0,
        500.0 / 1113.0,
        125.0 / 192.0,
        -2187.0 / 6784.0,
        11.0 / 84.0,
        0.0,
    ];
    const B4: [f64; 7] = [
        5179.0 / 57600.0,
        0.0,
        7571.0 / 16695.0,
        393.0 / 640.0,
        -92097.0 / 339200.0,
        187.0 / 2100.0,
        1.0 / 40.0,
    ];
    let mut k = [[0.0; N]; 7];
    for s in 0..7 {
        let mut ys = *y;
        for (j, kj) in k.iter().enumerate().take(s) {
            let a = A[s][j];
            if a != 0.0 {
                for q in 0..N {
                    ys[q] += h * a * kj[q];
                }
            }
        }
        k[s] = r.f(contact, &ys, u);
    }
    let mut yn = *y;
    let mut err: f64 = 0.0;
    for q in 0..N {
        let mut d5 = 0.0;
        let mut d4 = 0.0;
        for s in 0..7 {
            d5 += B5[s] * k[s][q];
            d4 += B4[s] * k[s][q];
        }
        yn[q] = y[q] + h * d5;
        let sc = atol[q] + rtol * y[q].abs().max(yn[q].abs());
        err = err.max((h * (d5 - d4)).abs() / sc);
    }
    (yn, err)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::numerical::{self, Duty};
    use crate::params::rpm_to_rad_s;
    use crate::params::Rig;

    /// A case drawn from the whole domain: gears, rigs, vehicle speeds from standstill to moving,
    /// mismatch down to −ω2 (eq 48), pressures, both start times, exhaust / load / pulsed duty.
    fn random_case(p: &Params, r: &mut dogsync_base::rng::Rng) -> Case {
        let n = [1u8, 2, 3, 5, 6, 9, 12][(r.uniform() * 7.0) as usize % 7];
        let g = p.gear(n).unwrap();
        let rig = if r.uniform() < 0.5 {
            Rig::Bench
        } else {
            Rig::Vehicle
        };
        let rpm = [0.0, 3.0, 6.0, 9.0, 50.0, 600.0, 900.0][(r.uniform() * 7.0) as usize % 7];
        let w2 = rpm_to_rad_s(rpm) / (g.i_sp * g.i_ma);
        let dw = r.range((-w2).max(-4.0), 8.0);
        let p0 = r.range(p.pneumatics.p_amb_pa, 5e5);
        let start = if r.uniform() < 0.3 {
            Start::T0
        } else {
            Start::T1
        };
        let duty = match (r.uniform() * 3.0) as usize {
            0 => Duty::Const(0.0),
            1 => Duty::Steps(vec![(0.0, 1.0), (r.range(0.005, 0.08), 0.0)]),
            _ => Duty::Steps(vec![
                (0.0, 0.0),
                (r.range(0.0, 0.1), 1.0),
                (r.range(0.1, 0.2), 0.0),
            ]),
        };
        Case {
            gear: g,
            rig,
            w2_rad_s: w2,
            start,
            dw0_rad_s: dw,
            p0_pa: p0,
            duty,
        }
    }

    fn compare(p: &Params, c: &Case, o: &Options) -> f64 {
        let t0 = std::time::Instant::now();
        let r = engage(p, c, o, 1e-9);
        if t0.elapsed().as_secs_f64() > 0.1 {
            eprintln!(
                "slow reference {:?}: {c:?} steps {:?}",
                t0.elapsed(),
                r.steps
            );
        }
        let f = numerical::engage(p, c, o);
        let d = (r.p_engage - f.p_engage).abs();
        assert!(
            d < 0.005,
            "{c:?} {o:?}: reference P {:.5} fast P {:.5}",
            r.p_engage,
            f.p_engage
        );
        assert!(
            (r.dw1_rad_s - f.dw1_rad_s).abs() < 1e-3,
            "{c:?}: dw1 {} vs {}",
            r.dw1_rad_s,
            f.dw1_rad_s
        );
        assert!(
            (r.p1_pa - f.p1_pa).abs() < 50.0,
            "{c:?}: p1 {} vs {}",
            r.p1_pa,
            f.p1_pa
        );
        d
    }

    #[test]
    fn fast_model_agrees_with_thesis_formulation_on_random_cases() {
        let p = Params::thesis();
        let mut r = dogsync_base::rng::Rng::new(20261213);
        let mut worst: f64 = 0.0;
        for _ in 0..60 {
            let c = random_case(&p, &mut r);
            let o = if r.uniform() < 0.15 {
                Options {
                    losses: false,
                    ..Options::default()
                }
            } else {
                Options::default()
            };
            worst = worst.max(compare(&p, &c, &o));
        }
        eprintln!("worst |P_fast - P_ref| over random cases: {worst:.2e}");
    }

    #[test]
    fn fast_model_agrees_with_thesis_formulation_on_the_thesis_map_cases() {
        // the thesis' map cases (Section 8.2.1): not moving gears 1/3/5, slowly moving and moving gear 5
        let p = Params::thesis();
        let mut worst: f64 = 0.0;
        for (n, rig, rpm, dws) in [
            (1u8, Rig::Vehicle, 0.0f64, vec![0.05f64, 1.0, 2.5, 4.0]),
            (5, Rig::Vehicle, 0.0, vec![1.0, 3.0, 6.0]),
            (5, Rig::Vehicle, 6.0, vec![-0.3, 0.02, 0.5, 2.0]),
            (5, Rig::Vehicle, 50.0, vec![-3.0, -0.5, 1.0]),
            (5, Rig::Vehicle, 700.0, vec![-1.5, 0.5, 3.0]),
            (3, Rig::Bench, 0.0, vec![0.0, 0.3, 2.0, 3.9]),
        ] {
            let g = p.gear(n).unwrap();
            let w2 = rpm_to_rad_s(rpm) / (g.i_sp * g.i_ma);
            for dw in dws {
                for p0 in [p.pneumatics.p_amb_pa, 2.5e5, 5e5] {
                    let c = Case::at_t1(g, rig, w2, dw.max(-w2), p0);
                    worst = worst.max(compare(&p, &c, &Options::default()));
                }
            }
        }
        eprintln!("worst |P_fast - P_ref| over thesis map cases: {worst:.2e}");
    }

    #[test]
    fn reference_is_converged_and_matches_the_analytical_model() {
        let p = Params::thesis();
        let g = p.gear(5).unwrap();
        let w2 = rpm_to_rad_s(6.0) / (g.i_sp * g.i_ma);
        for c in [
            Case::at_t1(g, Rig::Bench, 0.0, 3.6, 1.04e5),
            Case::at_t1(g, Rig::Vehicle, w2, -0.3, 4e5),
        ] {
            let a = engage(&p, &c, &Options::default(), 1e-8);
            let b = engage(&p, &c, &Options::default(), 1e-11);
            assert!((a.p_engage - b.p_engage).abs() < 1e-4, "{a:?} {b:?}");
        }
        // without brake and losses the thesis formulation reproduces eq 24 (P(3.6) = 0.651, gear 5 bench)
        let c = Case::at_t1(g, Rig::Bench, 0.0, 3.6, 1.04e5);
        let r = engage(&p, &c, &Options::frictionless(), 1e-9);
        assert!((r.p_engage - 0.651).abs() < 2e-3, "{}", r.p_engage);
        // the sigmoid sgn (58)
        assert_eq!(sgn_sigmoid(0.0, 1000.0), 0.0);
        assert!((sgn_sigmoid(0.01, 1000.0) - (5.0f64).tanh()).abs() < 1e-12);
    }
}
