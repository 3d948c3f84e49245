//! Input side of the gearbox in neutral plus the brake chamber, driven by the recorded duty: the thesis'
//! model (eq 30 without face friction, 37–44) with the candidate effects as optional extensions.
//!
//! Integrated with Heun's method on sub-steps of at most 0.5 ms between the recorded samples (the thermal
//! chamber uses explicit flow steps of 0.1 ms with an exact wall heat-exchange relaxation).

use super::segment::Segment;
use super::Recording;
use dogsync_physics::params::{Params, Pneumatics};
use dogsync_physics::pneumatics::{pi_crit, psi};
use serde::Serialize;

/// Model parameters: the nominal ones (identified) and the extensions (0 = absent).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ModelParams {
    /// Friction loss constant a (N m) (eq 37).
    pub a: f64,
    /// Friction loss linear coefficient b [N m s/rad] (eq 37).
    pub b: f64,
    /// Brake torque constant c_csb [N m/Pa] (eq 38).
    pub c_csb: f64,
    /// Effective load cross-section (m²) (eq 40).
    pub a_load: f64,
    /// Effective exhaust cross-section (m²) (eq 40).
    pub a_exh: f64,
    /// valve_dead_time.load_s
    pub dead_load_s: f64,
    /// valve_dead_time.exhaust_s
    pub dead_exh_s: f64,
    /// spring_preload.dp_pa
    pub preload_dp_pa: f64,
    /// quadratic_drag.c_nms2
    pub quad_c_nms2: f64,
    /// pressure_sensor_lag.tau_s
    pub tau_p_s: f64,
    /// speed_sensor_lag.tau_s
    pub tau_w_s: f64,
    /// chamber_leak.area_m2
    pub leak_area_m2: f64,
    /// supply_pressure_offset.dp_pa
    pub sup_dp_pa: f64,
    /// thermal_chamber.tau_s (0 = isothermal chamber, eq 44)
    pub thermal_tau_s: f64,
    /// output_shaft_load.torque_nm
    pub out_torque_nm: f64,
    /// Relative change of the loss constant a from the start to the end of the recording (a structure
    /// probe outside the library: 0 = constant).
    pub drift_a: f64,
    /// Relative change of the brake constant c_csb from the start to the end of the recording (probe).
    pub drift_c: f64,
}

impl ModelParams {
    /// The nominal model with the parameters of a parameter file.
    pub fn nominal(p: &Params) -> Self {
        ModelParams {
            a: p.losses.a_nm,
            b: p.losses.b_nms_rad,
            c_csb: p.losses.c_csb_nm_pa,
            a_load: p.pneumatics.a_load_m2,
            a_exh: p.pneumatics.a_exh_m2,
            dead_load_s: 0.0,
            dead_exh_s: 0.0,
            preload_dp_pa: 0.0,
            quad_c_nms2: 0.0,
            tau_p_s: 0.0,
            tau_w_s: 0.0,
            leak_area_m2: 0.0,
            sup_dp_pa: 0.0,
            thermal_tau_s: 0.0,
            out_torque_nm: 0.0,
            drift_a: 0.0,
            drift_c: 0.0,
        }
    }
}

/// Known constants of the bench (inertias, ratio, chamber), not identified.
#[derive(Debug, Clone)]
pub struct ModelConsts {
    /// J_cs,red (kg m²).
    pub j: f64,
    /// Split ratio of the selected split position.
    pub i_sp: f64,
    /// Output-side inertia at the output shaft [kg m²]: J2(gear 1)·i_ra² on either rig (J2 is referred to
    /// the sliding dog; in the vehicle the vehicle term dominates: the range changes it by 0.1 %).
    pub j_os: f64,
    /// The output shaft turns on its own inertia for the whole recording when it is not held (the bench:
    /// neutral throughout), so that one coast-down may describe it; in the vehicle it is coupled to the
    /// vehicle between the modelled stretches.
    pub free_output: bool,
    /// Chamber pneumatics.
    pub pn: Pneumatics,
    psi2: Vec<f64>,
    pi_lo: f64,
}

const PSI_TABLE: usize = 2048;

impl ModelConsts {
    /// Constants for a recording: split from its GBX_STATUS (low split when absent).
    pub fn new(p: &Params, split_high: bool) -> Self {
        Self::for_rig(p, split_high, dogsync_physics::params::Rig::Bench)
    }

    /// Constants for a recording made on `rig` (the output-side inertia differs).
    pub fn for_rig(p: &Params, split_high: bool, rig: dogsync_physics::params::Rig) -> Self {
        let g = p
            .gear(if split_high { 2 } else { 1 })
            .expect("gears 1, 2 exist");
        let pn = p.pneumatics.clone();
        let pi_lo = pi_crit(pn.kappa);
        // table of ψ² on [Π_crit, 1] (smooth; ψ itself has a square-root corner at Π = 1)
        let psi2 = (0..=PSI_TABLE)
            .map(|k| {
                let x = pi_lo + (1.0 - pi_lo) * k as f64 / PSI_TABLE as f64;
                psi(&pn, x).powi(2)
            })
            .collect();
        ModelConsts {
            j: p.j_cs_red(&g),
            i_sp: g.i_sp,
            j_os: {
                // J2 is referred to the sliding dog (model.md "Reduced inertias") on either rig; the
                // output shaft turns i_ra times slower
                let g1 = p.gear(1).expect("gear 1 exists");
                p.j2(&g1, rig) * g1.i_ra * g1.i_ra
            },
            free_output: matches!(rig, dogsync_physics::params::Rig::Bench),
            pn,
            psi2,
            pi_lo,
        }
    }

    /// ψ(Π) from the table (eq 41–43), same as `physics::pneumatics::psi` to ~1e-6 relative.
    #[inline]
    pub fn psi(&self, pi: f64) -> f64 {
        if pi >= 1.0 {
            return 0.0;
        }
        if pi <= self.pi_lo {
            return self.psi2[0].sqrt();
        }
        let x = (pi - self.pi_lo) / (1.0 - self.pi_lo) * PSI_TABLE as f64;
        let k = (x as usize).min(PSI_TABLE - 1);
        let f = x - k as f64;
        (self.psi2[k] * (1.0 - f) + self.psi2[k + 1] * f)
            .max(0.0)
            .sqrt()
    }
}

/// Simulated measured signals at the segment's sample times.
#[derive(Debug, Clone, Default)]
pub struct SimOut {
    /// Input shaft speed as the sensor reports it (rad/s).
    pub w_is: Vec<f64>,
    /// Sensitivity of `w_is` to the initial countershaft speed.
    pub g_w0: Vec<f64>,
    /// Chamber pressure as the sensor reports it (Pa).
    pub p: Vec<f64>,
    /// True chamber pressure (Pa).
    pub p_true: Vec<f64>,
    /// Output shaft speed as the sensor reports it (rad/s).
    pub w_os: Vec<f64>,
}

/// Effective valve input u of eq 39: switching times of the command shifted by the dead times.
fn valve_switches(rec: &Recording, m: &ModelParams) -> Vec<(f64, f64)> {
    let mut sw = Vec::with_capacity(rec.cmd.len());
    sw.push((f64::NEG_INFINITY, rec.cmd[0].1));
    for k in 1..rec.cmd.len() {
        let (t, d) = rec.cmd[k];
        let prev = rec.cmd[k - 1].1;
        let delay = if d > prev {
            m.dead_load_s
        } else {
            m.dead_exh_s
        };
        sw.push((t + delay, d));
    }
    sw.sort_by(|x, y| x.0.total_cmp(&y.0));
    sw
}

/// Mean valve input over [t0, t1]; `cur` is advanced (t0 must not decrease between calls).
fn u_mean(sw: &[(f64, f64)], cur: &mut usize, t0: f64, t1: f64) -> f64 {
    while *cur + 1 < sw.len() && sw[*cur + 1].0 <= t0 {
        *cur += 1;
    }
    let mut k = *cur;
    let mut ta = t0;
    let mut acc = 0.0;
    while k + 1 < sw.len() && sw[k + 1].0 < t1 {
        let tb = sw[k + 1].0;
        acc += sw[k].1 * (tb - ta);
        ta = tb;
        k += 1;
    }
    acc += sw[k].1 * (t1 - ta);
    acc / (t1 - t0)
}

/// Initial countershaft speed from the first samples (local line extrapolated to the first time).
pub fn initial_w_cs(rec: &Recording, seg: &Segment, i_sp: f64) -> f64 {
    let n = seg.len().min(8);
    let t0 = rec.t[seg.i0];
    let (mut st, mut sw, mut stt, mut stw) = (0.0, 0.0, 0.0, 0.0);
    for i in seg.i0..seg.i0 + n {
        let t = rec.t[i] - t0;
        st += t;
        sw += rec.w_is[i];
        stt += t * t;
        stw += t * rec.w_is[i];
    }
    let nf = n as f64;
    let den = nf * stt - st * st;
    let w0 = if den.abs() > 1e-12 {
        let slope = (nf * stw - st * sw) / den;
        (sw - slope * st) / nf
    } else {
        sw / nf
    };
    (w0 / i_sp).max(0.0)
}

/// First-order lag over one step with the input going linearly from x0 to x1:
/// y1 = x1 + (y0 − x0) e − (x1 − x0) c1, e = exp(−h/τ), c1 = τ/h (1 − e).
#[inline]
fn foh(y0: f64, x0: f64, x1: f64, e: f64, c1: f64) -> f64 {
    x1 + (y0 - x0) * e - (x1 - x0) * c1
}

/// How long before a segment the command history is replayed through the chamber (eq 39–44) to find the
/// chamber pressure at its start: ten exhaust time constants of the thesis chamber.
const CHAMBER_HISTORY_S: f64 = 1.5;

/// Chamber pressure at time `t` from the recorded command alone (eq 39–44, isothermal, with the model's dead
/// times, leak and supply offset): the chamber is at ambient when no load was commanded for
/// `CHAMBER_HISTORY_S` (1.5 s), and is integrated from there. Nothing flows below ambient, so the result is never
/// below p_amb.
pub fn chamber_from_commands(c: &ModelConsts, m: &ModelParams, rec: &Recording, t: f64) -> f64 {
    let pn = &c.pn;
    let p_amb = pn.p_amb_pa;
    let t_from = t - CHAMBER_HISTORY_S;
    let sw = valve_switches(rec, m);
    // no load in force anywhere in [t_from, t]: at ambient
    let k0 = sw.partition_point(|s| s.0 <= t_from).saturating_sub(1);
    let loaded = sw[k0..].iter().take_while(|s| s.0 <= t).any(|s| s.1 > 0.0);
    if !loaded {
        return p_amb;
    }
    let p_sup = pn.p_sup_pa + m.sup_dp_pa;
    let k_iso = pn.r_gas_j_kgk * pn.t_sup_k / pn.v_csb_m3;
    let dp = |p: f64, u: f64| -> f64 {
        let m_load = u * m.a_load * p_sup * c.psi(p / p_sup);
        let m_out = if p > p_amb {
            ((1.0 - u) * m.a_exh + m.leak_area_m2) * p * c.psi(p_amb / p)
        } else {
            0.0
        };
        k_iso * (m_load - m_out)
    };
    let h = 0.0005;
    let ns = (CHAMBER_HISTORY_S / h).ceil() as usize;
    let h = CHAMBER_HISTORY_S / ns as f64;
    let mut cur = k0;
    let mut p = p_amb;
    let mut tt = t_from;
    for _ in 0..ns {
        let u = u_mean(&sw, &mut cur, tt, tt + h);
        let d1 = dp(p, u);
        let d2 = dp(p + h * d1, u);
        p = (p + 0.5 * h * (d1 + d2)).max(p_amb);
        tt += h;
    }
    p
}

/// Initial chamber pressure of a segment. From the command history ([`chamber_from_commands`]); with a
/// sensor its first sample instead when it clearly says otherwise (more than 5 kPa or 5 sensor standard
/// deviations away), but never below ambient: a noisy first sample below p_amb is a chamber at ambient,
/// since nothing flows below it.
pub fn initial_p(
    c: &ModelConsts,
    m: &ModelParams,
    rec: &Recording,
    seg: &Segment,
    sd_p: Option<f64>,
) -> f64 {
    let p_amb = c.pn.p_amb_pa;
    let model = chamber_from_commands(c, m, rec, rec.t[seg.i0]);
    match &rec.p {
        Some(p) => {
            let first = p[seg.i0];
            let tol = (5.0 * sd_p.unwrap_or(0.0)).max(5e3);
            if (first - model).abs() > tol {
                first.max(p_amb)
            } else {
                model
            }
        }
        None => model,
    }
}

/// Simulate one segment (eq 30 without face friction, 37–44, plus the extensions) with initial speeds from
/// the measurement and the chamber from [`initial_p`].
pub fn simulate(c: &ModelConsts, m: &ModelParams, rec: &Recording, seg: &Segment) -> SimOut {
    simulate_sd(c, m, rec, seg, None)
}

/// [`simulate`] with the pressure sensor's standard deviation (for the initial chamber pressure).
pub fn simulate_sd(
    c: &ModelConsts,
    m: &ModelParams,
    rec: &Recording,
    seg: &Segment,
    sd_p: Option<f64>,
) -> SimOut {
    let w0 = initial_w_cs(rec, seg, c.i_sp);
    let p0 = initial_p(c, m, rec, seg, sd_p);
    let wos0 = {
        let n = seg.len().min(5);
        rec.w_os[seg.i0..seg.i0 + n].iter().sum::<f64>() / n as f64
    };
    simulate_from(c, m, rec, seg, w0, p0, wos0)
}

/// Simulate one segment (eq 30, 37–44 plus extensions) from given initial countershaft speed, chamber
/// pressure and output speed.
pub fn simulate_from(
    c: &ModelConsts,
    m: &ModelParams,
    rec: &Recording,
    seg: &Segment,
    w0: f64,
    p0: f64,
    wos0: f64,
) -> SimOut {
    let n = seg.len();
    let mut out = SimOut {
        w_is: Vec::with_capacity(n),
        g_w0: Vec::with_capacity(n),
        p: Vec::with_capacity(n),
        p_true: Vec::with_capacity(n),
        w_os: Vec::with_capacity(n),
    };
    let sw = valve_switches(rec, m);
    let t_start = rec.t[seg.i0];
    let mut cur = sw.partition_point(|s| s.0 <= t_start).saturating_sub(1);
    let pn = &c.pn;
    let p_amb = pn.p_amb_pa;
    let p_sup = pn.p_sup_pa + m.sup_dp_pa;
    let k_iso = pn.r_gas_j_kgk * pn.t_sup_k / pn.v_csb_m3;
    let j = c.j;
    let thermal = m.thermal_tau_s > 0.0;
    // state
    let (mut w, mut p, mut temp) = (w0, p0, pn.t_sup_k);
    let mut g = 1.0; // ∂w/∂w0
    let (mut wm, mut gm, mut pm) = (w, g, p);
    let mut wos = wos0;
    let mut wosm = wos0;
    // position within the recording, −½ at its start, +½ at its end (the drift probes)
    let (t_rec_mid, t_rec_len) = {
        let (a, b) = (rec.t[0], rec.t[rec.len() - 1]);
        (0.5 * (a + b), (b - a).max(1e-9))
    };
    let drifting = m.drift_a != 0.0 || m.drift_c != 0.0;
    let deriv = |w: f64, p: f64, u: f64, fa: f64, fc: f64| -> (f64, f64, f64) {
        let tcsb = fc * m.c_csb * (p - p_amb - m.preload_dp_pa).max(0.0);
        let (dw, dg_rate) = if w > 0.0 {
            (
                -(fa * m.a + m.b * w + m.quad_c_nms2 * w * w + tcsb) / j,
                -(m.b + 2.0 * m.quad_c_nms2 * w) / j,
            )
        } else {
            (0.0, 0.0)
        };
        let m_load = u * m.a_load * p_sup * c.psi(p / p_sup);
        let m_out = if p > p_amb {
            ((1.0 - u) * m.a_exh + m.leak_area_m2) * p * c.psi(p_amb / p)
        } else {
            0.0
        };
        (dw, dg_rate, k_iso * (m_load - m_out))
    };
    // the sensors have followed the signals for much longer than their lags: at the first sample each
    // reads its signal's value a lag behind on the current trend, y = x − τ·ẋ (a reading started at
    // the signal itself misses τ·ẋ there — 0.07 rad/s for a 1 ms lag on a synchronization's first
    // brake-loaded sample, more than the speed noise)
    if m.tau_w_s > 0.0 || m.tau_p_s > 0.0 {
        let (fa, fc) = if drifting {
            let s = (t_start - t_rec_mid) / t_rec_len;
            (1.0 + m.drift_a * s, 1.0 + m.drift_c * s)
        } else {
            (1.0, 1.0)
        };
        let u0 = sw[cur].1;
        let (dw, dg_rate, dp) = deriv(w, p, u0, fa, fc);
        let dwos = if m.out_torque_nm > 0.0 && wos > 0.0 {
            -m.out_torque_nm / c.j_os
        } else {
            0.0
        };
        wm = w - m.tau_w_s * dw;
        gm = g - m.tau_w_s * dg_rate * g;
        wosm = wos - m.tau_w_s * dwos;
        pm = p - m.tau_p_s * dp;
    }
    let mut t = t_start;
    for i in seg.i0..seg.i1 {
        let t_next = rec.t[i];
        // integrate from t to the sample time t_next
        let span = t_next - t;
        let (fa, fc) = if drifting {
            let s = (0.5 * (t + t_next) - t_rec_mid) / t_rec_len;
            (1.0 + m.drift_a * s, 1.0 + m.drift_c * s)
        } else {
            (1.0, 1.0)
        };
        if span > 0.0 {
            let h_max = if thermal { 0.0001 } else { 0.0005 };
            let ns = (span / h_max).ceil().max(1.0) as usize;
            let h = span / ns as f64;
            for _ in 0..ns {
                let u = u_mean(&sw, &mut cur, t, t + h);
                let (w_prev, g_prev, p_prev, wos_prev) = (w, g, p, wos);
                if !thermal {
                    let (dw1, dg1, dp1) = deriv(w, p, u, fa, fc);
                    let (w_e, p_e) = ((w + h * dw1).max(0.0), p + h * dp1);
                    let (dw2, dg2, dp2) = deriv(w_e, p_e, u, fa, fc);
                    w = (w + 0.5 * h * (dw1 + dw2)).max(0.0);
                    p = (p + 0.5 * h * (dp1 + dp2)).max(1000.0);
                    g *= (0.5 * h * (dg1 + dg2)).exp();
                    if w <= 0.0 {
                        g = 0.0;
                    }
                } else {
                    let (dw1, dg1, _) = deriv(w, p, u, fa, fc);
                    w = (w + h * dw1).max(0.0);
                    g *= (h * dg1).exp();
                    if w <= 0.0 {
                        g = 0.0;
                    }
                    // Strang splitting: half a step of wall heat exchange (exact relaxation of T
                    // towards T_sup at constant mass and volume, p ∝ T), the energy balance of the
                    // flows from supply (T_sup) and out of the chamber (T) over h, the other half of
                    // the heat exchange. (A plain split — flows, then the whole relaxation — is first
                    // order in h/τ and made the fitted τ come out 25–40 % high at τ ≈ 0.6 ms.)
                    let relax = (-0.5 * h / m.thermal_tau_s).exp();
                    let t_half = pn.t_sup_k + (temp - pn.t_sup_k) * relax;
                    p *= t_half / temp;
                    temp = t_half;
                    let th = (pn.t_sup_k / temp).sqrt();
                    let m_load = u * m.a_load * p_sup * c.psi(p / p_sup);
                    let m_out = if p > p_amb {
                        ((1.0 - u) * m.a_exh + m.leak_area_m2) * p * c.psi(p_amb / p) * th
                    } else {
                        0.0
                    };
                    let mass = p * pn.v_csb_m3 / (pn.r_gas_j_kgk * temp);
                    let dp = pn.kappa * pn.r_gas_j_kgk / pn.v_csb_m3
                        * (pn.t_sup_k * m_load - temp * m_out);
                    let p_new = (p + h * dp).max(1000.0);
                    let mass_new = (mass + h * (m_load - m_out)).max(1e-9);
                    let temp_adi = p_new * pn.v_csb_m3 / (mass_new * pn.r_gas_j_kgk);
                    let temp_new = pn.t_sup_k + (temp_adi - pn.t_sup_k) * relax;
                    p = p_new * temp_new / temp_adi;
                    temp = temp_new;
                }
                if m.out_torque_nm > 0.0 && wos > 0.0 {
                    wos = (wos - h * m.out_torque_nm / c.j_os).max(0.0);
                }
                // sensors: first-order lags, exact for an input varying linearly over the step
                if m.tau_w_s > 0.0 {
                    let e = (-h / m.tau_w_s).exp();
                    let c1 = m.tau_w_s / h * (1.0 - e);
                    wm = foh(wm, w_prev, w, e, c1);
                    gm = foh(gm, g_prev, g, e, c1);
                    wosm = foh(wosm, wos_prev, wos, e, c1);
                } else {
                    wm = w;
                    gm = g;
                    wosm = wos;
                }
                if m.tau_p_s > 0.0 {
                    let e = (-h / m.tau_p_s).exp();
                    pm = foh(pm, p_prev, p, e, m.tau_p_s / h * (1.0 - e));
                } else {
                    pm = p;
                }
                t += h;
            }
            t = t_next;
        } else {
            wm = if m.tau_w_s > 0.0 { wm } else { w };
        }
        out.w_is.push(wm * c.i_sp);
        out.g_w0.push(gm * c.i_sp);
        out.p.push(pm);
        out.p_true.push(p);
        out.w_os.push(wosm);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use dogsync_physics::pneumatics::dpdt;

    fn flat_rec(n: usize, w_is: f64, cmd: Vec<(f64, f64)>) -> Recording {
        Recording {
            t: (0..n).map(|i| i as f64 * 0.01).collect(),
            w_is: vec![w_is; n],
            w_os: vec![0.0; n],
            p: None,
            clutch_pct: vec![100.0; n],
            cmd,
            split_high: Some(false),
            status: None,
            t0_abs: 0.0,
        }
    }

    #[test]
    fn psi_table_matches_the_pneumatics_module() {
        let p = Params::thesis();
        let c = ModelConsts::new(&p, false);
        for k in 0..1000 {
            let x = 0.3 + 0.7 * k as f64 / 999.0;
            let a = psi(&p.pneumatics, x);
            assert!(
                (c.psi(x) - a).abs() <= 1e-5 * psi(&p.pneumatics, 0.5),
                "{x}"
            );
        }
    }

    #[test]
    fn coast_down_follows_the_closed_form_of_eq_37() {
        // J dω/dt = −(a + b ω): ω(t) = (ω0 + a/b) e^(−bt/J) − a/b
        let p = Params::thesis();
        let c = ModelConsts::new(&p, false);
        let m = ModelParams::nominal(&p);
        let rec = flat_rec(300, 150.0, vec![(f64::NEG_INFINITY, 0.0)]);
        let seg = Segment { i0: 0, i1: 300 };
        let w0 = 150.0 / c.i_sp;
        let s = simulate_from(&c, &m, &rec, &seg, w0, p.pneumatics.p_amb_pa, 0.0);
        let (a, b, j) = (m.a, m.b, c.j);
        for (i, w) in s.w_is.iter().enumerate() {
            let t = rec.t[i];
            let exact = ((w0 + a / b) * (-b * t / j).exp() - a / b) * c.i_sp;
            assert!((w - exact).abs() < 1e-5, "{t}: {w} vs {exact}");
            // the sensitivity to ω0 is e^(−bt/J)
            assert!((s.g_w0[i] / c.i_sp - (-b * t / j).exp()).abs() < 1e-9);
        }
    }

    #[test]
    fn a_lagged_speed_sensor_reads_the_coast_down_a_lag_behind_from_the_first_sample() {
        // a first-order lag of τ on a smooth coast-down reads ω(t − τ), the first sample included (the
        // sensor followed the shaft long before the stretch); its sensitivity to ω0 is lagged alike
        let p = Params::thesis();
        let c = ModelConsts::new(&p, false);
        let mut m = ModelParams::nominal(&p);
        m.tau_w_s = 0.005;
        let rec = flat_rec(200, 150.0, vec![(f64::NEG_INFINITY, 0.0)]);
        let seg = Segment { i0: 0, i1: 200 };
        let w0 = 150.0 / c.i_sp;
        let s = simulate_from(&c, &m, &rec, &seg, w0, p.pneumatics.p_amb_pa, 0.0);
        let (a, b, j, tau) = (m.a, m.b, c.j, m.tau_w_s);
        for (i, w) in s.w_is.iter().enumerate() {
            let t = rec.t[i] - tau;
            let exact = ((w0 + a / b) * (-b * t / j).exp() - a / b) * c.i_sp;
            assert!((w - exact).abs() < 1e-3, "{}: {w} vs {exact}", rec.t[i]);
            assert!((s.g_w0[i] / c.i_sp - (-b * t / j).exp()).abs() < 1e-6);
        }
        // the first sample sits τ·|ω̇| above the shaft speed (≈ 0.27 rad/s here)
        assert!(s.w_is[0] - w0 * c.i_sp > 0.2, "{}", s.w_is[0] - w0 * c.i_sp);
    }

    #[test]
    fn a_lagged_pressure_sensor_reads_a_loading_chamber_a_lag_behind_from_the_first_sample() {
        // a stretch that starts while the chamber loads (choked: a nearly constant rate)
        let p = Params::thesis();
        let c = ModelConsts::new(&p, false);
        let mut m = ModelParams::nominal(&p);
        let rec = flat_rec(20, 0.0, vec![(f64::NEG_INFINITY, 1.0)]);
        let seg = Segment { i0: 0, i1: 20 };
        let p0 = 2.0e5;
        let plain = simulate_from(&c, &m, &rec, &seg, 0.0, p0, 0.0);
        m.tau_p_s = 0.002;
        let lagged = simulate_from(&c, &m, &rec, &seg, 0.0, p0, 0.0);
        // ṗ from the first two samples of the unlagged chamber; the reading is τ·ṗ below it
        let rate = (plain.p[1] - plain.p[0]) / 0.01;
        assert!(rate > 3e6, "{rate}");
        let want = plain.p[0] - m.tau_p_s * rate;
        assert!(
            (lagged.p[0] - want).abs() < 0.05 * m.tau_p_s * rate,
            "{} vs {want}",
            lagged.p[0]
        );
        assert!((lagged.p_true[0] - p0).abs() < 1e-9);
    }

    #[test]
    fn chamber_matches_a_fine_euler_integration_of_eq_44() {
        let p = Params::thesis();
        let c = ModelConsts::new(&p, false);
        let m = ModelParams::nominal(&p);
        let rec = flat_rec(
            60,
            0.0,
            vec![(f64::NEG_INFINITY, 0.0), (0.1, 1.0), (0.25, 0.0)],
        );
        let seg = Segment { i0: 0, i1: 60 };
        let s = simulate_from(&c, &m, &rec, &seg, 0.0, p.pneumatics.p_amb_pa, 0.0);
        let mut pr = p.pneumatics.p_amb_pa;
        let dt = 1e-6;
        let mut t = 0.0;
        for (i, ps) in s.p.iter().enumerate() {
            while t < rec.t[i] - 1e-12 {
                let u = if (0.1..0.25).contains(&t) { 1.0 } else { 0.0 };
                pr += dt * dpdt(&p.pneumatics, pr, u);
                t += dt;
            }
            assert!((ps - pr).abs() < 300.0, "t = {}: {ps} vs {pr}", rec.t[i]);
        }
        assert!(s.p.iter().cloned().fold(0.0, f64::max) > 5e5);
    }

    #[test]
    fn a_drifting_loss_constant_acts_as_its_value_at_that_time() {
        // 20 s recording: a stretch at its end with a drift of +50 % coasts as the nominal model with
        // a·(1 + 0.5·s), s = +0.45 its position (the middle of the stretch, relative to the recording)
        let p = Params::thesis();
        let c = ModelConsts::new(&p, false);
        let rec = flat_rec(2000, 150.0, vec![(f64::NEG_INFINITY, 0.0)]);
        let seg = Segment { i0: 1850, i1: 1950 };
        let w0 = 150.0 / c.i_sp;
        let p_amb = p.pneumatics.p_amb_pa;
        let mut drifting = ModelParams::nominal(&p);
        drifting.drift_a = 0.5;
        let d = simulate_from(&c, &drifting, &rec, &seg, w0, p_amb, 0.0);
        let s_mid = (0.5 * (rec.t[1850] + rec.t[1949]) - 0.5 * rec.t[1999]) / rec.t[1999];
        let mut equiv = ModelParams::nominal(&p);
        equiv.a *= 1.0 + 0.5 * s_mid;
        let e = simulate_from(&c, &equiv, &rec, &seg, w0, p_amb, 0.0);
        let n = ModelParams::nominal(&p);
        let nom = simulate_from(&c, &n, &rec, &seg, w0, p_amb, 0.0);
        let last = seg.len() - 1;
        let (drop_d, drop_e, drop_n) = (
            w0 * c.i_sp - d.w_is[last],
            w0 * c.i_sp - e.w_is[last],
            w0 * c.i_sp - nom.w_is[last],
        );
        assert!(drop_d > 1.03 * drop_n, "{drop_d} vs {drop_n}");
        assert!(
            (drop_d - drop_e).abs() < 0.01 * drop_e,
            "{drop_d} vs {drop_e}"
        );
        // at the start of the recording the same drift lowers the loss
        let seg0 = Segment { i0: 50, i1: 150 };
        let d0 = simulate_from(&c, &drifting, &rec, &seg0, w0, p_amb, 0.0);
        let n0 = simulate_from(&c, &n, &rec, &seg0, w0, p_amb, 0.0);
        assert!(d0.w_is[last] > n0.w_is[last]);
    }

    #[test]
    fn dead_time_shifts_the_pressure_rise() {
        let p = Params::thesis();
        let c = ModelConsts::new(&p, false);
        let mut m = ModelParams::nominal(&p);
        let rec = flat_rec(
            60,
            0.0,
            vec![(f64::NEG_INFINITY, 0.0), (0.1, 1.0), (0.3, 0.0)],
        );
        let seg = Segment { i0: 0, i1: 60 };
        let a = simulate_from(&c, &m, &rec, &seg, 0.0, 1.04e5, 0.0);
        m.dead_load_s = 0.03;
        m.dead_exh_s = 0.03;
        let b = simulate_from(&c, &m, &rec, &seg, 0.0, 1.04e5, 0.0);
        // the delayed pressure at t equals the undelayed one at t − 30 ms
        for i in 14..50 {
            assert!(
                (b.p[i] - a.p[i - 3]).abs() < 2e3,
                "{i}: {} vs {}",
                b.p[i],
                a.p[i - 3]
            );
        }
    }

    #[test]
    fn thermal_chamber_with_fast_wall_exchange_is_isothermal() {
        let p = Params::thesis();
        let c = ModelConsts::new(&p, false);
        let mut m = ModelParams::nominal(&p);
        let rec = flat_rec(
            60,
            0.0,
            vec![(f64::NEG_INFINITY, 0.0), (0.1, 1.0), (0.3, 0.0)],
        );
        let seg = Segment { i0: 0, i1: 60 };
        let iso = simulate_from(&c, &m, &rec, &seg, 0.0, 1.04e5, 0.0);
        m.thermal_tau_s = 1e-5;
        let fast = simulate_from(&c, &m, &rec, &seg, 0.0, 1.04e5, 0.0);
        m.thermal_tau_s = 100.0;
        let adi = simulate_from(&c, &m, &rec, &seg, 0.0, 1.04e5, 0.0);
        for i in 0..60 {
            assert!((iso.p[i] - fast.p[i]).abs() < 3e3, "{i}");
        }
        // adiabatic load rises faster (κ times the isothermal rate at the start)
        assert!(
            adi.p[12] > iso.p[12] + 2e4,
            "{} vs {}",
            adi.p[12],
            iso.p[12]
        );
    }

    #[test]
    fn a_noisy_first_sample_below_ambient_starts_the_chamber_at_ambient() {
        let p = Params::thesis();
        let c = ModelConsts::new(&p, false);
        let m = ModelParams::nominal(&p);
        let mut rec = flat_rec(60, 100.0, vec![(f64::NEG_INFINITY, 0.0)]);
        let seg = Segment { i0: 0, i1: 60 };
        let p_amb = p.pneumatics.p_amb_pa;
        // 7 kPa below ambient (a noisy first sample): ambient, not the sample
        let mut ps = vec![p_amb; 60];
        ps[0] = p_amb - 7.2e3;
        rec.p = Some(ps.clone());
        assert_eq!(initial_p(&c, &m, &rec, &seg, Some(300.0)), p_amb);
        // a chamber clearly above ambient at the first sample starts there
        ps[0] = p_amb + 2.0e5;
        rec.p = Some(ps);
        assert_eq!(initial_p(&c, &m, &rec, &seg, Some(300.0)), p_amb + 2.0e5);
    }

    #[test]
    fn chamber_at_a_segment_start_follows_the_command_history() {
        // load commanded 0.2 s before the segment starts: without a sensor the chamber is not at ambient
        let p = Params::thesis();
        let c = ModelConsts::new(&p, false);
        let m = ModelParams::nominal(&p);
        let rec = flat_rec(
            100,
            100.0,
            vec![(f64::NEG_INFINITY, 0.0), (0.3, 1.0), (0.55, 0.0)],
        );
        let seg = Segment { i0: 50, i1: 100 };
        let p0 = initial_p(&c, &m, &rec, &seg, None);
        // the full simulation from the recording's start gives the same pressure at 0.5 s
        let whole = simulate_from(
            &c,
            &m,
            &rec,
            &Segment { i0: 0, i1: 100 },
            0.0,
            p.pneumatics.p_amb_pa,
            0.0,
        );
        assert!(
            (p0 - whole.p_true[50]).abs() < 2e3,
            "{p0} vs {}",
            whole.p_true[50]
        );
        assert!(p0 > p.pneumatics.p_amb_pa + 2e5, "{p0}");
        // and at ambient long after the last pulse
        let rec2 = flat_rec(
            400,
            100.0,
            vec![(f64::NEG_INFINITY, 0.0), (0.3, 1.0), (0.55, 0.0)],
        );
        assert_eq!(
            initial_p(&c, &m, &rec2, &Segment { i0: 300, i1: 400 }, None),
            p.pneumatics.p_amb_pa
        );
    }
}
