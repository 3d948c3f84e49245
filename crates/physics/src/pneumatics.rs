//! Brake chamber pneumatics: orifice flow through the 3/2 solenoid valve into an isothermal chamber
//! (eq 39–44).

use crate::params::Pneumatics;

/// Critical pressure ratio Π_crit = (2/(κ+1))^(κ/(κ−1)) (eq 42).
pub fn pi_crit(kappa: f64) -> f64 {
    (2.0 / (kappa + 1.0)).powf(kappa / (kappa - 1.0))
}

/// Flow function ψ(Π) with Π clamped to [Π_crit, 1] (eq 41–43).
pub fn psi(pn: &Pneumatics, pi: f64) -> f64 {
    let k = pn.kappa;
    let pi = pi.clamp(pi_crit(k), 1.0);
    let v = pi.powf(2.0 / k) - pi.powf((k + 1.0) / k);
    (2.0 * k / ((k - 1.0) * pn.r_gas_j_kgk * pn.t_sup_k) * v.max(0.0)).sqrt()
}

/// Load mass flow ṁ_load = A_load · p_sup · ψ(p / p_sup) (eq 40).
pub fn mdot_load(pn: &Pneumatics, p: f64) -> f64 {
    pn.a_load_m2 * pn.p_sup_pa * psi(pn, p / pn.p_sup_pa)
}

/// Exhaust mass flow ṁ_exh = −A_exh · p · ψ(p_amb / p) (eq 40).
pub fn mdot_exh(pn: &Pneumatics, p: f64) -> f64 {
    if p <= 0.0 {
        return 0.0;
    }
    -pn.a_exh_m2 * p * psi(pn, pn.p_amb_pa / p)
}

/// Chamber pressure rate ṗ = R T_sup / V_csb · (u ṁ_load + (1 − u) ṁ_exh) (eq 39, 44).
pub fn dpdt(pn: &Pneumatics, p: f64, u: f64) -> f64 {
    let m = u * mdot_load(pn, p) + (1.0 - u) * mdot_exh(pn, p);
    pn.r_gas_j_kgk * pn.t_sup_k / pn.v_csb_m3 * m
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::Params;

    #[test]
    fn critical_ratio_and_equilibria() {
        let p = Params::thesis();
        let pn = &p.pneumatics;
        assert!((pi_crit(1.4) - 0.5283).abs() < 1e-4);
        assert!(dpdt(pn, pn.p_sup_pa, 1.0).abs() < 1e-9, "no flow at supply");
        assert!(
            dpdt(pn, pn.p_amb_pa, 0.0).abs() < 1e-9,
            "no flow at ambient"
        );
        assert!(dpdt(pn, 3e5, 1.0) > 0.0 && dpdt(pn, 3e5, 0.0) < 0.0);
    }

    #[test]
    fn load_reaches_5_bar_in_about_50_ms() {
        let p = Params::thesis();
        let pn = &p.pneumatics;
        let (mut pr, mut t, dt) = (pn.p_amb_pa, 0.0, 1e-5);
        while pr < 5e5 {
            pr += dt * dpdt(pn, pr, 1.0);
            t += dt;
        }
        assert!((0.035..0.07).contains(&t), "t = {t}");
    }
}
