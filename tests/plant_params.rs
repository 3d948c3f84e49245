//! Feeding the fitted model back, end to end through the commands: `diagnose --write-params` writes the
//! named effects as the plant's `[effects]` table, `curves --params` regenerates the tables from such a
//! file, and `sim --plant-params` runs the closed loop on a plant with the file's parameters and effects
//! with the nominal synchronizer and with the one on the file's tables, side by side.

mod common;
use common::{committed_lut, dogsync, dogsync_ok as ok, thesis};
use dogsync::gearbox_file::{effect_ids, GearboxFile};
use dogsync::sim::{self, Scenario};
use dogsync_physics::params::{Params, Rig, DEFAULT_TOML};
use dogsync_plant::bench::{BenchConfig, HiddenEffects};
use dogsync_sync::curves::{self, CurveSettings};
use dogsync_sync::lut::Lut;
use serde_json::Value;
use std::path::{Path, PathBuf};

fn dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("dogsync-plant-params-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A number as the JSON reader gives it back: serde_json's reader is not correctly rounded (it may be
/// one unit in the last place off), so a value printed by a command is compared with the other side
/// printed and read the same way.
fn via_json(x: f64) -> Option<f64> {
    serde_json::from_str::<Value>(&serde_json::to_string(&x).unwrap())
        .unwrap()
        .as_f64()
}

/// A summary as the JSON reader gives it back (see [`via_json`]).
fn json_of(x: &impl serde::Serialize) -> Value {
    serde_json::from_str(&serde_json::to_string(x).unwrap()).unwrap()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// The embedded parameter file with an `[effects]` table appended.
fn with_effects(d: &Path, name: &str, effects: &str) -> PathBuf {
    let f = d.join(name);
    std::fs::write(&f, format!("{DEFAULT_TOML}\n{effects}")).unwrap();
    f
}

#[test]
fn written_parameter_file_carries_the_named_effects_and_curves_read_it() {
    let d = dir("pair");
    let scenario =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("config/bench/pair_dead_time_leak.toml");
    let log = d.join("pair.log");
    let file = d.join("pair.toml");
    ok(&["bench-session", "--config", s(&scenario), "--out", s(&log)]);
    let (out, _) = ok(&[
        "diagnose",
        s(&log),
        "--json",
        "--no-svg",
        "--write-params",
        s(&file),
    ]);
    let v: Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["verdict"], "effect", "{out}");
    let named = v["effects"].as_array().unwrap();
    assert!(!named.is_empty());

    // the file reads back; its [effects] are exactly the named effects: ids, parameter names, values
    let f = GearboxFile::load(&file).unwrap();
    let mut ids: Vec<&str> = named.iter().map(|e| e["id"].as_str().unwrap()).collect();
    ids.retain(|id| *id != "supply_pressure_offset");
    let mut got = effect_ids(&f.effects);
    ids.sort_unstable();
    got.sort_unstable();
    assert_eq!(got, ids);
    let table = toml::Value::try_from(&f.effects).unwrap();
    for e in named {
        let id = e["id"].as_str().unwrap();
        let params = e["params"].as_object().unwrap();
        let t = table[id].as_table().unwrap();
        assert_eq!(t.len(), params.len(), "{id}: {t:?} vs {params:?}");
        for (k, x) in params {
            assert_eq!(t[k].as_float().and_then(via_json), x.as_f64(), "{id}.{k}");
        }
        // and the nominal parameters are those of the final model, refitted with the effects
        let n = &e["nominal_refit"];
        assert_eq!(via_json(f.params.losses.a_nm), n["a"].as_f64());
        assert_eq!(via_json(f.params.losses.b_nms_rad), n["b"].as_f64());
        assert_eq!(via_json(f.params.losses.c_csb_nm_pa), n["c_csb"].as_f64());
        assert_eq!(
            via_json(f.params.pneumatics.a_load_m2),
            n["A_load"].as_f64()
        );
        assert_eq!(via_json(f.params.pneumatics.a_exh_m2), n["A_exh"].as_f64());
    }
    // the scenario hid these very effects, and the file's values are near the hidden ones
    let hidden = BenchConfig::load(&scenario).unwrap().effects;
    assert_eq!(effect_ids(&hidden), effect_ids(&f.effects));
    let near = |est: f64, truth: f64| (est - truth).abs() <= 0.25 * truth;
    let (dt, dh) = (
        f.effects.valve_dead_time.as_ref().unwrap(),
        hidden.valve_dead_time.as_ref().unwrap(),
    );
    assert!(
        near(dt.load_s, dh.load_s) && near(dt.exhaust_s, dh.exhaust_s),
        "{dt:?} vs {dh:?}"
    );
    let (l, lh) = (
        f.effects.chamber_leak.as_ref().unwrap(),
        hidden.chamber_leak.as_ref().unwrap(),
    );
    assert!(near(l.area_m2, lh.area_m2), "{l:?} vs {lh:?}");
    // the header comments stay: undetermined parameters with intervals, each effect named
    let text = std::fs::read_to_string(&file).unwrap();
    for (name, iv) in v["nominal"].as_object().unwrap() {
        let said = text.contains(&format!("# {name} is not determined by the recording"));
        assert_eq!(said, iv["determined"] == false, "{name}");
    }
    for id in &ids {
        assert!(
            text.contains(&format!(
                "# Effect in [effects] (curve generation cannot take it in yet): {id} ("
            )),
            "{id}: {text}"
        );
    }

    // curves --params takes the file, writes the table of its parameters and names what it leaves out
    let lut_dir = d.join("lut");
    let (_, err) = ok(&[
        "curves",
        "--params",
        s(&file),
        "--coarse",
        "--out",
        s(&lut_dir),
        "--plots",
        s(&d.join("plots")),
    ]);
    let line = err
        .lines()
        .find(|l| l.contains("cannot take in"))
        .unwrap_or_else(|| panic!("no line naming the effects left out: {err}"));
    for id in &ids {
        assert!(line.contains(id) && line.contains(s(&file)), "{line}");
    }
    let cp = f.curve_params();
    assert_eq!(
        cp, f.params,
        "no supply offset in [effects]: the parameters as written"
    );
    let table = lut_dir.join(format!("gearbox-{}.json", cp.hash_hex()));
    let lut = Lut::load(&table, &cp).unwrap();
    assert_eq!(lut.curves.len(), 2 * cp.gears.len());
    assert_ne!(
        cp.hash_hex(),
        Params::thesis().hash_hex(),
        "identified values differ from the configured"
    );
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn null_recording_writes_an_empty_effects_table() {
    let d = dir("null");
    let file = d.join("null.toml");
    let (out, _) = ok(&[
        "diagnose",
        "tests/data/bench-null-10s.log",
        "--json",
        "--no-svg",
        "--write-params",
        s(&file),
    ]);
    let v: Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["verdict"], "none", "the null fixture");
    let f = GearboxFile::load(&file).unwrap();
    assert_eq!(f.effects, HiddenEffects::default());
    let text = std::fs::read_to_string(&file).unwrap();
    assert!(text.contains("\n[effects]\n"), "{text}");
    assert_eq!(
        via_json(f.params.losses.a_nm),
        v["nominal"]["a"]["value"].as_f64()
    );
    // curves --params on it: nothing to leave out, so no such line
    let (_, err) = ok(&[
        "curves",
        "--params",
        s(&file),
        "--coarse",
        "--out",
        s(&d.join("lut")),
        "--plots",
        s(&d.join("plots")),
    ]);
    assert!(!err.contains("cannot take in"), "{err}");
    assert!(d
        .join("lut")
        .join(format!("gearbox-{}.json", f.params.hash_hex()))
        .exists());
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn parameter_files_with_unknown_keys_are_refused_naming_key_and_file() {
    let d = dir("bad");
    let cases = [
        (
            "switch.toml",
            "[effects.valve_deadtime]\nload_s = 0.01\n",
            "valve_deadtime",
        ),
        (
            "param.toml",
            "[effects.chamber_leak]\narea_mm2 = 3.0\n",
            "area_mm2",
        ),
        ("top.toml", "[extras]\nx = 1\n", "extras"),
        (
            "neg.toml",
            "[effects.spring_preload]\ndp_pa = -5.0\n",
            "effects.spring_preload.dp_pa",
        ),
    ];
    for (name, table, key) in cases {
        let f = with_effects(&d, name, table);
        for args in [
            vec![
                "curves",
                "--params",
                s(&f),
                "--coarse",
                "--out",
                s(&d),
                "--plots",
                s(&d),
            ],
            vec!["sim", "--plant-params", s(&f), "--shifts", "1", "--coarse"],
        ] {
            let (code, _, err) = dogsync(&args);
            assert_ne!(code, 0, "{args:?} accepted");
            assert!(err.contains(key) && err.contains(name), "{args:?}: {err}");
            assert!(!err.contains("panicked"), "{err}");
        }
    }
    let _ = std::fs::remove_dir_all(&d);
}

/// The summary of `shifts` on the plant (`plant`, `effects`) with the thesis synchronizer on (`p`, `lut`).
fn summary(
    plant: &Params,
    effects: &HiddenEffects,
    p: &Params,
    lut: &Lut,
    sc: Scenario,
    n: usize,
    seed: u64,
) -> sim::Summary {
    let mut ctl = thesis(p, lut, Rig::Vehicle);
    let shifts = sim::scenario(plant, sc, n, seed);
    let rs = sim::run_all_on(plant, effects, ctl.as_mut(), Rig::Vehicle, &shifts).unwrap();
    let name = format!("{sc:?}").to_lowercase();
    sim::summarize(&rs, "thesis", &name, Rig::Vehicle, seed)
}

fn sim_json(file: &Path, n: usize, seed: u64) -> Value {
    let (out, _) = ok(&[
        "sim",
        "--plant-params",
        s(file),
        "--shifts",
        &n.to_string(),
        "--seed",
        &seed.to_string(),
        "--coarse",
        "--json",
    ]);
    serde_json::from_str(&out).unwrap()
}

/// A plant whose supply is 1.5 bar below the configured one: the synchronizer on the file's tables (the
/// offset taken in as p_sup) does what the synchronizer does on the plant it was designed for; the
/// nominal synchronizer does not. And the printed numbers are the library's.
#[test]
fn with_a_supply_offset_the_fitted_synchronizer_behaves_as_designed_and_the_nominal_does_not() {
    let d = dir("supply");
    let dp = -150000.0;
    let file = with_effects(
        &d,
        "supply.toml",
        &format!("[effects.supply_pressure_offset]\ndp_pa = {dp:.1}\n"),
    );
    let (n, seed) = (40, 3);
    let v = sim_json(&file, n, seed);
    let rows = v["scenarios"].as_array().unwrap();
    assert_eq!(
        rows.iter()
            .map(|r| r["scenario"].as_str().unwrap())
            .collect::<Vec<_>>(),
        ["launch", "upshift"],
        "the default families"
    );
    assert_eq!(v["effects"], serde_json::json!(["supply_pressure_offset"]));
    assert_eq!(v["not_taken_in_by_tables"], serde_json::json!([]));

    // the library, called directly: plant = thesis parameters + offset; nominal = thesis and its
    // committed table; fitted = p_sup lowered by the offset, its table generated coarse
    let p = Params::thesis();
    let fx = GearboxFile::load(&file).unwrap().effects;
    let mut fp = p.clone();
    fp.pneumatics.p_sup_pa += dp;
    let lut = committed_lut(&p);
    let flut = curves::generate(
        &fp,
        &[Rig::Bench, Rig::Vehicle],
        &CurveSettings::coarse(&fp),
        &|_, _| {},
    )
    .unwrap();
    assert_eq!(v["fitted"]["params_hash"], fp.hash_hex());
    for (r, sc) in rows.iter().zip([Scenario::Launch, Scenario::Upshift]) {
        let nominal = summary(&p, &fx, &p, &lut, sc, n, seed);
        let fitted = summary(&p, &fx, &fp, &flut, sc, n, seed);
        assert_eq!(r["nominal"], json_of(&nominal), "{sc:?} nominal");
        assert_eq!(r["fitted"], json_of(&fitted), "{sc:?} fitted");
        // as designed: the fitted synchronizer on a plant of exactly its parameters, no effect
        let design = summary(&fp, &HiddenEffects::default(), &fp, &flut, sc, n, seed);
        let dist = |x: &sim::Summary| {
            (x.mean_abs_dw_contact_rad_s - design.mean_abs_dw_contact_rad_s).abs()
                / design.mean_abs_dw_contact_rad_s
                + (x.mean_sync_time_s - design.mean_sync_time_s).abs() / design.mean_sync_time_s
        };
        eprintln!(
            "{sc:?}: design |dw| {:.3} t {:.3}; nominal {:.3} {:.3}; fitted {:.3} {:.3}",
            design.mean_abs_dw_contact_rad_s,
            design.mean_sync_time_s,
            nominal.mean_abs_dw_contact_rad_s,
            nominal.mean_sync_time_s,
            fitted.mean_abs_dw_contact_rad_s,
            fitted.mean_sync_time_s
        );
        assert!(
            dist(&fitted) < 0.5 * dist(&nominal),
            "{sc:?}: fitted {:.3} from the design, nominal {:.3}",
            dist(&fitted),
            dist(&nominal)
        );
    }
    let _ = std::fs::remove_dir_all(&d);
}

/// A 30 ms valve dead time: the tables cannot take it in, so both synchronizers are the same and give
/// the same numbers; the plant has it (the late valve costs tooth-on-tooth in launches); the text table
/// prints the numbers of the JSON.
#[test]
fn with_a_large_valve_dead_time_the_plant_acts_and_the_text_table_prints_the_json_numbers() {
    let d = dir("dead");
    let file = with_effects(
        &d,
        "dead.toml",
        "[effects.valve_dead_time]\nload_s = 0.03\nexhaust_s = 0.03\n",
    );
    let (n, seed) = (40, 5);
    let v = sim_json(&file, n, seed);
    assert_eq!(
        v["not_taken_in_by_tables"],
        serde_json::json!(["valve_dead_time"])
    );
    assert_eq!(v["nominal"]["params_hash"], v["fitted"]["params_hash"]);
    let p = Params::thesis();
    let lut = committed_lut(&p);
    let fx = GearboxFile::load(&file).unwrap().effects;
    let launch = &v["scenarios"][0];
    assert_eq!(launch["scenario"], "launch");
    assert_eq!(launch["nominal"], launch["fitted"]);
    let direct = summary(&p, &fx, &p, &lut, Scenario::Launch, n, seed);
    assert_eq!(launch["nominal"], json_of(&direct));
    let without = summary(
        &p,
        &HiddenEffects::default(),
        &p,
        &lut,
        Scenario::Launch,
        n,
        seed,
    );
    assert!(
        direct.tooth_on_tooth > without.tooth_on_tooth,
        "dead time: {} tooth-on-tooth, without: {}",
        direct.tooth_on_tooth,
        without.tooth_on_tooth
    );

    let (text, _) = ok(&[
        "sim",
        "--plant-params",
        s(&file),
        "--shifts",
        &n.to_string(),
        "--seed",
        &seed.to_string(),
        "--coarse",
    ]);
    for r in v["scenarios"].as_array().unwrap() {
        let name = r["scenario"].as_str().unwrap();
        let line = text
            .lines()
            .find(|l| l.split_whitespace().next() == Some(name))
            .unwrap_or_else(|| panic!("no row {name}: {text}"));
        let cells: Vec<&str> = line.split_whitespace().collect();
        let f3 = |x: &Value| format!("{:.3}", x.as_f64().unwrap());
        let want = vec![
            name.to_string(),
            n.to_string(),
            r["nominal"]["tooth_on_tooth"].to_string(),
            r["fitted"]["tooth_on_tooth"].to_string(),
            f3(&r["nominal"]["mean_abs_dw_contact_rad_s"]),
            f3(&r["fitted"]["mean_abs_dw_contact_rad_s"]),
            f3(&r["nominal"]["mean_sync_time_s"]),
            f3(&r["fitted"]["mean_sync_time_s"]),
        ];
        assert_eq!(cells, want, "{text}");
    }
    assert!(text.contains("valve_dead_time"), "{text}");
    let _ = std::fs::remove_dir_all(&d);
}
