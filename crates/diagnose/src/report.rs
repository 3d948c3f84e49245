//! Reports: the `identify` JSON and the diagnosis SVG (measured, nominal and extended simulations over
//! the located stretches, plus the residuals).

use super::identify::Identified;
use super::judge::Diagnosis;
use super::{DiagnoseError, IdentifyError, Recording};
use dogsync_base::svg::{Figure, Panel};
use dogsync_physics::effects::HiddenEffects;
use dogsync_physics::params::{rad_s_to_rpm, Params};
use serde_json::{json, Value};
use std::path::Path;

/// The `identify --json` object: `a`, `b`, `c_csb`, `A_load`, `A_exh` (refined by the time-series fit),
/// their `uncertainty` (standard errors), the direct eq 49–56 estimates and the fit quality.
pub fn identify_json(id: &Identified, rec: &Recording, p: &Params) -> Value {
    let r = &id.refined;
    let m = &r.params;
    let se = |f: super::effects::Field| r.free.iter().position(|x| *x == f).map(|k| r.se[k]);
    use super::effects::Field;
    let pressure = rec.p.is_some();
    let est = |e: &super::identify::Est| json!({"value": e.value, "se": e.se, "samples": e.n});
    let d = &id.direct;
    let ctx = super::fit::Ctx::new(rec, &id.consts, id.noise).with_segments(&id.segments);
    let res = ctx.resid_all(m, &id.segments);
    let white = super::locate::whiteness(&res);
    json!({
        "a": m.a,
        "b": m.b,
        "c_csb": m.c_csb,
        "A_load": m.a_load,
        "A_exh": m.a_exh,
        "uncertainty": {
            "a": se(Field::A),
            "b": se(Field::B),
            "c_csb": se(Field::CCsb),
            "A_load": se(Field::ALoad),
            "A_exh": se(Field::AExh),
        },
        "units": {"a": "N m", "b": "N m s/rad", "c_csb": "N m/Pa", "A_load": "m^2", "A_exh": "m^2"},
        "A_source": if pressure { "identified from the chamber pressure and the speed" } else { "identified from the speed response to the brake pulses (no pressure sensor: 0xFFFF)" },
        "intervals": id.intervals,
        "undetermined": id.intervals.iter().filter(|i| !i.determined).map(|i| i.name).collect::<Vec<_>>(),
        "direct": {
            "a": est(&d.a),
            "b": est(&d.b),
            "c_csb": est(&d.c_csb),
            "A_load": d.a_load.as_ref().map(est),
            "A_exh": d.a_exh.as_ref().map(est),
            "c_csb_pressure": d.pressure_source,
        },
        "configured": {
            "a": p.losses.a_nm, "b": p.losses.b_nms_rad, "c_csb": p.losses.c_csb_nm_pa,
            "A_load": p.pneumatics.a_load_m2, "A_exh": p.pneumatics.a_exh_m2,
        },
        "noise": id.noise,
        "residual": white,
        "segments": id.segments.len(),
        "samples": id.segments.iter().map(|s| s.len()).sum::<usize>(),
        "pressure_sensor": pressure,
        "i_sp": id.consts.i_sp,
        "iterations": r.iterations,
    })
}

/// Draw the diagnosis: measured, nominal and extended model over the focus segments, and residuals.
pub fn diagnosis_svg(d: &Diagnosis, rec: &Recording, path: &Path) -> Result<(), DiagnoseError> {
    let Some(pd) = &d.plot else {
        return Ok(());
    };
    let ext_name = if d.effects.is_empty() {
        "nominal (no effect named)".to_string()
    } else {
        format!(
            "extended: {}",
            d.effects
                .iter()
                .map(|e| e.id.as_str())
                .collect::<Vec<_>>()
                .join(" + ")
        )
    };
    let mut fig = Figure::new(&format!(
        "dogsync diagnose: verdict {} ({})",
        d.verdict, ext_name
    ));
    for &k in &pd.focus {
        let Some(seg) = pd.segments.get(k) else {
            continue;
        };
        let (nom, ext) = (&pd.nominal[k], &pd.extended[k]);
        let t: Vec<f64> = rec.t[seg.i0..seg.i1].to_vec();
        let series = |v: &[f64], f: &dyn Fn(f64) -> f64| -> Vec<(f64, f64)> {
            t.iter().zip(v).map(|(a, b)| (*a, f(*b))).collect()
        };
        let rpm = |x: f64| rad_s_to_rpm(x);
        let tt = format!("segment {k}, {:.2}–{:.2} s", t[0], t[t.len() - 1]);
        fig = fig.panel(
            Panel::new(&format!("input shaft speed, {tt}"), "t [s]", "rpm")
                .points("measured", series(&rec.w_is[seg.i0..seg.i1], &rpm))
                .line("nominal", series(&nom.sim.w_is, &rpm))
                .line(&ext_name, series(&ext.sim.w_is, &rpm)),
        );
        if let Some(p) = &rec.p {
            let kpa = |x: f64| x / 1000.0;
            fig = fig.panel(
                Panel::new(&format!("chamber pressure, {tt}"), "t [s]", "kPa")
                    .points("measured", series(&p[seg.i0..seg.i1], &kpa))
                    .line("nominal", series(&nom.sim.p, &kpa))
                    .line(&ext_name, series(&ext.sim.p, &kpa)),
            );
        }
        let id = |x: f64| x;
        let mut rp = Panel::new(
            &format!("residuals in units of the sensor noise, {tt}"),
            "t [s]",
            "residual / noise",
        )
        .line("speed, nominal", series(&nom.w, &id))
        .line("speed, extended", series(&ext.w, &id));
        if !nom.p.is_empty() {
            rp = rp
                .line("pressure, nominal", series(&nom.p, &id))
                .line("pressure, extended", series(&ext.p, &id));
        }
        if !nom.os.is_empty() {
            rp = rp
                .line("output speed, nominal", series(&nom.os, &id))
                .line("output speed, extended", series(&ext.os, &id));
        }
        fig = fig.panel(rp);
    }
    fig.save(path).map_err(|e| DiagnoseError::Write {
        path: path.display().to_string(),
        source: e.into(),
    })
}

/// The named effects of a diagnosis in the parameter files' schema (`dogsync_physics::effects::HiddenEffects`), with
/// the values of the final model. A named `supply_pressure_offset` is not among them: [`params_toml`]
/// folds it into `pneumatics.p_sup_pa`, and the plant adds an `[effects]` offset to that.
pub fn plant_effects(d: &Diagnosis) -> HiddenEffects {
    let mut fx = HiddenEffects::default();
    for e in d
        .effects
        .iter()
        .filter(|e| e.id != "supply_pressure_offset")
    {
        super::effects::to_plant(&e.id, &d.model, &mut fx);
    }
    fx
}

/// A gearbox parameter file (the format of config/gearbox.toml plus an `[effects]` table) with the
/// fitted model of a diagnosis: a, b, c_csb, A_load, A_exh from the final model (refitted with the named
/// effects), a named `supply_pressure_offset` folded into `pneumatics.p_sup_pa`, every other quantity as
/// in `p`, and the other named effects in `[effects]` in the plant's schema ([`plant_effects`]), which
/// `dogsync sim --plant-params` builds its plant with. The header comment names the undetermined
/// parameters with their intervals, and each effect with its 95 % interval.
pub fn params_toml(d: &Diagnosis, p: &Params, origin: &str) -> Result<String, DiagnoseError> {
    let m = &d.model;
    let mut q = p.clone();
    q.losses.a_nm = m.a;
    q.losses.b_nms_rad = m.b;
    q.losses.c_csb_nm_pa = m.c_csb;
    q.pneumatics.a_load_m2 = m.a_load;
    q.pneumatics.a_exh_m2 = m.a_exh;
    let mut taken = Vec::new();
    let mut held = Vec::new();
    for e in &d.effects {
        let vals = e
            .params
            .iter()
            .map(|(k, v)| match e.interval.get(k) {
                Some([lo, hi]) => format!("{k} = {v:.6e}, 95 % interval {lo:.3e} … {hi:.3e}"),
                None => format!("{k} = {v:.6e}"),
            })
            .collect::<Vec<_>>()
            .join("; ");
        if e.id == "supply_pressure_offset" {
            q.pneumatics.p_sup_pa += m.sup_dp_pa;
            taken.push(format!("{} ({vals}) as pneumatics.p_sup_pa", e.id));
        } else {
            held.push(format!("{} ({vals})", e.id));
        }
    }
    let problems = q.problems();
    if !problems.is_empty() {
        return Err(IdentifyError::Unphysical { problems }.into());
    }
    let fx = plant_effects(d);
    fx.validate("effects")
        .map_err(IdentifyError::UnphysicalEffects)?;
    let write_err = |e: toml::ser::Error| DiagnoseError::Write {
        path: origin.into(),
        source: e.into(),
    };
    let body = toml::to_string(&q).map_err(write_err)?;
    #[derive(serde::Serialize)]
    struct EffectsTable<'a> {
        effects: &'a HiddenEffects,
    }
    let effects = if fx.any() {
        toml::to_string(&EffectsTable { effects: &fx }).map_err(write_err)?
    } else {
        "[effects]\n".to_string()
    };
    let mut head = format!(
        "# Gearbox parameters identified by dogsync diagnose from {origin} (verdict {}).\n\
         # a, b, c_csb, A_load, A_exh are the identified values; everything else is the parameter file the\n\
         # diagnosis started from. [effects] holds the named effects in the plant's schema: `dogsync sim\n\
         # --plant-params` builds its plant with them; `dogsync curves --params` cannot take them in yet.\n",
        d.verdict
    );
    for iv in d.nominal.values().filter(|iv| !iv.determined) {
        head += &format!(
            "# {} is not determined by the recording (95 % interval {:?} … {:?}).\n",
            iv.name, iv.lo, iv.hi
        );
    }
    for t in &taken {
        head += &format!("# Effect taken in: {t}.\n");
    }
    for t in &held {
        head += &format!("# Effect in [effects] (curve generation cannot take it in yet): {t}.\n");
    }
    let effects_head = if fx.any() {
        "\n# Effects named by the diagnosis (plant schema; values of the final model).\n"
    } else {
        "\n# [effects] is empty: the diagnosis named no effect besides a supply pressure offset (in\n# pneumatics.p_sup_pa), if any.\n"
    };
    Ok(head + "\n" + &body + effects_head + &effects)
}
