//! Automatic generation of the synchronizer's look-up curves from the physics parameters
//! (thesis 3.2.2, Appendix 8.2.2–8.2.3), for every gear, bench and vehicle, in parallel.
//!
//! Every border is found with the numerical engagement model (`physics::numerical::engage`) and
//! carried from face contact t1 back to the dog's start t0 with the reverse-time model
//! (`FreeFly::carry_back` in `physics::reverse`, exhausting chamber during the free fly, as the algorithm does).

use super::lut::*;
use super::SyncError;
use dogsync_physics::analytical;
use dogsync_physics::chamber;
use dogsync_physics::numerical::{engage, Case, FreeFly, Options};
use dogsync_physics::params::{Gear, Params, Rig};
use rayon::prelude::*;
use std::collections::HashMap;
use std::sync::atomic::{AtomicUsize, Ordering};

/// Settings of the curve generation.
#[derive(Debug, Clone)]
pub struct CurveSettings {
    /// Pressure levels of the not-moving border and of the moving zone's slices (thesis: 51).
    pub n_p: usize,
    /// Bisection tolerance on Δω (rad/s) (thesis: 1/2¹² of the 1 rad/s start step).
    pub dw_tol: f64,
    /// Width of the synchronized state, not moving (59) / moving (60) (rad/s) (thesis: 2 / 3).
    pub window_not_moving: f64,
    /// Width of the moving synchronized state (60) (rad/s) (thesis: 3).
    pub window_moving: f64,
    /// Input shaft speeds after engagement (rpm) at the lower edges of the moving windows; the first
    /// is half of the engine low idle (the selector (80)), filled in automatically when empty.
    pub moving_rpm: Vec<f64>,
    /// Step of the synchronization time curve (rad/s) and its end (thesis: 25 and 200).
    pub t_sync_step: f64,
    /// Last Δω of the synchronization time curve (rad/s) (thesis: 200).
    pub t_sync_end: f64,
}

impl CurveSettings {
    /// The thesis' resolution.
    pub fn thesis(p: &Params) -> Self {
        let half = p.engine.idle_rpm / 2.0;
        Self {
            n_p: 51,
            dw_tol: 2e-3,
            window_not_moving: 2.0,
            window_moving: 3.0,
            moving_rpm: vec![half, half * 1.5, half * 2.5, half * 4.0],
            t_sync_step: 25.0,
            t_sync_end: 200.0,
        }
    }
    /// Coarse resolution for tests.
    pub fn coarse(p: &Params) -> Self {
        Self {
            n_p: 26,
            dw_tol: 1e-2,
            moving_rpm: vec![p.engine.idle_rpm / 2.0],
            ..Self::thesis(p)
        }
    }
}

/// One border question: is the engagement certain (P = 1) at face contact (Δω1, p1), exhausting?
struct Oracle<'a> {
    p: &'a Params,
    g: Gear,
    rig: Rig,
    w2: f64,
    o: Options,
}

impl Oracle<'_> {
    /// The input side without face contact at this oracle's gear, rig and ω2.
    fn fly(&self) -> FreeFly<'_> {
        FreeFly {
            p: self.p,
            g: &self.g,
            rig: self.rig,
            w2_rad_s: self.w2,
            o: &self.o,
        }
    }
    fn certain(&self, dw1: f64, p1: f64) -> bool {
        let dw1 = dw1.max(-self.w2);
        let c = Case::at_t1(self.g, self.rig, self.w2, dw1, p1);
        engage(self.p, &c, &self.o).p_engage >= 1.0 - 1e-12
    }
    /// Carry a contact state back over the free fly (exhausting) → state at t0 (eq 61–68).
    fn back(&self, dw1: f64, p1: f64) -> (f64, f64) {
        self.fly().carry_back(dw1, p1, 0.0, self.p.dog.t_fly_s)
    }
    /// Bisect between `a` (certain = ca) and `b` (certain = !ca) along Δω at pressure p.
    fn bisect_dw(&self, mut a: f64, mut b: f64, p1: f64, tol: f64) -> f64 {
        let ca = self.certain(a, p1);
        while (b - a).abs() > tol {
            let m = 0.5 * (a + b);
            if self.certain(m, p1) == ca {
                a = m;
            } else {
                b = m;
            }
        }
        0.5 * (a + b)
    }
    fn bisect_p(&self, dw1: f64, mut a: f64, mut b: f64, tol: f64) -> f64 {
        let ca = self.certain(dw1, a);
        while (b - a).abs() > tol {
            let m = 0.5 * (a + b);
            if self.certain(dw1, m) == ca {
                a = m;
            } else {
                b = m;
            }
        }
        0.5 * (a + b)
    }
}

fn pressures(p: &Params, n: usize) -> Vec<f64> {
    let (lo, hi) = (p.pneumatics.p_amb_pa, p.pneumatics.p_sup_pa);
    (0..n)
        .map(|k| lo + (hi - lo) * k as f64 / (n - 1).max(1) as f64)
        .collect()
}

/// Reverse exhaust trajectory from (dw, p) until p ≥ p_sup or `t_max` (thesis: 0.5 s, extended
/// here until the supply pressure is reached so that every loading path meets the curve).
fn reverse_exhaust(o: &Oracle, dw: f64, p1: f64, t_max: f64) -> Polyline {
    let mut line = Polyline::new();
    let (mut d, mut pp) = (dw, p1);
    line.push(d, pp);
    let h = 0.01;
    let mut t = 0.0;
    while t < t_max && pp < o.p.pneumatics.p_sup_pa - 1.0 {
        let (d2, p2) = o.fly().carry_back(d, pp, 0.0, h);
        d = d2;
        pp = p2.min(o.p.pneumatics.p_sup_pa);
        t += h;
        line.push(d, pp);
    }
    line
}

/// Lowest mismatch of the starting zone, not moving (74):
/// Δω_exh,min = (Δω_opt + i_ra ω_out + a/(b i_ma)) e^(λ Δt) − a/(b i_ma) − i_ra ω_out, λ = b i_ma²/J1.
pub fn dw_exh_min(p: &Params, g: &Gear, rig: Rig, w_out: f64) -> f64 {
    let (a, b) = (p.losses.a_nm, p.losses.b_nms_rad.max(1e-12));
    let lam = b * g.i_ma * g.i_ma / p.j1(g);
    let k = a / (b * g.i_ma);
    let dw_opt = analytical::dw_opt(p, g, rig);
    (dw_opt + g.i_ra * w_out + k) * (lam * p.dog.t_fly_s).exp() - k - g.i_ra * w_out
}

/// Prior-art window carried back from a full chamber: the Δω at t0 with p = p_sup from which an
/// exhausting free fly reaches the window centre.
fn prior_art(o: &Oracle, lo: f64, hi: f64) -> PriorArtWindow {
    let pn = &o.p.pneumatics;
    let p1 = chamber::advance(pn, pn.p_sup_pa, 0.0, o.p.dog.t_fly_s);
    let (dw0, _) = o.back(0.5 * (lo + hi), p1);
    PriorArtWindow {
        dw1_lo_rad_s: lo,
        dw1_hi_rad_s: hi,
        dw0_enable_rad_s: dw0,
    }
}

/// Not-moving curves (Appendix 8.2.2) for ω2 = 0.
pub fn not_moving(
    p: &Params,
    g: &Gear,
    rig: Rig,
    s: &CurveSettings,
) -> Result<NotMoving, SyncError> {
    let o = Oracle {
        p,
        g: *g,
        rig,
        w2: 0.0,
        o: Options::default(),
    };
    let err = |what: String| SyncError::Curves {
        gear: g.gear,
        rig,
        what,
    };
    // uncertain zone border at t1: Δω1(p), P = 1 right of it
    let mut zone_t1 = Polyline::new();
    let mut guess = analytical::dw_opt(p, g, rig).max(0.5);
    for p1 in pressures(p, s.n_p) {
        let mut hi = guess;
        let mut n = 0;
        while !o.certain(hi, p1) {
            hi *= 1.5;
            n += 1;
            if n > 40 {
                return Err(err(format!(
                    "no certain engagement up to {hi} rad/s at {p1} Pa"
                )));
            }
        }
        let mut lo = (hi * 0.8 - 1.0).max(0.0);
        while lo > 0.0 && o.certain(lo, p1) {
            lo = (lo - 2.0).max(0.0);
        }
        if o.certain(lo, p1) {
            return Err(err(format!("engagement certain at Δω1 = 0 at {p1} Pa")));
        }
        let b = o.bisect_dw(lo, hi, p1, s.dw_tol);
        zone_t1.push(b, p1);
        guess = b;
    }
    let zone_t0 = carry_line(&o, &zone_t1);
    // synchronized state (59): outside the zone, Δω1 ≤ min + window
    let w = zone_t1.dw_min() + s.window_not_moving;
    let mut eng = Polyline::new();
    let mut p_top = p.pneumatics.p_amb_pa;
    for k in 0..zone_t1.len() {
        if zone_t1.dw_rad_s[k] < w {
            eng.push(zone_t1.dw_rad_s[k], zone_t1.p_pa[k]);
            p_top = zone_t1.p_pa[k];
        } else {
            // interpolate where the border reaches the window's edge
            let (d0, q0) = (zone_t1.dw_rad_s[k - 1], zone_t1.p_pa[k - 1]);
            let (d1, q1) = (zone_t1.dw_rad_s[k], zone_t1.p_pa[k]);
            p_top = q0 + (q1 - q0) * (w - d0) / (d1 - d0);
            eng.push(w, p_top);
            break;
        }
    }
    let n_edge = 25;
    let mut edge_t1 = Polyline::new();
    for k in 0..=n_edge {
        let q = p_top + (p.pneumatics.p_amb_pa - p_top) * k as f64 / n_edge as f64;
        edge_t1.push(w, q);
        eng.push(w, q);
    }
    let start_zone = carry_line(&o, &eng);
    let edge_t0 = carry_line(&o, &edge_t1);
    let starting_curve = Curve::from_points(&edge_t0.points());
    // exhaust zone: reverse exhaust trajectories from the starting zone's lowest and highest points
    let (k_top, _) =
        start_zone
            .p_pa
            .iter()
            .enumerate()
            .fold(
                (0, f64::NEG_INFINITY),
                |acc, (k, &q)| if q > acc.1 { (k, q) } else { acc },
            );
    let bottom = (edge_t0.dw_rad_s[n_edge], p.pneumatics.p_amb_pa + 1.0);
    let low = reverse_exhaust(&o, bottom.0, bottom.1, 3.0);
    let high = reverse_exhaust(&o, start_zone.dw_rad_s[k_top], start_zone.p_pa[k_top], 3.0);
    let mut exhaust_zone = Polyline::new();
    for k in (k_top..start_zone.len()).rev() {
        exhaust_zone.push(start_zone.dw_rad_s[k], start_zone.p_pa[k]);
    }
    for (d, q) in high.points() {
        exhaust_zone.push(d, q);
    }
    for (d, q) in low.points().into_iter().rev() {
        exhaust_zone.push(d, q);
    }
    let exhaust_curve = Curve::from_points(&low.points());
    let sync_t1 = eng;
    let max_border = zone_t1.dw_max();
    let prior = prior_art(&o, max_border, max_border + s.window_not_moving);
    Ok(NotMoving {
        zone_t1,
        zone_t0,
        sync_t1,
        start_zone,
        exhaust_zone,
        exhaust_curve,
        starting_curve,
        window_rad_s: s.window_not_moving,
        prior_art: prior,
    })
}

fn carry_line(o: &Oracle, l: &Polyline) -> Polyline {
    let mut out = Polyline::new();
    for (d, q) in l.points() {
        let (d0, q0) = o.back(d, q);
        out.push(d0, q0);
    }
    out
}

/// Closed uncertain zone at t1 for ω2 > 0, traced in pressure slices (left border bottom → top,
/// then right border top → bottom). Empty when no uncertain point exists near Δω1 = 0 at ambient.
fn moving_zone(o: &Oracle, s: &CurveSettings) -> Polyline {
    let p = o.p;
    let tol = s.dw_tol;
    let lo_lim = -o.w2;
    let span = 4.0 * analytical::dw_opt(p, &o.g, o.rig).max(1.0);
    let find_inside = |p1: f64, a: f64, b: f64| -> Option<f64> {
        let n = 16;
        let mid = 0.5 * (a + b);
        if !o.certain(mid, p1) {
            return Some(mid);
        }
        (1..n)
            .map(|k| a + (b - a) * k as f64 / n as f64)
            .find(|&d| !o.certain(d, p1))
    };
    let mut left = Vec::new();
    let mut right = Vec::new();
    let (mut a, mut b) = ((-span).max(lo_lim), span);
    for p1 in pressures(p, s.n_p) {
        let Some(inside) = find_inside(p1, a, b) else {
            break;
        };
        // left border: from `inside` towards lower Δω
        let mut l = inside - 1.0;
        while l > lo_lim && !o.certain(l, p1) {
            l -= 1.0;
        }
        let dl = if l <= lo_lim && !o.certain(lo_lim, p1) {
            lo_lim
        } else {
            o.bisect_dw(l.max(lo_lim), inside, p1, tol)
        };
        let mut r = inside + 1.0;
        let mut n = 0;
        while !o.certain(r, p1) && n < 200 {
            r += 1.0;
            n += 1;
        }
        let dr = o.bisect_dw(inside, r, p1, tol);
        left.push((dl, p1));
        right.push((dr, p1));
        a = dl;
        b = dr;
    }
    let mut z = Polyline::new();
    if left.is_empty() {
        return z;
    }
    // refine the top: bisect pressure at the last slice's centre
    let (dl, pl) = *left.last().unwrap();
    let (dr, _) = *right.last().unwrap();
    let dc = 0.5 * (dl + dr);
    let dp = (p.pneumatics.p_sup_pa - p.pneumatics.p_amb_pa) / (s.n_p - 1).max(1) as f64;
    let top = if pl < p.pneumatics.p_sup_pa - 1.0 && o.certain(dc, pl + dp) {
        Some(o.bisect_p(dc, pl, pl + dp, 200.0))
    } else {
        None
    };
    for &(d, q) in &left {
        z.push(d, q);
    }
    if let Some(t) = top {
        z.push(dc, t);
    }
    for &(d, q) in right.iter().rev() {
        z.push(d, q);
    }
    z
}

/// First intersection of polyline `a` (in its order) with polyline `b`: (index in a, point).
fn intersect(a: &Polyline, b: &Polyline) -> Option<(usize, f64, f64)> {
    for i in 1..a.len() {
        let (x1, y1, x2, y2) = (a.dw_rad_s[i - 1], a.p_pa[i - 1], a.dw_rad_s[i], a.p_pa[i]);
        for j in 1..b.len() {
            let (x3, y3, x4, y4) = (b.dw_rad_s[j - 1], b.p_pa[j - 1], b.dw_rad_s[j], b.p_pa[j]);
            let den = (x1 - x2) * (y3 - y4) - (y1 - y2) * (x3 - x4);
            if den.abs() < 1e-30 {
                continue;
            }
            let t = ((x1 - x3) * (y3 - y4) - (y1 - y3) * (x3 - x4)) / den;
            let u = -((x1 - x2) * (y1 - y3) - (y1 - y2) * (x1 - x3)) / den;
            if (0.0..=1.0).contains(&t) && (0.0..=1.0).contains(&u) {
                return Some((i, x1 + t * (x2 - x1), y1 + t * (y2 - y1)));
            }
        }
    }
    None
}

/// Insert `n − 1` points between successive points of a path.
fn densify(pts: &[(f64, f64)], n: usize) -> Vec<(f64, f64)> {
    let mut out = Vec::new();
    for w in pts.windows(2) {
        for k in 0..n {
            let f = k as f64 / n as f64;
            out.push((
                w[0].0 + f * (w[1].0 - w[0].0),
                w[0].1 + f * (w[1].1 - w[0].1),
            ));
        }
    }
    out.extend(pts.last().copied());
    out
}

/// Verify each starting point with the forward model (exhausting free fly, then engagement): a point
/// whose contact state is uncertain is moved to lower Δω until it is certain (interpolation between
/// traced border points must never put the curve inside the uncertain starting zone).
fn verify_left(o: &Oracle, pts: &[(f64, f64)]) -> Vec<(f64, f64)> {
    let fly = o.p.dog.t_fly_s;
    pts.iter()
        .map(|&(d0, q0)| {
            let mut d = d0;
            for _ in 0..200 {
                let (d1, q1) = o.fly().step(d, q0, 0.0, fly);
                if o.certain(d1, q1) && o.certain(d1 - 0.3, q1) || d1 <= -o.w2 {
                    break;
                }
                d -= 0.1;
            }
            (d, q0)
        })
        .collect()
}

/// Moving curves (Appendix 8.2.3) for one vehicle-speed window.
pub fn moving(
    p: &Params,
    g: &Gear,
    rig: Rig,
    w_is_rpm: f64,
    s: &CurveSettings,
) -> Result<MovingWindow, SyncError> {
    let w2 = w_is_rpm * std::f64::consts::PI / 30.0 / (g.i_sp * g.i_ma);
    let o = Oracle {
        p,
        g: *g,
        rig,
        w2,
        o: Options::default(),
    };
    let pn = &p.pneumatics;
    let zone_t1 = moving_zone(&o, s);
    let zone_t0 = carry_line(&o, &zone_t1);
    // zero-speed curve: Δω1 = 0 carried back, for p1 up to the pressure a full chamber reaches at t1
    let p1_max = chamber::advance(pn, pn.p_sup_pa, 0.0, p.dog.t_fly_s);
    let n = 25;
    let mut zero_t1 = Polyline::new();
    for k in 0..n {
        zero_t1.push(
            0.0,
            pn.p_amb_pa + (p1_max - pn.p_amb_pa) * k as f64 / (n - 1) as f64,
        );
    }
    let zero_speed = carry_line(&o, &zero_t1);
    // limit curve: the uncertain starting zone's left border up to the zero-speed curve, then that curve
    let n_left = zone_t1.len().div_ceil(2);
    let mut left_t0 = Polyline::new();
    for k in 0..n_left.min(zone_t0.len()) {
        left_t0.push(zone_t0.dw_rad_s[k], zone_t0.p_pa[k]);
    }
    let mut lim: Vec<(f64, f64)> = Vec::new();
    match intersect(&left_t0, &zero_speed) {
        Some((i, x, y)) => {
            lim.extend(left_t0.points().into_iter().take(i));
            lim.push((x, y));
            lim.extend(
                zero_speed
                    .points()
                    .into_iter()
                    .filter(|&(d, q)| d > x && q > y),
            );
        }
        None => {
            // the zone lies left of the zero-speed curve: guard its left border, then the zero-speed curve
            lim.extend(left_t0.points());
            let top = left_t0
                .p_pa
                .iter()
                .copied()
                .fold(f64::NEG_INFINITY, f64::max);
            lim.extend(zero_speed.points().into_iter().filter(|&(_, q)| q > top));
        }
    }
    let limit_curve = Curve::from_points(&verify_left(&o, &densify(&lim, 4)));
    // synchronized state (60) at t1: −window ≤ Δω1 < 0 outside the zone, and its starting zone
    let mut sync_t1 = Polyline::new();
    for (d, q) in zero_t1.points() {
        sync_t1.push(d, q);
    }
    for (_, q) in zero_t1.points().into_iter().rev() {
        sync_t1.push(-s.window_moving, q);
    }
    let start_zone = carry_line(&o, &sync_t1);
    // synchronization time curve: loading from ambient at Δω until the limit curve is crossed
    let mut t_sync = Table::default();
    let d_first = limit_curve
        .dw_rad_s
        .first()
        .copied()
        .unwrap_or(0.0)
        .max(0.0);
    let mut d = d_first;
    while d <= s.t_sync_end + 1e-9 {
        t_sync.x.push(d);
        t_sync.y.push(time_to_limit(&o, &limit_curve, d));
        d += s.t_sync_step;
    }
    Ok(MovingWindow {
        w2_rad_s: w2,
        w_is_after_rpm: w_is_rpm,
        zone_t1,
        zone_t0,
        sync_t1,
        start_zone,
        zero_speed,
        limit_curve,
        t_sync_s: t_sync,
        window_rad_s: s.window_moving,
    })
}

/// Time from the start of loading at (Δω, p_amb) until the limit curve is crossed (s).
fn time_to_limit(o: &Oracle, c: &Curve, dw0: f64) -> f64 {
    let h = 1e-3;
    let (mut d, mut q) = (dw0, o.p.pneumatics.p_amb_pa);
    let mut t = 0.0;
    while !c.crossed(d, q) && t < 5.0 {
        let (d2, q2) = o.fly().step(d, q, 1.0, h);
        d = d2;
        q = q2;
        t += h;
        if d <= -o.w2 + 1e-9 {
            break;
        }
    }
    t
}

/// Work items: one not-moving and one per moving window for each distinct (ratios, inertias).
#[derive(Debug, Clone, Copy)]
enum Job {
    NotMoving,
    Moving(usize),
}

/// Key of physically identical gears (same ratios seen by the dog and the same inertias).
fn key(p: &Params, g: &Gear, rig: Rig) -> String {
    format!(
        "{:.9}|{:.9}|{:.9}|{:.9}",
        g.i_sp,
        g.i_ma,
        p.j1(g),
        p.j2(g, rig)
    )
}

/// Generate the full table for all gears on the given rigs, in parallel. `progress(done, total)`
/// is called after every work item (from worker threads).
pub fn generate(
    p: &Params,
    rigs: &[Rig],
    s: &CurveSettings,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<Lut, SyncError> {
    let mut uniq: Vec<(Gear, Rig)> = Vec::new();
    let mut seen: HashMap<String, usize> = HashMap::new();
    let mut map: Vec<(Gear, Rig, usize)> = Vec::new();
    for &rig in rigs {
        for g in &p.gears {
            let k = key(p, g, rig);
            let idx = *seen.entry(k).or_insert_with(|| {
                uniq.push((*g, rig));
                uniq.len() - 1
            });
            map.push((*g, rig, idx));
        }
    }
    let mut jobs: Vec<(usize, Job)> = Vec::new();
    for u in 0..uniq.len() {
        jobs.push((u, Job::NotMoving));
        for w in 0..s.moving_rpm.len() {
            jobs.push((u, Job::Moving(w)));
        }
    }
    let total = jobs.len();
    let done = AtomicUsize::new(0);
    enum Res {
        N(NotMoving),
        M(MovingWindow),
    }
    let results: Vec<Result<(usize, Job, Res), SyncError>> = jobs
        .par_iter()
        .map(|&(u, job)| {
            let (g, rig) = uniq[u];
            let r = match job {
                Job::NotMoving => not_moving(p, &g, rig, s).map(Res::N),
                Job::Moving(w) => moving(p, &g, rig, s.moving_rpm[w], s).map(Res::M),
            };
            progress(done.fetch_add(1, Ordering::Relaxed) + 1, total);
            r.map(|r| (u, job, r))
        })
        .collect();
    let mut nm: Vec<Option<NotMoving>> = vec![None; uniq.len()];
    let mut mv: Vec<Vec<Option<MovingWindow>>> = vec![vec![None; s.moving_rpm.len()]; uniq.len()];
    for r in results {
        let (u, job, res) = r?;
        match (job, res) {
            (Job::NotMoving, Res::N(n)) => nm[u] = Some(n),
            (Job::Moving(w), Res::M(m)) => mv[u][w] = Some(m),
            _ => unreachable!("job and result kinds match"),
        }
    }
    let mut curves = Vec::new();
    for (g, rig, u) in map {
        let not_moving = nm[u].clone().expect("every job ran");
        let mut moving: Vec<MovingWindow> = mv[u]
            .iter()
            .map(|m| m.clone().expect("every job ran"))
            .collect();
        moving.sort_by(|a, b| a.w2_rad_s.total_cmp(&b.w2_rad_s));
        let o = Oracle {
            p,
            g,
            rig,
            w2: moving[0].w2_rad_s,
            o: Options::default(),
        };
        let z = &moving[0].zone_t1;
        let hi = if z.is_empty() {
            0.0
        } else {
            z.dw_min().min(0.0)
        };
        let moving_prior_art = prior_art(&o, hi - s.window_moving, hi);
        curves.push(GearCurves {
            gear: g.gear,
            rig,
            dw_opt_rad_s: analytical::dw_opt(p, &g, rig),
            dw_exh_min_rad_s: dw_exh_min(p, &g, rig, 0.0),
            w_out_sel_rad_s: p.idle_rad_s() / (2.0 * g.total()),
            not_moving,
            moving,
            moving_prior_art,
        });
    }
    Ok(Lut {
        format_version: LUT_FORMAT_VERSION,
        params_hash: p.hash_hex(),
        generator: format!(
            "dogsync {} curves: n_p = {}, dw_tol = {} rad/s, windows {} / {} rad/s, moving windows at {:?} rpm",
            env!("CARGO_PKG_VERSION"),
            s.n_p,
            s.dw_tol,
            s.window_not_moving,
            s.window_moving,
            s.moving_rpm
        ),
        t_fly_s: p.dog.t_fly_s,
        curves,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eq_74_lowest_starting_mismatch_exceeds_dw_opt_by_the_loss_effect() {
        let p = Params::thesis();
        for n in [1u8, 3, 5] {
            let g = p.gear(n).unwrap();
            let opt = analytical::dw_opt(&p, &g, Rig::Bench);
            let m = dw_exh_min(&p, &g, Rig::Bench, 0.0);
            // friction losses during 0.1 s: about (a i_ma / J1) · 0.1 s more at t0
            let approx = opt + p.losses.a_nm * g.i_ma / p.j1(&g) * p.dog.t_fly_s;
            assert!(
                m > opt && (m - approx).abs() < 0.1 * (approx - opt) + 0.05,
                "gear {n}: {m} vs {approx}"
            );
        }
    }

    #[test]
    fn not_moving_border_starts_near_dw_opt_and_curves_are_consistent() {
        let p = Params::thesis();
        let g = p.gear(5).unwrap();
        let s = CurveSettings::coarse(&p);
        let nm = not_moving(&p, &g, Rig::Bench, &s).unwrap();
        // at ambient the border is the analytical optimum shifted by the numerical model's losses
        let opt = analytical::dw_opt(&p, &g, Rig::Bench);
        let b0 = nm.zone_t1.dw_rad_s[0];
        assert!((b0 - opt).abs() < 0.3 * opt, "border {b0} vs dw_opt {opt}");
        // a brake during the face friction phase needs more mismatch: the border rises with pressure
        assert!(nm.zone_t1.dw_rad_s.last().unwrap() > &b0);
        // carried back, every border point needs more mismatch at t0 (losses, brake during the fly)
        for k in 0..nm.zone_t1.len() {
            assert!(nm.zone_t0.dw_rad_s[k] > nm.zone_t1.dw_rad_s[k]);
            assert!(nm.zone_t0.p_pa[k] >= nm.zone_t1.p_pa[k] - 1.0);
        }
        // starting the dog on the starting curve lands on the synchronized state's edge (forward check)
        let o = Oracle {
            p: &p,
            g,
            rig: Rig::Bench,
            w2: 0.0,
            o: Options::default(),
        };
        let w = nm.zone_t1.dw_min() + 2.0;
        // (the curve's last point is the window edge's top, on the zone border itself)
        for k in 0..nm.starting_curve.dw_rad_s.len() - 1 {
            let (d0, q0) = (nm.starting_curve.dw_rad_s[k], nm.starting_curve.p_pa[k]);
            let (d1, q1) = o.fly().step(d0, q0, 0.0, p.dog.t_fly_s);
            assert!(
                (d1 - w).abs() < 0.05,
                "starting curve point {k} lands at {d1}, window edge {w}"
            );
            assert!(
                o.certain(d1 - 0.05, q1),
                "point {k}: ({d1}, {q1}) is uncertain"
            );
        }
        // the exhaust curve is an exhaust trajectory ending at the starting zone's bottom corner
        let e = &nm.exhaust_curve;
        assert!(e.dw_rad_s.len() > 5);
        assert!(
            *e.p_pa.last().unwrap() > 8e5,
            "reaches near supply: {}",
            e.p_pa.last().unwrap()
        );
    }

    #[test]
    fn moving_limit_curve_start_lands_outside_the_zone_below_zero() {
        let p = Params::thesis();
        let g = p.gear(5).unwrap();
        let s = CurveSettings::coarse(&p);
        let w = moving(&p, &g, Rig::Vehicle, 300.0, &s).unwrap();
        assert!(w.limit_curve.dw_rad_s.len() >= 3);
        let o = Oracle {
            p: &p,
            g,
            rig: Rig::Vehicle,
            w2: w.w2_rad_s,
            o: Options::default(),
        };
        // just left of the limit curve (0.2 rad/s), exhausting during the fly: certain engagement, Δω1 < 0.5
        let mut checked = 0;
        for k in 0..w.limit_curve.dw_rad_s.len() {
            let (d0, q0) = (w.limit_curve.dw_rad_s[k] - 0.2, w.limit_curve.p_pa[k]);
            if q0 > p.pneumatics.p_sup_pa || q0 < p.pneumatics.p_amb_pa + 1e3 {
                continue;
            }
            let (d1, q1) = o.fly().step(d0, q0, 0.0, p.dog.t_fly_s);
            assert!(d1 < 0.5, "point {k}: lands at Δω1 = {d1}");
            assert!(o.certain(d1, q1), "point {k}: ({d1}, {q1}) is uncertain");
            checked += 1;
        }
        assert!(checked >= 3);
        // the synchronization time grows with the mismatch to remove
        let t = &w.t_sync_s.y;
        assert!(
            t.windows(2).all(|x| x[1] >= x[0]) && t.last().unwrap() > &0.1,
            "{t:?}"
        );
    }
}
