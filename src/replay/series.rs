//! Signal time series from a candump log, for `dogsync plot`: names resolved against the DBC as
//! `Message.Signal` or a bare `Signal` (unknown or ambiguous names are refused with close matches).

use super::ReplayError;
use dogsync_can::candump::Record;
use dogsync_can::codec::{Codec, SigRef};

/// Edit distance (Levenshtein, case-insensitive) for "did you mean" suggestions.
fn distance(a: &str, b: &str) -> usize {
    let a: Vec<char> = a.to_lowercase().chars().collect();
    let b: Vec<char> = b.to_lowercase().chars().collect();
    let mut prev: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.iter().enumerate() {
        let mut cur = vec![i + 1; b.len() + 1];
        for (j, cb) in b.iter().enumerate() {
            let sub = prev[j] + usize::from(ca != cb);
            cur[j + 1] = sub.min(prev[j + 1] + 1).min(cur[j] + 1);
        }
        prev = cur;
    }
    prev[b.len()]
}

/// Every `Message.Signal` of the codec.
fn all_names(codec: &Codec) -> Vec<String> {
    codec
        .messages()
        .iter()
        .flat_map(|m| {
            m.signals
                .iter()
                .map(move |s| format!("{}.{}", m.name, s.name))
        })
        .collect()
}

/// Up to five names closest to `want` (by the whole name and by the signal part).
pub(crate) fn close_matches(codec: &Codec, want: &str) -> Vec<String> {
    let want_l = want.to_lowercase();
    let mut scored: Vec<(usize, String)> = all_names(codec)
        .into_iter()
        .map(|full| {
            let sig = full.split_once('.').map_or(full.as_str(), |x| x.1);
            let mut d = distance(want, &full).min(distance(want, sig));
            let sig_l = sig.to_lowercase();
            if sig_l.contains(&want_l)
                || (want_l.len() >= 3 && full.to_lowercase().contains(&want_l))
            {
                d = d.min(1);
            }
            (d, full)
        })
        .collect();
    scored.sort();
    let limit = (want.len() / 3).max(2);
    scored
        .into_iter()
        .filter(|(d, _)| *d <= limit)
        .take(5)
        .map(|x| x.1)
        .collect()
}

/// Resolve `Message.Signal` or bare `Signal` names; returns (ref, full name) in the given order.
pub fn resolve(codec: &Codec, names: &[String]) -> Result<Vec<(SigRef, String)>, ReplayError> {
    let mut out = Vec::with_capacity(names.len());
    for name in names {
        let hits: Vec<(SigRef, String)> = match name.split_once('.') {
            Some((m, s)) => codec
                .signal_ref(m, s)
                .ok()
                .map(|r| (r, name.clone()))
                .into_iter()
                .collect(),
            None => codec
                .messages()
                .iter()
                .enumerate()
                .filter_map(|(mi, m)| {
                    m.signal_index(name).map(|si| {
                        (
                            SigRef {
                                msg: dogsync_can::codec::MsgId(mi as u16),
                                sig: si as u16,
                            },
                            format!("{}.{}", m.name, name),
                        )
                    })
                })
                .collect(),
        };
        match hits.len() {
            1 => out.extend(hits),
            0 => {
                return Err(ReplayError::UnknownSignal {
                    name: name.to_string(),
                    close: close_matches(codec, name),
                });
            }
            _ => {
                return Err(ReplayError::AmbiguousSignal {
                    name: name.to_string(),
                    candidates: hits.into_iter().map(|h| h.1).collect(),
                });
            }
        }
    }
    Ok(out)
}

/// Per wanted signal: its (t, value) points, and how many values were "not available".
pub(crate) type Collected = (Vec<Vec<(f64, f64)>>, Vec<u64>);

/// Collect (t − t_first, value) for each wanted signal; "not available" values are skipped and
/// counted per signal. Frames that do not decode (unknown, wrong length) are ignored; untimed
/// records are refused (a plot needs time).
pub fn collect<I>(
    codec: &Codec,
    wanted: &[(SigRef, String)],
    records: I,
) -> Result<Collected, ReplayError>
where
    I: Iterator<Item = Result<Record, ReplayError>>,
{
    let mut series = vec![Vec::new(); wanted.len()];
    let mut na = vec![0u64; wanted.len()];
    let mut t0: Option<f64> = None;
    for (k, rec) in records.enumerate() {
        let rec = rec?;
        if let Some(t) = rec.t {
            t0.get_or_insert(t.as_secs_f64());
        }
        let Ok(d) = codec.decode(&rec.frame) else {
            continue;
        };
        if !wanted.iter().any(|(r, _)| r.msg == d.id) {
            continue;
        }
        let t = rec
            .t
            .ok_or(ReplayError::Untimed { frame: k + 1 })?
            .as_secs_f64();
        let x = t - t0.unwrap_or(t);
        for (i, (r, _)) in wanted.iter().enumerate() {
            if r.msg == d.id {
                match d.value(r.sig as usize) {
                    Some(v) => series[i].push((x, v)),
                    None => na[i] += 1,
                }
            }
        }
    }
    Ok((series, na))
}

#[cfg(test)]
mod tests {
    use super::*;
    use dogsync_can::candump::{Form, IfName};
    use std::time::Duration;

    #[test]
    fn names_resolve_qualified_and_bare() {
        let c = Codec::contract();
        let r = resolve(
            &c,
            &[
                "GBX_SENSORS.InputShaftSpeed".into(),
                "CsbSolenoidDuty".into(),
            ],
        )
        .unwrap();
        assert_eq!(r[0].1, "GBX_SENSORS.InputShaftSpeed");
        assert_eq!(r[1].1, "GW_CSB_CMD.CsbSolenoidDuty");
        assert_eq!(
            r[0].0,
            c.signal_ref("GBX_SENSORS", "InputShaftSpeed").unwrap()
        );
    }

    #[test]
    fn unknown_names_list_close_matches_and_ambiguous_names_list_messages() {
        let c = Codec::contract();
        let e = resolve(&c, &["InputShaftSped".into()])
            .unwrap_err()
            .to_string();
        assert!(e.contains("GBX_SENSORS.InputShaftSpeed"), "{e}");
        let e = resolve(&c, &["csbsolenoidduty".into()])
            .unwrap_err()
            .to_string();
        assert!(e.contains("GW_CSB_CMD.CsbSolenoidDuty"), "{e}");
        let e = resolve(&c, &["GBX_SENSOR.InputShaftSpeed".into()])
            .unwrap_err()
            .to_string();
        assert!(e.contains("GBX_SENSORS.InputShaftSpeed"), "{e}");
        // Counter is in four contract messages.
        let e = resolve(&c, &["Counter".into()]).unwrap_err().to_string();
        assert!(
            e.contains("GW_CSB_CMD.Counter") && e.contains("GBX_SENSORS.Counter"),
            "{e}"
        );
        let e = resolve(&c, &["Zzzzqqq".into()]).unwrap_err().to_string();
        assert!(e.contains("no similar names"), "{e}");
    }

    #[test]
    fn refused_names_carry_the_name_and_the_candidates() {
        let c = Codec::contract();
        match resolve(&c, &["InputShaftSped".into()]) {
            Err(ReplayError::UnknownSignal { name, close }) => {
                assert_eq!(name, "InputShaftSped");
                assert!(
                    close.iter().any(|n| n == "GBX_SENSORS.InputShaftSpeed"),
                    "{close:?}"
                );
            }
            other => panic!("{other:?}"),
        }
        match resolve(&c, &["Counter".into()]) {
            Err(ReplayError::AmbiguousSignal { name, candidates }) => {
                assert_eq!(name, "Counter");
                assert!(candidates.len() >= 2, "{candidates:?}");
                assert!(
                    candidates.iter().all(|n| n.ends_with(".Counter")),
                    "{candidates:?}"
                );
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn series_have_times_from_the_first_frame_and_skip_na() {
        let mut c = Codec::contract();
        let f1 = c
            .encode(
                "GBX_SENSORS",
                &[("InputShaftSpeed", 1000.0), ("CsbChamberPressure", 150.0)],
            )
            .unwrap();
        let f2 = c
            .encode("GBX_SENSORS", &[("InputShaftSpeed", 900.0)])
            .unwrap();
        let g = c
            .encode("GW_CSB_CMD", &[("CsbSolenoidDuty", 40.0)])
            .unwrap();
        let mk = |us: u64, f| {
            Ok(Record {
                t: Some(Duration::from_micros(us)),
                iface: IfName::new("vcan1").unwrap(),
                frame: f,
                form: Form::Log,
            })
        };
        let recs = vec![mk(10_000_000, g), mk(10_010_000, f1), mk(10_020_000, f2)];
        let w = resolve(&c, &["InputShaftSpeed".into(), "CsbChamberPressure".into()]).unwrap();
        let (s, na) = collect(&c, &w, recs.into_iter()).unwrap();
        assert_eq!(s[0].len(), 2);
        // Time runs from the log's first frame (the GW_CSB_CMD), not the first plotted one.
        assert!(
            (s[0][0].0 - 0.01).abs() < 1e-9 && (s[0][1].0 - 0.02).abs() < 1e-9,
            "{s:?}"
        );
        assert_eq!((s[0][0].1, s[0][1].1), (1000.0, 900.0));
        assert_eq!(s[1].len(), 1);
        assert!((s[1][0].1 - 150.0).abs() < 1e-9);
        assert_eq!(na, vec![0, 1]);
    }
}
