//! Statistics of the models against the thesis' real bench data (Tables 9–11, eq 27–29): per mismatch
//! speed class the mean model P over the class, the measured frequency, the confidence interval
//! half-width 1/sqrt(4N(1−δ)), inside/outside and the binomial log-likelihood.

use crate::analytical;
use crate::numerical::{self, Case, Options};
use crate::params::{Params, Rig};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Errors of reading the engagement statistics.
#[derive(Debug, thiserror::Error)]
pub enum EngagementStatsError {
    /// The file could not be read.
    #[error("cannot read {path}")]
    Io {
        /// The statistics file.
        path: String,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// A row is malformed.
    #[error("{path}:{line}: {why}")]
    Parse {
        /// The statistics file.
        path: String,
        /// Line number, 1-based.
        line: usize,
        /// What is wrong with the row.
        why: String,
    },
    /// The file has a header but no data rows.
    #[error("{path}: no data rows")]
    Empty {
        /// The statistics file.
        path: String,
    },
    /// The number of midpoint-rule points per class is out of its range.
    #[error("bad statistics option: points per class = {points} must be in {}..={}", range.start(), range.end())]
    BadPoints {
        /// The number given.
        points: usize,
        /// The numbers allowed.
        range: std::ops::RangeInclusive<usize>,
    },
    /// The clip epsilon is out of its range.
    #[error("bad statistics option: clip epsilon = {eps} must be in {range}")]
    BadClip {
        /// The epsilon given.
        eps: f64,
        /// The values allowed.
        range: crate::numerical::Interval,
    },
    /// The parameters could not be loaded.
    #[error(transparent)]
    Params(#[from] crate::params::ParamsError),
}

/// One class of Tables 9–11: mismatch speed interval at face contact, trials and successes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Class {
    /// Gear number.
    pub gear: u8,
    /// Lower end of the mismatch speed class at face contact (rad/s).
    pub lo_rad_s: f64,
    /// Upper end of the class (rad/s).
    pub hi_rad_s: f64,
    /// Shifts in the class, N.
    pub trials: u32,
    /// Successful engagements among them.
    pub successes: u32,
}

/// Parse the CSV (`gear,class_low_rad_s,class_high_rad_s,trials,successes`, `#` comments, one header).
pub fn parse_csv(text: &str, path: &str) -> Result<Vec<Class>, EngagementStatsError> {
    let mut out = Vec::new();
    let mut header = false;
    for (k, raw) in text.lines().enumerate() {
        let line = k + 1;
        let l = raw.trim();
        if l.is_empty() || l.starts_with('#') {
            continue;
        }
        let err = |why: String| EngagementStatsError::Parse {
            path: path.to_string(),
            line,
            why,
        };
        let f: Vec<&str> = l.split(',').map(|s| s.trim()).collect();
        if !header {
            let want = [
                "gear",
                "class_low_rad_s",
                "class_high_rad_s",
                "trials",
                "successes",
            ];
            if f != want {
                return Err(err(format!(
                    "header must be {}, found {l:?}",
                    want.join(",")
                )));
            }
            header = true;
            continue;
        }
        if f.len() != 5 {
            return Err(err(format!("expected 5 fields, found {}", f.len())));
        }
        let num = |i: usize, name: &str| -> Result<f64, EngagementStatsError> {
            f[i].parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| err(format!("{name} = {:?} is not a number", f[i])))
        };
        let int = |i: usize, name: &str| -> Result<u32, EngagementStatsError> {
            f[i].parse::<u32>()
                .map_err(|_| err(format!("{name} = {:?} is not a non-negative integer", f[i])))
        };
        let gear = f[0]
            .parse::<u8>()
            .map_err(|_| err(format!("gear = {:?} is not a gear number", f[0])))?;
        let c = Class {
            gear,
            lo_rad_s: num(1, "class_low_rad_s")?,
            hi_rad_s: num(2, "class_high_rad_s")?,
            trials: int(3, "trials")?,
            successes: int(4, "successes")?,
        };
        if c.hi_rad_s <= c.lo_rad_s {
            return Err(err(format!(
                "class_high_rad_s = {} must exceed class_low_rad_s = {}",
                c.hi_rad_s, c.lo_rad_s
            )));
        }
        if c.trials == 0 || c.successes > c.trials {
            return Err(err(format!(
                "need 0 < trials and successes <= trials, found trials = {}, successes = {}",
                c.trials, c.successes
            )));
        }
        out.push(c);
    }
    if out.is_empty() {
        return Err(EngagementStatsError::Empty {
            path: path.to_string(),
        });
    }
    Ok(out)
}

/// Read and parse the CSV file.
pub fn load_csv(path: &Path) -> Result<Vec<Class>, EngagementStatsError> {
    let name = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| EngagementStatsError::Io {
        path: name.clone(),
        source: e,
    })?;
    parse_csv(&text, &name)
}

/// Interval half-width ε = 1/sqrt(4 N (1 − δ)) for confidence level δ (eq 27–29).
pub fn ci_half_width(trials: u32, delta_conf: f64) -> f64 {
    1.0 / (4.0 * trials as f64 * (1.0 - delta_conf)).sqrt()
}

/// Binomial log-likelihood k ln P + (N − k) ln(1 − P) (without the model-free binomial coefficient),
/// with P clipped to [1/(2N), 1 − 1/(2N)] ([`Clip::HalfTrial`]).
///
/// Convention for a model P = 1 (or 0) contradicted by the data (a failure in a class where the model
/// says "always engages"): P is clipped to [1/(2N), 1 − 1/(2N)] with N the class' trials — half a trial,
/// i.e. the model is credited with the resolution of the experiment. The thesis itself reports no
/// log-likelihood (docs/physics-validation.md gives what the other conventions give).
pub fn binomial_loglik(p_model: f64, trials: u32, successes: u32) -> f64 {
    binomial_loglik_clipped(p_model, trials, successes, Clip::HalfTrial)
}

/// Binomial log-likelihood with an explicit clip of P (see [`Clip`]).
pub fn binomial_loglik_clipped(p_model: f64, trials: u32, successes: u32, clip: Clip) -> f64 {
    let n = trials as f64;
    let k = successes as f64;
    let eps = match clip {
        Clip::HalfTrial => 0.5 / n,
        Clip::Eps(e) => e,
    };
    let p = p_model.clamp(eps, 1.0 - eps);
    let mut l = 0.0;
    if k > 0.0 {
        l += k * p.ln();
    }
    if n - k > 0.0 {
        l += (n - k) * (1.0 - p).ln();
    }
    l
}

/// How P is kept away from 0 and 1 in the log-likelihood (a model P = 1 contradicted by one failure
/// would otherwise give −∞).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Clip {
    /// [1/(2N), 1 − 1/(2N)], N the class' trials (default).
    HalfTrial,
    /// [ε, 1 − ε] with a fixed ε in (0, 0.5).
    Eps(f64),
}

/// How a class' model P is formed from the curve P(Δω1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ClassMean {
    /// Uniform average over [lo, hi] by the midpoint rule with this many points (default 200).
    Uniform {
        /// Number of midpoint-rule points across the class.
        points: usize,
    },
    /// P at the class midpoint (lo + hi)/2.
    Midpoint,
}

/// Readings of the statistics that the thesis leaves open (the defaults are dogsync's choice; the
/// others are kept to reproduce the hypothesis table of docs/physics-validation.md).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StatsOptions {
    /// How the model P of a class is formed.
    pub mean: ClassMean,
    /// How P is clipped before the log-likelihood.
    pub clip: Clip,
}

impl Default for StatsOptions {
    fn default() -> Self {
        StatsOptions {
            mean: ClassMean::Uniform {
                points: POINTS_PER_CLASS,
            },
            clip: Clip::HalfTrial,
        }
    }
}

/// Allowed midpoint-rule points per class.
pub const POINTS_RANGE: std::ops::RangeInclusive<usize> = 1..=100_000;
/// Allowed clip epsilon.
pub const CLIP_RANGE: crate::numerical::Interval = crate::numerical::Interval::open(0.0, 0.5);

impl StatsOptions {
    /// Check the options (bad value → error naming it).
    pub fn validate(&self) -> Result<(), EngagementStatsError> {
        if let ClassMean::Uniform { points } = self.mean {
            if !POINTS_RANGE.contains(&points) {
                return Err(EngagementStatsError::BadPoints {
                    points,
                    range: POINTS_RANGE,
                });
            }
        }
        if let Clip::Eps(e) = self.clip {
            if !CLIP_RANGE.contains(e) {
                return Err(EngagementStatsError::BadClip {
                    eps: e,
                    range: CLIP_RANGE,
                });
            }
        }
        Ok(())
    }
}

/// One class evaluated for one model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClassResult {
    /// Gear number.
    pub gear: u8,
    /// Lower end of the class (rad/s).
    pub lo_rad_s: f64,
    /// Upper end of the class (rad/s).
    pub hi_rad_s: f64,
    /// Shifts in the class, N.
    pub trials: u32,
    /// Successful engagements.
    pub successes: u32,
    /// Observed success frequency, successes / N.
    pub frequency: f64,
    /// Half-width of the confidence interval, 1/√(4N(1 − δ)).
    pub ci_half_width: f64,
    /// The model's engagement probability for the class.
    pub p_model: f64,
    /// Whether `p_model` lies within frequency ± half-width.
    pub inside_ci: bool,
    /// Binomial log-likelihood of the successes under the clipped `p_model`.
    pub loglik: f64,
}

/// Mean P of a model uniformly over [lo, hi] by the midpoint rule with `n` points.
pub fn class_mean(lo: f64, hi: f64, n: usize, f: impl Fn(f64) -> f64) -> f64 {
    let h = (hi - lo) / n as f64;
    (0..n).map(|i| f(lo + (i as f64 + 0.5) * h)).sum::<f64>() / n as f64
}

/// Evaluate one class for a model P(Δω1) (uniform mean with `n` points, half-trial clip).
pub fn evaluate(c: &Class, delta_conf: f64, n: usize, f: impl Fn(f64) -> f64) -> ClassResult {
    evaluate_with(
        c,
        delta_conf,
        &StatsOptions {
            mean: ClassMean::Uniform { points: n },
            clip: Clip::HalfTrial,
        },
        f,
    )
}

/// Evaluate one class for a model P(Δω1) with explicit readings (eq 27–29).
pub fn evaluate_with(
    c: &Class,
    delta_conf: f64,
    o: &StatsOptions,
    f: impl Fn(f64) -> f64,
) -> ClassResult {
    let pm = match o.mean {
        ClassMean::Uniform { points } => class_mean(c.lo_rad_s, c.hi_rad_s, points, f),
        ClassMean::Midpoint => f(0.5 * (c.lo_rad_s + c.hi_rad_s)),
    };
    let freq = c.successes as f64 / c.trials as f64;
    let eps = ci_half_width(c.trials, delta_conf);
    ClassResult {
        gear: c.gear,
        lo_rad_s: c.lo_rad_s,
        hi_rad_s: c.hi_rad_s,
        trials: c.trials,
        successes: c.successes,
        frequency: freq,
        ci_half_width: eps,
        p_model: pm,
        inside_ci: (pm - freq).abs() <= eps,
        loglik: binomial_loglik_clipped(pm, c.trials, c.successes, o.clip),
    }
}

/// Both models over all classes (bench J2, not moving ω2 = 0, no brake; the numerical model with
/// friction losses, starting at face contact).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Report {
    /// Classes under the analytical model (eq 24).
    pub analytical: Vec<ClassResult>,
    /// Classes under the numerical model (eq 30–45).
    pub numerical: Vec<ClassResult>,
}

/// Points per class for the class means.
pub const POINTS_PER_CLASS: usize = 200;

/// Compute both models' class results with the default readings ([`StatsOptions::default`]).
pub fn report(p: &Params, classes: &[Class]) -> Result<Report, crate::params::ParamsError> {
    let o = StatsOptions::default();
    let mut ana = Vec::new();
    let mut num = Vec::new();
    for c in classes {
        let (a, n) = class_pair(p, c, &o)?;
        ana.push(a);
        num.push(n);
    }
    Ok(Report {
        analytical: ana,
        numerical: num,
    })
}

/// Compute both models' class results with explicit readings.
pub fn report_with(
    p: &Params,
    classes: &[Class],
    o: &StatsOptions,
) -> Result<Report, EngagementStatsError> {
    o.validate()?;
    let mut ana = Vec::new();
    let mut num = Vec::new();
    for c in classes {
        let (a, n) = class_pair(p, c, o)?;
        ana.push(a);
        num.push(n);
    }
    Ok(Report {
        analytical: ana,
        numerical: num,
    })
}

/// One class for both models: analytical (eq 24) and numerical with friction losses, no brake, from
/// face contact t1 with the chamber at ambient (eq 30–45), bench J2, not moving (ω2 = 0).
fn class_pair(
    p: &Params,
    c: &Class,
    o: &StatsOptions,
) -> Result<(ClassResult, ClassResult), crate::params::ParamsError> {
    let g = p.gear(c.gear)?;
    let delta = p.stats.delta_conf;
    let no = Options {
        brake: false,
        ..Options::default()
    };
    let a = evaluate_with(c, delta, o, |dw| analytical::prob(p, &g, Rig::Bench, dw));
    let n = evaluate_with(c, delta, o, |dw| {
        let case = Case::at_t1(g, Rig::Bench, 0.0, dw, p.pneumatics.p_amb_pa);
        numerical::engage(p, &case, &no).p_engage
    });
    Ok((a, n))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::numerical::{self, Case, Options};

    fn thesis_classes() -> Vec<Class> {
        let text = include_str!("../../../data/engagement_statistics.csv");
        parse_csv(text, "engagement_statistics.csv").unwrap()
    }

    fn sum(v: &[ClassResult], g: u8) -> f64 {
        v.iter().filter(|c| c.gear == g).map(|c| c.loglik).sum()
    }

    fn outside(v: &[ClassResult]) -> Vec<(u8, f64)> {
        v.iter()
            .filter(|c| !c.inside_ci)
            .map(|c| (c.gear, c.lo_rad_s))
            .collect()
    }

    fn gains(r: &Report) -> [f64; 3] {
        [1u8, 3, 5].map(|g| sum(&r.numerical, g) - sum(&r.analytical, g))
    }

    /// What eq 24 and eq 30–45 give on Tables 9–11 with the default readings. The per-class means and
    /// the gains were cross-checked by an independent implementation (`tests/stats_hypotheses.py`:
    /// closed-form analytical P, explicit time-stepping of the slip phase), which agrees to 4 decimals.
    /// Eq 30 as `shared/spec/model.md` states it: 5 / 1 classes outside, gain 73.0
    /// (docs/physics-validation.md).
    #[test]
    fn thesis_tables_against_both_models() {
        let p = Params::thesis();
        let r = report(&p, &thesis_classes()).unwrap();
        assert_eq!(r.analytical.len(), 27);
        // the data: 5072 shifts
        let n: u32 = r.analytical.iter().map(|c| c.trials).sum();
        assert_eq!(n, 5072);
        // numerical model with friction losses: exactly gear 5 [4, 5] outside (1 of 27)
        assert_eq!(outside(&r.numerical), vec![(5, 4.0)]);
        // analytical: these five; gear 3 [3.5, 4.5] misses its interval by 0.0057 only
        assert_eq!(
            outside(&r.analytical),
            vec![(1, 1.8), (1, 2.7), (3, 2.6), (3, 3.5), (5, 3.0)]
        );
        let c = &r.analytical[14];
        assert_eq!((c.gear, c.lo_rad_s), (3, 3.5));
        let margin = (c.p_model - c.frequency).abs() - c.ci_half_width;
        assert!((margin - 0.0057).abs() < 2e-4, "{margin}");
        // log-likelihood gain numerical − analytical per gear and in total
        let gn = gains(&r);
        for (g, want) in gn.iter().zip([23.71, 46.43, 2.87]) {
            assert!((g - want).abs() < 0.02, "{gn:?}");
        }
        let total: f64 = gn.iter().sum();
        assert!((total - 73.01).abs() < 0.05, "{total}");
        // the losses fix all five analytical misses
        for (a, nu) in r.analytical.iter().zip(&r.numerical) {
            if !a.inside_ci {
                assert!(
                    nu.inside_ci,
                    "gear {} [{}, ..] not fixed",
                    a.gear, a.lo_rad_s
                );
            }
            // losses can only lower P (eq 30: they decelerate the gear wheel during the slip); the
            // numerical model also counts the tiny turning during the 0.24 ms impact (< 1e-5 in P)
            assert!(nu.p_model <= a.p_model + 1e-5, "{nu:?} vs {}", a.p_model);
        }
    }

    /// Closed form of the uniform class mean of the analytical P = min(1, P_min + c (Δω − x0)²₊) with
    /// c = z/(4π K F_act), x0 = K m2 v1 (eq 12, 17, 24): an independent check of the quadrature.
    fn exact_analytical_mean(p: &Params, g: u8, lo: f64, hi: f64) -> f64 {
        let gr = p.gear(g).unwrap();
        let k = p.k_factor(&gr, Rig::Bench);
        let pmin = analytical::p_min(p);
        let c = p.dog.z_teeth as f64 / (4.0 * std::f64::consts::PI * k * p.dog.f_act_n);
        let x0 = k * p.dog.m2_kg * p.dog.v1_m_s;
        let xopt = x0 + ((1.0 - pmin) / c).sqrt();
        let (u1, u2) = (lo.max(x0), hi.min(xopt));
        let mut int = pmin * (hi - lo);
        if u2 > u1 {
            int += c / 3.0 * ((u2 - x0).powi(3) - (u1 - x0).powi(3));
        }
        int += (1.0 - pmin) * (hi - lo.max(xopt)).max(0.0);
        int / (hi - lo)
    }

    #[test]
    fn analytical_class_means_match_the_closed_form() {
        let p = Params::thesis();
        let r = report(&p, &thesis_classes()).unwrap();
        for c in &r.analytical {
            let want = exact_analytical_mean(&p, c.gear, c.lo_rad_s, c.hi_rad_s);
            assert!((c.p_model - want).abs() < 2e-5, "{c:?} vs {want}");
        }
        // gear 3 [3.5, 4.5]: 0.9705 against 0.875 ± 0.0894 (outside by 0.0057)
        let m = exact_analytical_mean(&p, 3, 3.5, 4.5);
        assert!((m - 0.9705).abs() < 1e-4, "{m}");
        assert!((ci_half_width(313, 0.9) - 0.08939).abs() < 1e-4);
    }

    /// With a constant loss (b = 0) the slip phase decelerates Δω at the constant rate
    /// K F_act + i_ma a / J1 (eq 30, 31, 37: the loss acts on the gear wheel J1 only), so
    /// P = P_min + z Δω2² / (2 D) / (2π) in closed form.
    #[test]
    fn numerical_loss_decelerates_the_gear_wheel_only() {
        let mut p = Params::thesis();
        p.losses.b_nms_rad = 0.0;
        let o = Options {
            brake: false,
            ..Options::default()
        };
        for gn in [1u8, 3, 5] {
            let g = p.gear(gn).unwrap();
            let (j1, j2) = (p.j1(&g), p.j2(&g, Rig::Bench));
            let arm = p.face_friction_arm();
            let d = arm * p.dog.f_act_n * (1.0 / j1 + 1.0 / j2) + g.i_ma * p.losses.a_nm / j1;
            let x0 = p.k_factor(&g, Rig::Bench) * p.dog.m2_kg * p.dog.v1_m_s;
            for dw in [1.0, 2.5, 3.5, 4.5] {
                let want = (analytical::p_min(&p)
                    + p.dog.z_teeth as f64 * (dw - x0).powi(2)
                        / (2.0 * d)
                        / (2.0 * std::f64::consts::PI))
                    .min(1.0);
                let case = Case::at_t1(g, Rig::Bench, 0.0, dw, p.pneumatics.p_amb_pa);
                let got = numerical::engage(&p, &case, &o).p_engage;
                assert!(
                    (got - want).abs() < 5e-4,
                    "gear {gn} dw {dw}: {got} vs {want}"
                );
            }
        }
    }

    /// The other readings of the hypothesis table (docs/physics-validation.md), as the code computes them.
    #[test]
    fn alternative_readings() {
        let p = Params::thesis();
        let cls = thesis_classes();
        // P at the class midpoint: same outside sets, gear 3 gain jumps (P(4.0) = 1 vs 274/313)
        let mid = report_with(
            &p,
            &cls,
            &StatsOptions {
                mean: ClassMean::Midpoint,
                clip: Clip::HalfTrial,
            },
        )
        .unwrap();
        assert_eq!(outside(&mid.analytical).len(), 5);
        assert_eq!(outside(&mid.numerical), vec![(5, 4.0)]);
        let g = gains(&mid);
        assert!((g[1] - 151.6).abs() < 0.2, "{g:?}");
        // a fixed clip only moves gear 5 (its [5, 6] class, 127/128, where the analytical P = 1)
        let e6 = report_with(
            &p,
            &cls,
            &StatsOptions {
                mean: ClassMean::Uniform { points: 200 },
                clip: Clip::Eps(1e-6),
            },
        )
        .unwrap();
        let g = gains(&e6);
        assert!((g[2] - 10.6).abs() < 0.1, "{g:?}");
        assert!((g[1] - 46.43).abs() < 0.02, "{g:?}");
        // no midpoint-rule resolution gives 4: it stays 5 from 1 to 12 points per class
        for n in 1..=12 {
            let r = report_with(
                &p,
                &cls,
                &StatsOptions {
                    mean: ClassMean::Uniform { points: n },
                    clip: Clip::HalfTrial,
                },
            )
            .unwrap();
            assert_eq!(outside(&r.analytical).len(), 5, "{n} points");
        }
        // δ: the interval widens with the confidence level; 0.95 leaves 3 analytical classes outside
        let mut p95 = p.clone();
        p95.stats.delta_conf = 0.95;
        let r95 = report(&p95, &cls).unwrap();
        assert_eq!(outside(&r95.analytical).len(), 3);
        // δ in [0.912, 0.938] would give 4 (Table 6 says 0.9)
        let mut p92 = p.clone();
        p92.stats.delta_conf = 0.92;
        let r92 = report(&p92, &cls).unwrap();
        assert_eq!(outside(&r92.analytical).len(), 4);
        // bad options are named
        let e = report_with(
            &p,
            &cls,
            &StatsOptions {
                mean: ClassMean::Uniform { points: 0 },
                clip: Clip::HalfTrial,
            },
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("points per class"), "{e}");
        let e = StatsOptions {
            mean: ClassMean::Midpoint,
            clip: Clip::Eps(0.7),
        }
        .validate()
        .unwrap_err()
        .to_string();
        assert!(e.contains("clip epsilon"), "{e}");
    }

    #[test]
    fn bad_options_carry_the_value_and_the_range() {
        let opts = |mean, clip| StatsOptions { mean, clip };
        for (o, text) in [
            (
                opts(ClassMean::Uniform { points: 0 }, Clip::HalfTrial),
                "bad statistics option: points per class = 0 must be in 1..=100000",
            ),
            (
                opts(ClassMean::Uniform { points: 100_001 }, Clip::HalfTrial),
                "bad statistics option: points per class = 100001 must be in 1..=100000",
            ),
            (
                opts(ClassMean::Midpoint, Clip::Eps(0.5)),
                "bad statistics option: clip epsilon = 0.5 must be in (0, 0.5)",
            ),
            (
                opts(ClassMean::Midpoint, Clip::Eps(f64::NAN)),
                "bad statistics option: clip epsilon = NaN must be in (0, 0.5)",
            ),
        ] {
            assert_eq!(o.validate().unwrap_err().to_string(), text);
        }
        assert!(matches!(
            opts(ClassMean::Uniform { points: 0 }, Clip::HalfTrial).validate(),
            Err(EngagementStatsError::BadPoints { points: 0, range }) if range == POINTS_RANGE
        ));
        assert!(matches!(
            opts(ClassMean::Midpoint, Clip::Eps(-0.1)).validate(),
            Err(EngagementStatsError::BadClip { eps, range }) if eps == -0.1 && range == CLIP_RANGE
        ));
        // the ends of the ranges
        assert!(opts(ClassMean::Uniform { points: 1 }, Clip::HalfTrial)
            .validate()
            .is_ok());
        assert!(
            opts(ClassMean::Uniform { points: 100_000 }, Clip::Eps(0.49))
                .validate()
                .is_ok()
        );
    }

    #[test]
    fn loglik_convention_and_interval() {
        // an "always engages" model contradicted by one failure in 128 is penalised by ln(1/256)
        let l = binomial_loglik(1.0, 128, 127);
        assert!((l - (127.0 * (1.0f64 - 1.0 / 256.0).ln() + (1.0f64 / 256.0).ln())).abs() < 1e-12);
        assert!(binomial_loglik(0.5, 10, 5) > binomial_loglik(0.7, 10, 5));
        assert!((ci_half_width(250, 0.9) - 0.1).abs() < 1e-12);
    }

    #[test]
    fn bad_csv_rows_are_named() {
        let h = "gear,class_low_rad_s,class_high_rad_s,trials,successes\n";
        let e = parse_csv(&format!("{h}1,0,0.5,10,11\n"), "f.csv")
            .unwrap_err()
            .to_string();
        assert!(e.contains("f.csv:2") && e.contains("successes"), "{e}");
        let e = parse_csv(&format!("{h}1,0,x,10,1\n"), "f.csv")
            .unwrap_err()
            .to_string();
        assert!(e.contains("class_high_rad_s"), "{e}");
        let e = parse_csv("a,b\n", "f.csv").unwrap_err().to_string();
        assert!(e.contains("header"), "{e}");
        assert!(parse_csv(h, "f.csv").is_err());
    }
}
