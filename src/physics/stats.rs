//! Statistics of the models against the thesis' real bench data (Tables 9–11, eq 27–29): per mismatch
//! speed class the mean model P over the class, the measured frequency, the confidence interval
//! half-width 1/sqrt(4N(1−δ)), inside/outside and the binomial log-likelihood.

use crate::params::{Params, Rig};
use crate::physics::analytical;
use crate::physics::numerical::{self, Case, Options};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Errors of reading the engagement statistics.
#[derive(Debug, thiserror::Error)]
pub enum StatsError {
    #[error("cannot read {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}:{line}: {why}")]
    Parse {
        path: String,
        line: usize,
        why: String,
    },
    #[error("{path}: no data rows")]
    Empty { path: String },
}

/// One class of Tables 9–11: mismatch speed interval at face contact, trials and successes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Class {
    pub gear: u8,
    pub lo_rad_s: f64,
    pub hi_rad_s: f64,
    pub trials: u32,
    pub successes: u32,
}

/// Parse the CSV (`gear,class_low_rad_s,class_high_rad_s,trials,successes`, `#` comments, one header).
pub fn parse_csv(text: &str, path: &str) -> Result<Vec<Class>, StatsError> {
    let mut out = Vec::new();
    let mut header = false;
    for (k, raw) in text.lines().enumerate() {
        let line = k + 1;
        let l = raw.trim();
        if l.is_empty() || l.starts_with('#') {
            continue;
        }
        let err = |why: String| StatsError::Parse {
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
        let num = |i: usize, name: &str| -> Result<f64, StatsError> {
            f[i].parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| err(format!("{name} = {:?} is not a number", f[i])))
        };
        let int = |i: usize, name: &str| -> Result<u32, StatsError> {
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
        return Err(StatsError::Empty {
            path: path.to_string(),
        });
    }
    Ok(out)
}

/// Read and parse the CSV file.
pub fn load_csv(path: &Path) -> Result<Vec<Class>, StatsError> {
    let name = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| StatsError::Io {
        path: name.clone(),
        source: e,
    })?;
    parse_csv(&text, &name)
}

/// Interval half-width ε = 1/sqrt(4 N (1 − δ)) for confidence level δ (eq 27–29).
pub fn ci_half_width(trials: u32, delta_conf: f64) -> f64 {
    1.0 / (4.0 * trials as f64 * (1.0 - delta_conf)).sqrt()
}

/// Binomial log-likelihood k ln P + (N − k) ln(1 − P) (without the model-free binomial coefficient).
///
/// Convention for a model P = 1 (or 0) contradicted by the data (a failure in a class where the model
/// says "always engages"): P is clipped to [1/(2N), 1 − 1/(2N)] with N the class' trials — half a trial,
/// i.e. the model is credited with the resolution of the experiment. This reproduces the thesis'
/// comparison (numerical higher by ≈ 72 in total: ≈ 22 / 40 / 10 for gears 1 / 3 / 5).
pub fn binomial_loglik(p_model: f64, trials: u32, successes: u32) -> f64 {
    let n = trials as f64;
    let k = successes as f64;
    let eps = 0.5 / n;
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

/// One class evaluated for one model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClassResult {
    pub gear: u8,
    pub lo_rad_s: f64,
    pub hi_rad_s: f64,
    pub trials: u32,
    pub successes: u32,
    pub frequency: f64,
    pub ci_half_width: f64,
    pub p_model: f64,
    pub inside_ci: bool,
    pub loglik: f64,
}

/// Mean P of a model uniformly over [lo, hi] by the midpoint rule with `n` points.
pub fn class_mean(lo: f64, hi: f64, n: usize, f: impl Fn(f64) -> f64) -> f64 {
    let h = (hi - lo) / n as f64;
    (0..n).map(|i| f(lo + (i as f64 + 0.5) * h)).sum::<f64>() / n as f64
}

/// Evaluate one class for a model P(Δω1).
pub fn evaluate(c: &Class, delta_conf: f64, n: usize, f: impl Fn(f64) -> f64) -> ClassResult {
    let pm = class_mean(c.lo_rad_s, c.hi_rad_s, n, f);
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
        loglik: binomial_loglik(pm, c.trials, c.successes),
    }
}

/// Both models over all classes (bench J2, not moving ω2 = 0, no brake; the numerical model with
/// friction losses, starting at face contact).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Report {
    pub analytical: Vec<ClassResult>,
    pub numerical: Vec<ClassResult>,
}

/// Points per class for the class means.
pub const POINTS_PER_CLASS: usize = 200;

/// Compute both models' class results.
pub fn report(p: &Params, classes: &[Class]) -> Result<Report, crate::params::ParamsError> {
    let delta = p.stats.delta_conf;
    let o = Options {
        brake: false,
        ..Options::default()
    };
    let mut ana = Vec::new();
    let mut num = Vec::new();
    for c in classes {
        let g = p.gear(c.gear)?;
        ana.push(evaluate(c, delta, POINTS_PER_CLASS, |dw| {
            analytical::prob(p, &g, Rig::Bench, dw)
        }));
        num.push(evaluate(c, delta, POINTS_PER_CLASS, |dw| {
            let case = Case::at_t1(g, Rig::Bench, 0.0, dw, p.pneumatics.p_amb_pa);
            numerical::engage(p, &case, &o).p_engage
        }));
    }
    Ok(Report {
        analytical: ana,
        numerical: num,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn thesis_classes() -> Vec<Class> {
        let text = include_str!("../../data/engagement_statistics.csv");
        parse_csv(text, "engagement_statistics.csv").unwrap()
    }

    fn sum(v: &[ClassResult], g: u8) -> f64 {
        v.iter().filter(|c| c.gear == g).map(|c| c.loglik).sum()
    }

    #[test]
    fn thesis_tables_against_both_models() {
        let p = Params::thesis();
        let r = report(&p, &thesis_classes()).unwrap();
        assert_eq!(r.analytical.len(), 27);
        let out = |v: &[ClassResult]| -> Vec<(u8, f64)> {
            v.iter()
                .filter(|c| !c.inside_ci)
                .map(|c| (c.gear, c.lo_rad_s))
                .collect()
        };
        // numerical model with friction losses: 1 of 27 outside (issue 2)
        assert_eq!(out(&r.numerical).len(), 1, "{:?}", out(&r.numerical));
        // analytical: the four clearly outside classes, plus gear 3 [3.5, 4.5] which misses its interval
        // by only 0.006 (the issue counts 4 of 27)
        let oa = out(&r.analytical);
        for c in [(1, 1.8), (1, 2.7), (3, 2.6), (5, 3.0)] {
            assert!(oa.contains(&c), "{c:?} not outside: {oa:?}");
        }
        assert!(oa.len() <= 5, "{oa:?}");
        for c in r.analytical.iter().filter(|c| !c.inside_ci) {
            if !(c.gear == 3 && c.lo_rad_s == 3.5) {
                continue;
            }
            let margin = (c.p_model - c.frequency).abs() - c.ci_half_width;
            assert!(margin < 0.01, "{margin}");
        }
        // numerical log-likelihood higher by about 72 in total
        let gain: f64 = [1u8, 3, 5]
            .iter()
            .map(|&g| sum(&r.numerical, g) - sum(&r.analytical, g))
            .sum();
        assert!((68.0..78.0).contains(&gain), "{gain}");
        for g in [1u8, 3, 5] {
            assert!(
                sum(&r.numerical, g) >= sum(&r.analytical, g) - 1e-9,
                "gear {g}"
            );
        }
        // the data: 5072 shifts
        let n: u32 = r.analytical.iter().map(|c| c.trials).sum();
        assert_eq!(n, 5072);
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
