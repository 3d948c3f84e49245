//! The physics commands' contract end to end: `dogsync prob|map|stats --json` names and numbers, and bad
//! input rejected with an error naming it.
mod common;
use common::{dogsync, dogsync_json as json, words};
use serde_json::Value;

#[test]
fn prob_json_has_p() {
    let v = json(&words(
        "prob --model analytical --gear 5 --rig bench --dw 3.6 --json",
    ));
    let p = v["P"].as_f64().unwrap();
    assert!((p - 0.651).abs() < 5e-4, "{v}");
    // numerical, losses and brake off: agrees with the analytical value
    let v = json(&words("prob --model numerical --gear 5 --rig bench --dw 3.6 --no-losses --no-brake --start t1 --json"));
    assert!((v["P"].as_f64().unwrap() - p).abs() < 5e-3, "{v}");
    // with losses the gear wheel is slowed during the slip: lower P
    let v = json(&words("prob --model numerical --gear 5 --rig bench --dw 3.6 --p 104000 --w-is4-rpm 0 --start t1 --json"));
    assert!(v["P"].as_f64().unwrap() < p - 0.02, "{v}");
}

#[test]
fn map_json_and_files() {
    let dir = std::env::temp_dir().join(format!("dogsync-physics-cli-{}", std::process::id()));
    let d = dir.to_str().unwrap();
    let v = json(&[
        "map",
        "--gear",
        "1",
        "--rig",
        "vehicle",
        "--w-is4-rpm",
        "0",
        "--dw",
        "0:12:21",
        "--p",
        "104000:500000:5",
        "--out",
        d,
        "--json",
    ]);
    assert_eq!(v["points"].as_u64(), Some(21 * 5), "{v}");
    assert!(v["seconds"].as_f64().unwrap() > 0.0);
    for f in ["map.csv", "map.json", "map.svg"] {
        let m = std::fs::metadata(dir.join(f)).unwrap_or_else(|e| panic!("{f}: {e}"));
        assert!(m.len() > 100, "{f}");
    }
    let full: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("map.json")).unwrap()).unwrap();
    assert_eq!(full["P"].as_array().unwrap().len(), 5);
    assert_eq!(full["P"][0].as_array().unwrap().len(), 21);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn stats_json_contract_and_numbers() {
    let v = json(&words("stats --data data/engagement_statistics.csv --json"));
    assert_eq!(
        v["analytical"]["outside_ci"].as_u64(),
        Some(5),
        "{}",
        v["analytical"]
    );
    assert_eq!(v["numerical"]["outside_ci"].as_u64(), Some(1));
    let (la, ln) = (
        v["analytical"]["loglik"].as_f64().unwrap(),
        v["numerical"]["loglik"].as_f64().unwrap(),
    );
    assert!((ln - la - 73.01).abs() < 0.05, "{la} {ln}");
    let pg = v["per_gear"].as_array().unwrap();
    assert_eq!(pg.len(), 3);
    let gains: Vec<f64> = pg
        .iter()
        .map(|g| g["loglik_gain"].as_f64().unwrap())
        .collect();
    for (g, want) in gains.iter().zip([23.71, 46.43, 2.87]) {
        assert!((g - want).abs() < 0.02, "{gains:?}");
    }
    // midpoint reading selectable
    let m = json(&words(
        "stats --data data/engagement_statistics.csv --mean midpoint --json",
    ));
    let g3 = m["per_gear"][1]["loglik_gain"].as_f64().unwrap();
    assert!((g3 - 151.6).abs() < 0.2, "{g3}");
}

#[test]
fn bad_input_is_named() {
    let (code, _, err) = dogsync(words(
        "stats --data data/engagement_statistics.csv --clip 0.7",
    ));
    assert_ne!(code, 0);
    assert!(err.contains("clip epsilon"), "{err}");
    let (code, _, err) = dogsync(words("stats --data /nonexistent/x.csv"));
    assert_ne!(code, 0);
    assert!(err.contains("/nonexistent/x.csv"), "{err}");
    let (code, _, err) = dogsync(words(
        "prob --model analytical --gear 13 --rig bench --dw 1 --json",
    ));
    assert_ne!(code, 0);
    assert!(err.contains("13"), "{err}");
    let (code, _, err) = dogsync(words(
        "prob --model numerical --gear 5 --rig bench --dw -1 --json",
    ));
    assert_ne!(code, 0, "input shaft turning backwards must be refused");
    assert!(!err.is_empty());
}

#[test]
fn prob_refuses_speeds_outside_the_physical_range() {
    let (code, _, err) = dogsync(words(
        "prob --model analytical --gear 5 --rig bench --dw 1e300",
    ));
    assert_ne!(code, 0);
    assert!(
        err.contains("1e300") && err.contains("-1000..1000 rad/s"),
        "{err}"
    );
    let (code, _, err) = dogsync(words(
        "prob --model numerical --gear 5 --rig bench --dw 3 --w-is4-rpm 1e9",
    ));
    assert_ne!(code, 0);
    assert!(err.contains("0..10000 rpm"), "{err}");
    let (code, _, err) = dogsync(words(
        "prob --model numerical --gear 5 --rig bench --dw 3 --p 1e12",
    ));
    assert_ne!(code, 0);
    assert!(
        err.contains("--p 1000000000000") && err.contains("physical range"),
        "{err}"
    );
    // the edge itself is accepted
    let v = json(&words(
        "prob --model analytical --gear 5 --rig bench --dw 1000 --json",
    ));
    assert!(v["P"].as_f64().is_some(), "{v}");
}

#[test]
fn map_refuses_a_grid_over_the_limits_with_an_estimate() {
    let out = std::env::temp_dir().join(format!("dogsync-map-limit-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let (code, _, err) = dogsync([
        "map",
        "--gear",
        "1",
        "--rig",
        "vehicle",
        "--dw",
        "0:12:100000",
        "--p",
        "104000:500000:100000",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_ne!(code, 0);
    assert!(
        err.contains("10000000000 points") && err.contains("--allow-large") && err.contains("GB"),
        "{err}"
    );
    // refused from the probe, before the output directory is made
    assert!(!out.exists(), "nothing is written for a refused map");
    let (code, _, err) = dogsync([
        "map",
        "--gear",
        "1",
        "--rig",
        "vehicle",
        "--dw",
        "0:2000:3",
        "--p",
        "104000:500000:2",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_ne!(code, 0);
    assert!(err.contains("physical range"), "{err}");
    let _ = std::fs::remove_dir_all(&out);
}
