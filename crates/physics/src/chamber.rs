//! Brake chamber pressure trajectories p(t) under a duty schedule, with the brake-pressure integrals
//! I(t) = ∫ max(p − p_amb, 0) dt and J(t) = ∫ I dt that the torque balances need (eq 38–44).
//!
//! The chamber equation (44) is autonomous in p for a constant duty, so every trajectory under u = 0
//! (exhaust) or u = 1 (load) is a time shift of one master curve. The master curves are integrated once
//! per parameter set and thread (RK4, 5 µs sub-steps, tabulated every 20 µs) and then read in O(1);
//! fractional duties are integrated per segment.

use crate::params::Pneumatics;
use crate::pneumatics::dpdt;
use std::cell::RefCell;
use std::rc::Rc;

/// Table spacing of the master curves (s).
const DT_TAB: f64 = 2e-5;
/// RK4 sub-steps per table cell.
const SUB: usize = 4;

/// One tabulated trajectory under a constant duty: p, I, J on a uniform time grid; p is piecewise linear.
#[derive(Debug, Clone)]
pub struct Curve {
    dt: f64,
    /// Pressure (Pa).
    p: Vec<f64>,
    /// max(p − p_amb, 0) (Pa).
    e: Vec<f64>,
    /// ∫ e dt [Pa s] from the start of the table.
    i: Vec<f64>,
    /// ∫ I dt [Pa s²].
    j: Vec<f64>,
    increasing: bool,
}

/// Brake pressure integrals at one time: (p, I, J) relative to a reference start.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PIJ {
    /// Chamber pressure p [Pa, absolute].
    pub p: f64,
    /// I = ∫ max(p − p_amb, 0) dt since the reference start [Pa s].
    pub i: f64,
    /// J = ∫ I dt since the reference start [Pa s²].
    pub j: f64,
}

impl Curve {
    /// Integrate ṗ = f(p, u) (eq 39–44) from `p_start` until the flow stops, at most `t_max` seconds.
    fn build(pn: &Pneumatics, u: f64, p_start: f64, t_max: f64) -> Curve {
        let f = |x: f64| dpdt(pn, x, u);
        let h = DT_TAB / SUB as f64;
        let increasing = f(p_start) > 0.0;
        let (lo, hi) = (pn.p_amb_pa.min(p_start), pn.p_sup_pa.max(p_start));
        let mut p = vec![p_start];
        let mut x = p_start;
        let n_max = (t_max / DT_TAB) as usize;
        for _ in 0..n_max {
            for _ in 0..SUB {
                let k1 = f(x);
                let k2 = f(x + 0.5 * h * k1);
                let k3 = f(x + 0.5 * h * k2);
                let k4 = f(x + h * k3);
                x += h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
                x = x.clamp(lo, hi);
            }
            p.push(x);
            if f(x) == 0.0 {
                break;
            }
        }
        let e: Vec<f64> = p.iter().map(|&x| (x - pn.p_amb_pa).max(0.0)).collect();
        let mut i = vec![0.0; p.len()];
        let mut j = vec![0.0; p.len()];
        for k in 1..p.len() {
            i[k] = i[k - 1] + DT_TAB * (e[k - 1] + e[k]) / 2.0;
            j[k] = j[k - 1] + DT_TAB * i[k - 1] + DT_TAB * DT_TAB * (2.0 * e[k - 1] + e[k]) / 6.0;
        }
        Curve {
            dt: DT_TAB,
            p,
            e,
            i,
            j,
            increasing,
        }
    }

    /// Duration of the tabulated part (s); after it the pressure is constant.
    pub fn duration(&self) -> f64 {
        (self.p.len() - 1) as f64 * self.dt
    }

    /// (p, I, J) at curve time τ (clamped below at 0; constant pressure after the end).
    pub fn at(&self, tau: f64) -> PIJ {
        let tau = tau.max(0.0);
        let n = self.p.len() - 1;
        let x_end = self.duration();
        if tau >= x_end {
            let x = tau - x_end;
            let (e, i, j) = (self.e[n], self.i[n], self.j[n]);
            return PIJ {
                p: self.p[n],
                i: i + e * x,
                j: j + i * x + 0.5 * e * x * x,
            };
        }
        let k = ((tau / self.dt) as usize).min(n - 1);
        let x = tau - k as f64 * self.dt;
        let w = x / self.dt;
        let (e0, e1) = (self.e[k], self.e[k + 1]);
        let de = e1 - e0;
        PIJ {
            p: self.p[k] + (self.p[k + 1] - self.p[k]) * w,
            i: self.i[k] + e0 * x + de * x * x / (2.0 * self.dt),
            j: self.j[k] + self.i[k] * x + e0 * x * x / 2.0 + de * x * x * x / (6.0 * self.dt),
        }
    }

    /// Curve time at which the pressure equals `p` (clamped to the tabulated range).
    pub fn tau_of(&self, p: f64) -> f64 {
        let v = &self.p;
        let n = v.len() - 1;
        let before = |x: f64| if self.increasing { x < p } else { x > p };
        if !before(v[0]) {
            return 0.0;
        }
        if before(v[n]) {
            return self.duration();
        }
        // invariant: before(v[lo]) && !before(v[hi])
        let (mut lo, mut hi) = (0usize, n);
        while hi - lo > 1 {
            let mid = (lo + hi) / 2;
            if before(v[mid]) {
                lo = mid
            } else {
                hi = mid
            }
        }
        let d = v[hi] - v[lo];
        let w = if d != 0.0 { (p - v[lo]) / d } else { 0.0 };
        (lo as f64 + w.clamp(0.0, 1.0)) * self.dt
    }
}

/// The two master curves of one pneumatic parameter set.
#[derive(Debug)]
pub struct Chamber {
    /// The pneumatic parameters the curves were integrated with.
    pub pn: Pneumatics,
    /// u = 0 from 2 p_sup down to p_amb.
    pub exhaust: Curve,
    /// u = 1 from p_amb / 2 up to p_sup.
    pub load: Curve,
}

thread_local! {
    static CACHE: RefCell<Vec<Rc<Chamber>>> = const { RefCell::new(Vec::new()) };
}

impl Chamber {
    /// Build the master curves (a few ms).
    pub fn new(pn: &Pneumatics) -> Chamber {
        Chamber {
            pn: pn.clone(),
            exhaust: Curve::build(pn, 0.0, 2.0 * pn.p_sup_pa, 5.0),
            load: Curve::build(pn, 1.0, 0.5 * pn.p_amb_pa, 5.0),
        }
    }

    /// The master curves for `pn`, built once per thread and parameter set.
    pub fn cached(pn: &Pneumatics) -> Rc<Chamber> {
        CACHE.with(|c| {
            let mut c = c.borrow_mut();
            if let Some(ch) = c.iter().find(|ch| ch.pn == *pn) {
                return ch.clone();
            }
            let ch = Rc::new(Chamber::new(pn));
            if c.len() >= 4 {
                c.remove(0);
            }
            c.push(ch.clone());
            ch
        })
    }
}

#[derive(Debug, Clone)]
enum Kind {
    /// Time shift of a master curve starting at curve time τ0.
    Master { load: bool, tau0: f64, base: PIJ },
    /// Fractional duty: own table starting at the segment start.
    Own(Curve),
}

#[derive(Debug, Clone)]
struct Seg {
    t0: f64,
    /// (p, I, J) at the segment start, relative to the schedule start.
    start: PIJ,
    kind: Kind,
}

/// Pressure trajectory of a whole duty schedule from a start pressure: p(t), I(t), J(t) for t ≥ 0.
#[derive(Debug, Clone)]
pub struct Schedule {
    ch: Rc<Chamber>,
    segs: Vec<Seg>,
    /// Time of this schedule's zero on the original time axis.
    offset: f64,
}

impl Schedule {
    /// Build for piecewise-constant duty `steps` = [(t_from, u)] (t from the start, ascending; before the
    /// first step u = 0), start pressure `p0`, covering [0, t_end].
    pub fn new(pn: &Pneumatics, p0: f64, steps: &[(f64, f64)], t_end: f64) -> Schedule {
        let ch = Chamber::cached(pn);
        let mut segs: Vec<Seg> = Vec::new();
        let mut bounds: Vec<(f64, f64)> = Vec::new();
        if steps.first().is_none_or(|s| s.0 > 0.0) {
            bounds.push((0.0, 0.0));
        }
        for &(t, u) in steps {
            let t = t.max(0.0);
            if let Some(last) = bounds.last_mut() {
                if last.0 >= t {
                    last.1 = u;
                    continue;
                }
            }
            bounds.push((t, u));
        }
        let mut start = PIJ {
            p: p0,
            i: 0.0,
            j: 0.0,
        };
        for (k, &(t0, u)) in bounds.iter().enumerate() {
            if t0 > t_end && k > 0 {
                break;
            }
            let t_next = bounds.get(k + 1).map(|b| b.0).unwrap_or(f64::INFINITY);
            let kind = if u <= 0.0 || u >= 1.0 {
                let load = u >= 1.0;
                let curve = if load { &ch.load } else { &ch.exhaust };
                let tau0 = curve.tau_of(start.p);
                Kind::Master {
                    load,
                    tau0,
                    base: curve.at(tau0),
                }
            } else {
                let span = (t_next.min(t_end) - t0).max(0.0) + 1e-3;
                Kind::Own(Curve::build(&ch.pn, u, start.p, span))
            };
            let seg = Seg { t0, start, kind };
            let next = if t_next.is_finite() {
                Some(Self::eval_seg(&ch, &seg, t_next))
            } else {
                None
            };
            segs.push(seg);
            match next {
                Some(n) => start = n,
                None => break,
            }
        }
        Schedule {
            ch,
            segs,
            offset: 0.0,
        }
    }

    fn eval_seg(ch: &Chamber, s: &Seg, t: f64) -> PIJ {
        let x = t - s.t0;
        let (c, tau0, base) = match &s.kind {
            Kind::Master { load, tau0, base } => {
                (if *load { &ch.load } else { &ch.exhaust }, *tau0, *base)
            }
            Kind::Own(c) => (c, 0.0, c.at(0.0)),
        };
        let v = c.at(tau0 + x);
        let di = v.i - base.i;
        let dj = v.j - base.j - base.i * x;
        PIJ {
            p: v.p,
            i: s.start.i + di,
            j: s.start.j + s.start.i * x + dj,
        }
    }

    /// (p, I, J) at time t ≥ 0 from the schedule start (t < 0 extrapolates the first segment backwards).
    #[inline]
    pub fn at(&self, t: f64) -> PIJ {
        let t = t + self.offset;
        let mut k = 0;
        while k + 1 < self.segs.len() && self.segs[k + 1].t0 <= t {
            k += 1;
        }
        Self::eval_seg(&self.ch, &self.segs[k], t)
    }

    /// The same trajectory with its time origin moved to `dt` (integrals keep their original origin).
    pub fn shifted(&self, dt: f64) -> Schedule {
        Schedule {
            offset: self.offset + dt,
            ..self.clone()
        }
    }

    /// Ambient pressure of the underlying parameters.
    pub fn p_amb(&self) -> f64 {
        self.ch.pn.p_amb_pa
    }
}

/// Pressure after `dt` (may be negative: backwards in time) from `p0` under constant duty `u` (eq 39–44).
/// Backwards from exactly p_amb under exhaust (or p_sup under load) the state is an equilibrium and
/// stays (as the thesis' reverse-time integration does).
pub fn advance(pn: &Pneumatics, p0: f64, u: f64, dt: f64) -> f64 {
    if dt >= 0.0 {
        return Schedule::new(pn, p0, &[(0.0, u)], dt).at(dt).p;
    }
    let ch = Chamber::cached(pn);
    if u <= 0.0 || u >= 1.0 {
        let c = if u >= 1.0 { &ch.load } else { &ch.exhaust };
        if dpdt(pn, p0, u) == 0.0 {
            return p0;
        }
        let tau = c.tau_of(p0);
        c.at(tau + dt).p
    } else {
        // fractional duty backwards: RK4 on the reversed equation
        let n = ((-dt) / 5e-6).ceil().max(1.0) as usize;
        let h = dt / n as f64;
        let f = |x: f64| dpdt(pn, x, u);
        let mut x = p0;
        for _ in 0..n {
            let k1 = f(x);
            let k2 = f(x + 0.5 * h * k1);
            let k3 = f(x + 0.5 * h * k2);
            let k4 = f(x + h * k3);
            x += h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
        }
        x
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::Params;

    /// Independent fine RK4 of (p, I, J) for comparison.
    fn rk4(pn: &Pneumatics, p0: f64, u: f64, t: f64) -> (f64, f64, f64) {
        let n = (t / 1e-6) as usize;
        let h = t / n as f64;
        let f = |y: [f64; 3]| [dpdt(pn, y[0], u), (y[0] - pn.p_amb_pa).max(0.0), y[1]];
        let mut y = [p0, 0.0, 0.0];
        for _ in 0..n {
            let k1 = f(y);
            let a = |k: [f64; 3], s: f64| [y[0] + s * k[0], y[1] + s * k[1], y[2] + s * k[2]];
            let k2 = f(a(k1, h / 2.0));
            let k3 = f(a(k2, h / 2.0));
            let k4 = f(a(k3, h));
            for q in 0..3 {
                y[q] += h / 6.0 * (k1[q] + 2.0 * k2[q] + 2.0 * k3[q] + k4[q]);
            }
        }
        (y[0], y[1], y[2])
    }

    #[test]
    fn schedule_matches_direct_integration() {
        let p = Params::thesis();
        let pn = &p.pneumatics;
        for (p0, u, t) in [
            (5e5, 0.0, 0.2),
            (1.2e5, 1.0, 0.08),
            (3e5, 0.5, 0.1),
            (7e5, 0.0, 0.5),
        ] {
            let s = Schedule::new(pn, p0, &[(0.0, u)], t);
            let v = s.at(t);
            let (pr, ir, jr) = rk4(pn, p0, u, t);
            assert!((v.p - pr).abs() < 20.0, "p0 {p0} u {u}: {} vs {pr}", v.p);
            assert!(
                (v.i - ir).abs() < 1e-4 * ir.abs() + 1.0,
                "I {} vs {ir}",
                v.i
            );
            assert!(
                (v.j - jr).abs() < 1e-4 * jr.abs() + 0.1,
                "J {} vs {jr}",
                v.j
            );
        }
    }

    #[test]
    fn piecewise_duty_is_continuous_and_forward_backward_inverts() {
        let p = Params::thesis();
        let pn = &p.pneumatics;
        let s = Schedule::new(pn, 2e5, &[(0.0, 1.0), (0.03, 0.0)], 0.2);
        let a = s.at(0.03 - 1e-9);
        let b = s.at(0.03 + 1e-9);
        assert!((a.p - b.p).abs() < 1.0 && a.p > 3e5, "{a:?} {b:?}");
        let (pr, _, _) = rk4(pn, 2e5, 1.0, 0.03);
        let (pr, _, _) = rk4(pn, pr, 0.0, 0.07);
        assert!((s.at(0.1).p - pr).abs() < 30.0);
        for (p0, u) in [(6e5, 0.0), (2e5, 1.0)] {
            let q = advance(pn, p0, u, 0.05);
            let back = advance(pn, q, u, -0.05);
            assert!((back - p0).abs() < 1.0, "{p0} -> {q} -> {back}");
        }
    }
}
