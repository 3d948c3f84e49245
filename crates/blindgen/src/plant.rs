//! The generator's own gearbox input side and brake chamber, written from the thesis equations
//! (model.md: eq 30, 37–44 and 58) with a thermal energy balance in the chamber, integrated by the
//! implicit midpoint rule with Newton iterations on steps of 0.1 ms (chamber or contact active) or
//! 1 ms (quiet), every event (valve switch, sample instant) met exactly.

/// Physical constants that are not drawn (config/gearbox.toml, thesis Tables 6–8).
pub mod k {
    /// Adiabatic exponent κ.
    pub const KAPPA: f64 = 1.4;
    /// Ambient pressure [Pa, absolute].
    pub const P_AMB: f64 = 1.04e5;
    /// Supply pressure [Pa, absolute].
    pub const P_SUP: f64 = 9.0e5;
    /// Gas constant of air [J/(kg K)].
    pub const R_GAS: f64 = 287.14;
    /// Supply temperature (K).
    pub const T_SUP: f64 = 293.0;
    /// Brake chamber volume (m³).
    pub const V_CSB: f64 = 0.012;
    /// Sigmoid flatness σ of the smoothed sign (eq 58).
    pub const SIGMA: f64 = 1000.0;
    /// Clutch disc inertia (kg m²).
    pub const J_CL: f64 = 0.1;
    /// Countershaft inertia (kg m²).
    pub const J_CS: f64 = 0.1936;
    /// Input shaft inertia (kg m²).
    pub const J_IS: f64 = 0.0182;
    /// Drive shaft inertia (kg m²), one of two.
    pub const J_DS: f64 = 0.01;
    /// Main shaft inertia (kg m²).
    pub const J_MS: f64 = 0.01;
    /// Output shaft inertia (kg m²).
    pub const J_OS: f64 = 0.246;
    /// Propeller shaft inertia (kg m²).
    pub const J_PS: f64 = 0.23;
    /// Wheel inertia (kg m²), one of two.
    pub const J_WH: f64 = 6.0;
    /// Bench output inertia (kg m²).
    pub const J2_BENCH: f64 = 0.4;
    /// Vehicle mass (kg).
    pub const M_VEH: f64 = 9100.0;
    /// Wheel radius (m).
    pub const R_WH: f64 = 0.535;
    /// Final drive ratio.
    pub const I_FD: f64 = 3.74;
    /// Face friction coefficient.
    pub const MU_F: f64 = 0.1;
    /// Face friction radius (m).
    pub const R_F: f64 = 0.0473;
    /// Tooth face chamfer angle (rad).
    pub const ALPHA_F: f64 = 0.9599;
    /// Shift actuator force (N).
    pub const F_ACT: f64 = 2200.0;
    /// Dog free-fly time to face contact (s).
    pub const T_FLY: f64 = 0.100;
    /// Engine low idle (rpm).
    pub const IDLE_RPM: f64 = 600.0;
}

/// The five nominal parameters (config/gearbox.toml values in [`Nominal::CONFIG`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Nominal {
    /// Friction loss constant on the countershaft (N m).
    pub a_nm: f64,
    /// Friction loss linear coefficient [N m s/rad].
    pub b_nms: f64,
    /// Brake torque constant [N m/Pa].
    pub c_csb: f64,
    /// Equivalent load cross-section (m²).
    pub a_load_m2: f64,
    /// Equivalent exhaust cross-section (m²).
    pub a_exh_m2: f64,
}

impl Nominal {
    /// The values of config/gearbox.toml.
    pub const CONFIG: Nominal = Nominal {
        a_nm: 5.4668,
        b_nms: 0.0835,
        c_csb: 1.84e-4,
        a_load_m2: 4.6814e-4,
        a_exh_m2: 3.5053e-4,
    };
    /// The parameters as an array (a, b, c_csb, A_load, A_exh).
    pub fn to_array(&self) -> [f64; 5] {
        [
            self.a_nm,
            self.b_nms,
            self.c_csb,
            self.a_load_m2,
            self.a_exh_m2,
        ]
    }
    /// The parameters from an array in [`Nominal::to_array`]'s order.
    pub fn from_array(x: [f64; 5]) -> Nominal {
        Nominal {
            a_nm: x[0],
            b_nms: x[1],
            c_csb: x[2],
            a_load_m2: x[3],
            a_exh_m2: x[4],
        }
    }
}

/// A parameter that drifts slowly over the recording (outside the diagnosis library).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Drifting {
    /// The friction loss constant a.
    LossConstant,
    /// The brake torque constant c_csb.
    BrakeConstant,
}

/// Hidden physics switched on in a case (0 = absent).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Hidden {
    /// Valve dead time on switching to load (s).
    pub dead_load_s: f64,
    /// Valve dead time on switching to exhaust (s).
    pub dead_exhaust_s: f64,
    /// Brake spring preload: gauge pressure below which the brake gives no torque (Pa).
    pub preload_pa: f64,
    /// Quadratic drag on the countershaft [N m s²/rad²].
    pub quad_drag_nms2: f64,
    /// Pressure sensor first-order lag (s).
    pub p_lag_s: f64,
    /// Speed sensor first-order lag (s).
    pub w_lag_s: f64,
    /// Chamber leak cross-section, added to the exhaust orifice (m²).
    pub leak_m2: f64,
    /// Offset of the supply pressure from its nominal value (Pa).
    pub supply_dp_pa: f64,
    /// Wall heat-exchange time constant of the chamber gas temperature (s). Always > 0: the chamber is
    /// never isothermal; as a library effect it is drawn large enough to be seen, otherwise it is a
    /// nuisance far below what a recording reveals.
    pub wall_tau_s: f64,
    /// Load torque against the turning output shaft (N m).
    pub output_load_nm: f64,
    /// Relative change of the drifting parameter from the start to the end of the recording.
    pub drift: Option<(Drifting, f64)>,
    /// Countershaft torque ripple: amplitude (N m), per revolution, phase (rad).
    pub ripple: Option<(f64, f64, f64)>,
    /// Low-speed breakaway friction (Stribeck): extra torque (N m) at rest, speed scale (rad/s).
    pub stick: Option<(f64, f64)>,
}

/// Wall heat-exchange time constant of a chamber without the thermal effect (s).
pub const WALL_TAU_NUISANCE_S: f64 = 2.0e-5;

/// Everything the plant needs: true nominal values and hidden physics.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Physics {
    /// The true nominal parameters.
    pub nom: Nominal,
    /// The hidden physics.
    pub fx: Hidden,
    /// Length of the recording (s) (for the drift).
    pub length_s: f64,
}

/// How the input side is connected in a step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Input {
    /// Neutral: turning freely; the clutch may still transmit `cap_nm` (torque capacity) towards the
    /// engine speed `w_engine` (rad/s) (input shaft side).
    Free {
        /// Clutch torque capacity (N m).
        cap_nm: f64,
        /// Engine speed [rad/s, input shaft side].
        w_engine: f64,
    },
    /// In gear: the countershaft turns with the output shaft (kinematic).
    Tied,
}

/// How the output shaft moves in a step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Output {
    /// Held at its speed (bench drive, braked vehicle, or in gear with the vehicle).
    Held,
    /// Free on its inertia [kg m², output shaft] (coasting).
    Free {
        /// Output side inertia [kg m², output shaft].
        j_out: f64,
    },
}

/// The drivetrain's configuration during a step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Drive {
    /// Split stage ratio.
    pub i_sp: f64,
    /// Main stage ratio.
    pub i_ma: f64,
    /// Range stage ratio.
    pub i_ra: f64,
    /// How the input side is connected.
    pub input: Input,
    /// How the output shaft moves.
    pub output: Output,
    /// The dog rests on the gear wheel's tooth faces (face friction acts).
    pub faces: bool,
}

impl Drive {
    /// J_cs,red of the split in use (kg m²).
    pub fn j_red(&self) -> f64 {
        k::J_CS + (k::J_CL + k::J_IS) * self.i_sp * self.i_sp
    }
    /// Mismatch speed Δω = ω1 − ω2 (9) at the gear wheel from countershaft and output speeds.
    pub fn mismatch(&self, w_cs: f64, w_os: f64) -> f64 {
        w_cs / self.i_ma - self.i_ra * w_os
    }
}

/// Output-shaft inertia of a rig in a range (kg m²) (model.md "Reduced inertias", J2 · i_ra²).
pub fn output_inertia(vehicle: bool, i_ra: f64) -> f64 {
    if vehicle {
        k::J_MS * i_ra * i_ra
            + k::J_OS
            + k::J_PS
            + (2.0 * k::J_DS + 2.0 * k::J_WH + k::M_VEH * k::R_WH * k::R_WH) / (k::I_FD * k::I_FD)
    } else {
        k::J2_BENCH * i_ra * i_ra
    }
}

/// Plant state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct State {
    /// Countershaft speed (rad/s).
    pub w_cs: f64,
    /// Chamber pressure [Pa abs].
    pub p: f64,
    /// Chamber gas temperature (K).
    pub temp: f64,
    /// Output shaft speed (rad/s).
    pub w_os: f64,
    /// Countershaft angle (rad).
    pub th: f64,
    /// Sensor-side states behind their lags: pressure, input shaft speed, output shaft speed.
    pub lag_p: f64,
    /// Input shaft speed behind the sensor lag (rad/s).
    pub lag_wis: f64,
    /// Output shaft speed behind the sensor lag (rad/s).
    pub lag_wos: f64,
}

/// Smoothed sign (58): 2/(1+e^(−σx)) − 1, written as tanh(σx/2).
pub(crate) fn sgn(x: f64) -> f64 {
    (0.5 * k::SIGMA * x).tanh()
}

/// Orifice flow function ψ (40–43) for a pressure ratio `pr` = downstream/upstream ≤ 1 and the upstream
/// temperature, with a linear (laminar) law within 0.1 % of equal pressures so that the exhaust tail
/// approaches ambient smoothly.
pub(crate) fn psi(pr: f64, t_up: f64) -> f64 {
    const EPS: f64 = 1e-3;
    const KAP: f64 = k::KAPPA;
    // Π_crit = (2/(κ+1))^(κ/(κ−1)) and the flow function at 1 − EPS, computed once
    static CONSTS: std::sync::OnceLock<(f64, f64)> = std::sync::OnceLock::new();
    let g = |x: f64| {
        let l = x.ln();
        let v = (l * 2.0 / KAP).exp() - (l * (KAP + 1.0) / KAP).exp();
        (2.0 * KAP / ((KAP - 1.0) * k::R_GAS) * v.max(0.0)).sqrt()
    };
    let &(crit, g_eps) = CONSTS.get_or_init(|| {
        let crit = (2.0 / (KAP + 1.0)).powf(KAP / (KAP - 1.0));
        (crit, g(1.0 - EPS))
    });
    let inv = 1.0 / t_up.sqrt();
    if pr >= 1.0 {
        0.0
    } else if 1.0 - pr < EPS {
        g_eps * inv * (1.0 - pr) / EPS
    } else {
        g(pr.max(crit)) * inv
    }
}

/// Mass flow through an orifice of area `a` between the chamber (p, temp) and a reservoir (p_r, T_SUP):
/// positive into the chamber. Returns (flow, temperature of the gas that flows).
pub(crate) fn orifice(a: f64, p: f64, temp: f64, p_r: f64) -> (f64, f64) {
    if a <= 0.0 {
        return (0.0, k::T_SUP);
    }
    if p_r > p {
        (a * p_r * psi(p / p_r, k::T_SUP), k::T_SUP)
    } else {
        (-a * p * psi(p_r / p, temp), temp)
    }
}

impl Physics {
    fn drift_factor(&self, which: Drifting, t: f64) -> f64 {
        match self.fx.drift {
            Some((w, d)) if w == which => 1.0 + d * (t / self.length_s.max(1e-9) - 0.5),
            _ => 1.0,
        }
    }

    /// Time derivative of (ω_cs, p, T, ω_os, θ) at time t with valve position `v` (1 = load).
    /// Eq 30 (reduced to the countershaft), 37 (+ quadratic drag, Stribeck), 38 (+ preload),
    /// 39–43 (+ leak, supply offset), energy balance instead of 44.
    fn rhs(&self, t: f64, x: &[f64; 5], v: f64, d: &Drive) -> [f64; 5] {
        let fx = &self.fx;
        let (w, p, temp, w_os, th) = (x[0], x[1].max(1.0), x[2].max(50.0), x[3], x[4]);
        // chamber
        let p_sup = k::P_SUP + fx.supply_dp_pa;
        let (m_l, t_l) = orifice(v * self.nom.a_load_m2, p, temp, p_sup);
        let (m_e, t_e) = orifice(
            (1.0 - v) * self.nom.a_exh_m2 + fx.leak_m2,
            p,
            temp,
            k::P_AMB,
        );
        let mass = p * k::V_CSB / (k::R_GAS * temp);
        let (mut h_in, mut m_in, mut m_out) = (0.0, 0.0, 0.0);
        for (m, ts) in [(m_l, t_l), (m_e, t_e)] {
            if m >= 0.0 {
                h_in += m * ts;
                m_in += m;
            } else {
                m_out -= m;
            }
        }
        let tau = fx.wall_tau_s.max(1e-7);
        let dp = k::KAPPA * k::R_GAS / k::V_CSB * (h_in - temp * m_out)
            + p * (k::T_SUP - temp) / (temp * tau);
        let dtemp = (k::KAPPA * h_in - temp * m_in - (k::KAPPA - 1.0) * temp * m_out) / mass
            + (k::T_SUP - temp) / tau;
        // input side
        let mut dw = 0.0;
        let dmis = d.mismatch(w, w_os);
        let t_face = k::MU_F * k::R_F * k::F_ACT / k::ALPHA_F.sin();
        if let Input::Free { cap_nm, w_engine } = d.input {
            let a = self.nom.a_nm * self.drift_factor(Drifting::LossConstant, t);
            let c = self.nom.c_csb * self.drift_factor(Drifting::BrakeConstant, t);
            let mut coulomb = a + fx.quad_drag_nms2 * w * w;
            if let Some((ts, ws)) = fx.stick {
                coulomb += ts * (-(w / ws).powi(2)).exp();
            }
            let brake = c * (p - k::P_AMB - fx.preload_pa).max(0.0);
            let mut torque = -sgn(w) * (coulomb + brake) - self.nom.b_nms * w;
            if let Some((amp, per_rev, phase)) = fx.ripple {
                torque += amp * (per_rev * th + phase).sin();
            }
            if cap_nm > 0.0 {
                torque += cap_nm * ((w_engine - d.i_sp * w) / 1.0).tanh() * d.i_sp;
            }
            if d.faces {
                torque -= sgn(dmis) * t_face / d.i_ma;
            }
            dw = torque / d.j_red();
        }
        let mut dwo = 0.0;
        if let Output::Free { j_out } = d.output {
            let mut torque = -sgn(w_os) * fx.output_load_nm;
            if d.faces {
                torque += sgn(dmis) * t_face * d.i_ra;
            }
            dwo = torque / j_out;
        }
        [dw, dp, dtemp, dwo, w]
    }
}

/// The plant: state, valve, pending valve switches.
#[derive(Debug, Clone)]
pub struct Plant {
    /// Parameters and hidden physics.
    pub phys: Physics,
    /// Simulated time (s).
    pub t: f64,
    /// The state at `t`.
    pub x: State,
    /// Valve position in force (1 = load).
    pub valve: f64,
    /// Valve switches still to come: (time, position), time ordered.
    pending: Vec<(f64, f64)>,
    /// The last commanded position (to detect changes).
    last_cmd: f64,
    /// The drivetrain's configuration in force.
    pub drive: Drive,
    /// Newton failures that needed a smaller step (diagnostic).
    pub refinements: u64,
    /// Iteration matrix I − h/2 J kept between steps: (matrix, h, valve, age).
    jac: Option<([[f64; 5]; 5], f64, f64, u32)>,
    /// Step while the chamber is at rest and while it is active (s).
    pub h_quiet: f64,
    /// Step while the chamber is active or the dog is on its faces (s).
    pub h_active: f64,
}

/// Default steps: 1 ms with the chamber at rest, 0.1 ms while it is active or the dog is on its faces.
pub const H_QUIET_S: f64 = 1e-3;
/// Default step while the chamber is active or the dog is on its faces (s).
pub const H_ACTIVE_S: f64 = 1e-4;

// Row operations read one row of the matrix while they write another: indices, not iterators.
#[allow(clippy::needless_range_loop)]
fn solve5(mut a: [[f64; 5]; 5], mut b: [f64; 5]) -> Option<[f64; 5]> {
    for c in 0..5 {
        let piv = (c..5).max_by(|&i, &j| a[i][c].abs().partial_cmp(&a[j][c].abs()).unwrap())?;
        if a[piv][c].abs() < 1e-300 {
            return None;
        }
        a.swap(c, piv);
        b.swap(c, piv);
        for r in c + 1..5 {
            let f = a[r][c] / a[c][c];
            if f != 0.0 {
                for cc in c..5 {
                    a[r][cc] -= f * a[c][cc];
                }
                b[r] -= f * b[c];
            }
        }
    }
    let mut x = [0.0; 5];
    for c in (0..5).rev() {
        let mut s = b[c];
        for cc in c + 1..5 {
            s -= a[c][cc] * x[cc];
        }
        x[c] = s / a[c][c];
    }
    Some(x)
}

const SCALE: [f64; 5] = [1.0, 1.0e3, 1.0, 1.0, 1.0];

/// First-order lag over a step with its input going linearly from x0 to x1 (exact).
fn lag(y0: f64, x0: f64, x1: f64, h: f64, tau: f64) -> f64 {
    if tau <= 0.0 {
        return x1;
    }
    let e = (-h / tau).exp();
    let g = (x1 - x0) / h.max(1e-15);
    x1 - g * tau + (y0 - x0 + g * tau) * e
}

impl Plant {
    /// A plant at time 0 in state `x`, valve exhausting, default steps.
    pub fn new(phys: Physics, x: State, drive: Drive) -> Plant {
        Plant {
            phys,
            t: 0.0,
            x,
            valve: 0.0,
            pending: Vec::new(),
            last_cmd: 0.0,
            drive,
            refinements: 0,
            jac: None,
            h_quiet: H_QUIET_S,
            h_active: H_ACTIVE_S,
        }
    }

    /// The valve is commanded to `u` (0 exhaust, 1 load) at time `t` (≥ now); it follows after the dead
    /// time of its direction, never before a switch already scheduled.
    pub fn command(&mut self, t: f64, u: f64) {
        if (u - self.last_cmd).abs() < 1e-12 {
            return;
        }
        let dead = if u > self.last_cmd {
            self.phys.fx.dead_load_s
        } else {
            self.phys.fx.dead_exhaust_s
        };
        let mut te = t + dead;
        if let Some(&(tl, _)) = self.pending.last() {
            te = te.max(tl);
        }
        self.pending.push((te, u));
        self.last_cmd = u;
    }

    /// Put the whole state at once (episode start); the sensors see it without lag.
    pub fn reset(&mut self, t: f64, x: State, drive: Drive) {
        self.t = t;
        self.x = x;
        self.drive = drive;
        self.x.lag_p = x.p;
        self.x.lag_wis = x.w_cs * drive.i_sp;
        self.x.lag_wos = x.w_os;
        self.jac = None;
    }

    fn quiet(&self) -> bool {
        let x = &self.x;
        self.valve < 0.5
            && self.phys.fx.leak_m2 >= 0.0
            && (x.p - k::P_AMB).abs() < 30.0
            && (x.temp - k::T_SUP).abs() < 0.01
            && !self.drive.faces
    }

    /// Advance to time `t_end` (events met exactly); a remainder below 1 ps is taken as reached.
    pub fn advance(&mut self, t_end: f64) {
        while self.t < t_end - 1e-12 {
            while let Some(&(te, u)) = self.pending.first() {
                if te <= self.t + 1e-12 {
                    self.valve = u;
                    self.pending.remove(0);
                } else {
                    break;
                }
            }
            let hmax = if self.quiet() {
                self.h_quiet
            } else {
                self.h_active
            };
            let mut t1 = (self.t + hmax).min(t_end);
            if let Some(&(te, _)) = self.pending.first() {
                t1 = t1.min(te);
            }
            let h = t1 - self.t;
            self.step(h, 0);
        }
        self.t = self.t.max(t_end);
        while let Some(&(te, u)) = self.pending.first() {
            if te <= self.t + 1e-12 {
                self.valve = u;
                self.pending.remove(0);
            } else {
                break;
            }
        }
    }

    fn step(&mut self, h: f64, depth: u32) {
        let x0 = [self.x.w_cs, self.x.p, self.x.temp, self.x.w_os, self.x.th];
        let tm = self.t + 0.5 * h;
        let d = self.drive;
        let v = self.valve;
        let f0 = self.phys.rhs(tm, &x0, v, &d);
        let mut x1 = [0.0; 5];
        for i in 0..5 {
            x1[i] = x0[i] + h * f0[i];
        }
        let mid = |x1: &[f64; 5]| {
            let mut m = [0.0; 5];
            for i in 0..5 {
                m[i] = 0.5 * (x0[i] + x1[i]);
            }
            m
        };
        // iteration matrix I − h/2 J (finite-difference Jacobian at the predicted midpoint), reused while
        // the step, the valve and the drive stay and Newton converges fast
        let a = match self.jac {
            Some((a, hh, vv, age))
                if (hh - h).abs() < 1e-15 && vv == v && age < 20 && depth == 0 =>
            {
                self.jac = Some((a, hh, vv, age + 1));
                a
            }
            _ => {
                let xm = mid(&x1);
                let fm = self.phys.rhs(tm, &xm, v, &d);
                let mut jac = [[0.0; 5]; 5];
                for j in 0..5 {
                    let dj = 1e-7 * xm[j].abs().max(SCALE[j]);
                    let mut xp = xm;
                    xp[j] += dj;
                    let fp = self.phys.rhs(tm, &xp, v, &d);
                    for i in 0..5 {
                        jac[i][j] = (fp[i] - fm[i]) / dj;
                    }
                }
                let mut a = [[0.0; 5]; 5];
                for i in 0..5 {
                    for j in 0..5 {
                        a[i][j] = if i == j { 1.0 } else { 0.0 } - 0.5 * h * jac[i][j];
                    }
                }
                self.jac = Some((a, h, v, 0));
                a
            }
        };
        let mut ok = false;
        let mut iters = 0;
        for _ in 0..10 {
            iters += 1;
            let f = self.phys.rhs(tm, &mid(&x1), v, &d);
            let mut g = [0.0; 5];
            for i in 0..5 {
                g[i] = -(x1[i] - x0[i] - h * f[i]);
            }
            let Some(dx) = solve5(a, g) else { break };
            let mut nrm: f64 = 0.0;
            for i in 0..5 {
                x1[i] += dx[i];
                nrm = nrm.max(dx[i].abs() / SCALE[i]);
            }
            if !x1.iter().all(|v| v.is_finite()) {
                break;
            }
            if nrm < 1e-9 {
                ok = true;
                break;
            }
        }
        if iters > 4 || !ok {
            self.jac = None;
        }
        if !ok && depth < 8 {
            self.refinements += 1;
            self.step(0.5 * h, depth + 1);
            self.step(0.5 * h, depth + 1);
            return;
        }
        if !x1.iter().all(|v| v.is_finite()) {
            x1 = x0;
        }
        // kinematic input in gear
        if matches!(d.input, Input::Tied) {
            x1[0] = x1[3] * d.i_ra * d.i_ma;
        }
        let fx = &self.phys.fx;
        let s = &mut self.x;
        s.lag_p = lag(s.lag_p, x0[1], x1[1], h, fx.p_lag_s);
        s.lag_wis = lag(s.lag_wis, x0[0] * d.i_sp, x1[0] * d.i_sp, h, fx.w_lag_s);
        s.lag_wos = lag(s.lag_wos, x0[3], x1[3], h, fx.w_lag_s);
        s.w_cs = x1[0];
        s.p = x1[1];
        s.temp = x1[2];
        s.w_os = x1[3];
        s.th = x1[4];
        self.t += h;
    }

    /// What ideal sensors read now: input shaft speed, output shaft speed (rad/s), pressure (Pa).
    pub fn sensed(&self) -> (f64, f64, f64) {
        (self.x.lag_wis, self.x.lag_wos, self.x.lag_p)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn phys() -> Physics {
        Physics {
            nom: Nominal::CONFIG,
            fx: Hidden {
                wall_tau_s: WALL_TAU_NUISANCE_S,
                ..Default::default()
            },
            length_s: 10.0,
        }
    }
    fn neutral() -> Drive {
        Drive {
            i_sp: 0.95,
            i_ma: 2.842,
            i_ra: 4.65,
            input: Input::Free {
                cap_nm: 0.0,
                w_engine: 0.0,
            },
            output: Output::Held,
            faces: false,
        }
    }
    fn at(w: f64) -> State {
        State {
            w_cs: w,
            p: k::P_AMB,
            temp: k::T_SUP,
            w_os: 0.0,
            th: 0.0,
            lag_p: k::P_AMB,
            lag_wis: w * 0.95,
            lag_wos: 0.0,
        }
    }

    #[test]
    fn coast_down_follows_the_loss_law() {
        // with the chamber at ambient the countershaft decelerates by (a + b ω)/J_cs,red
        let mut pl = Plant::new(phys(), at(100.0), neutral());
        pl.advance(0.1);
        let j = neutral().j_red();
        let (a, b) = (5.4668, 0.0835);
        let expect = (100.0 + a / b) * (-b * 0.1 / j).exp() - a / b;
        assert!(
            (pl.x.w_cs - expect).abs() < 1e-3,
            "{} vs {expect}",
            pl.x.w_cs
        );
    }

    #[test]
    fn a_brake_pulse_loads_the_chamber_and_slows_the_shaft() {
        let mut free = Plant::new(phys(), at(150.0), neutral());
        let mut braked = free.clone();
        braked.command(0.0, 1.0);
        braked.command(0.1, 0.0);
        free.advance(0.1);
        braked.advance(0.1);
        // load from ambient reaches ≈ 5 bar in ≈ 50 ms (choked), model.md magnitudes
        assert!(braked.x.p > 5.0e5 && braked.x.p < 9.0e5, "{}", braked.x.p);
        assert!(
            braked.x.w_cs < free.x.w_cs - 10.0,
            "{} {}",
            braked.x.w_cs,
            free.x.w_cs
        );
        braked.advance(0.6);
        assert!(
            (braked.x.p - k::P_AMB).abs() < 2000.0,
            "exhausted: {}",
            braked.x.p
        );
        assert!((braked.x.temp - k::T_SUP).abs() < 1.0);
    }

    #[test]
    fn slow_wall_exchange_heats_the_gas_on_load() {
        let mut ph = phys();
        ph.fx.wall_tau_s = 0.05;
        let mut pl = Plant::new(ph, at(0.0), neutral());
        pl.command(0.0, 1.0);
        pl.advance(0.03);
        assert!(pl.x.temp > k::T_SUP + 20.0, "{}", pl.x.temp);
    }

    #[test]
    fn steps_converge() {
        // the default steps against ten times finer ones over a pulse with a slow wall exchange
        let mut ph = phys();
        ph.fx.wall_tau_s = 3e-4;
        let run = |hq: f64, ha: f64| {
            let mut pl = Plant::new(ph, at(150.0), neutral());
            pl.h_quiet = hq;
            pl.h_active = ha;
            pl.command(0.0105, 1.0);
            pl.command(0.0905, 0.0);
            let mut out = vec![];
            for i in 1..40 {
                pl.advance(i as f64 * 0.01);
                out.push((pl.x.w_cs, pl.x.p));
            }
            out
        };
        let (a, b) = (
            run(H_QUIET_S, H_ACTIVE_S),
            run(H_QUIET_S / 10.0, H_ACTIVE_S / 10.0),
        );
        for (x, y) in a.iter().zip(&b) {
            assert!(
                (x.0 - y.0).abs() < 2e-3 && (x.1 - y.1).abs() < 20.0,
                "{x:?} {y:?}"
            );
        }
    }

    #[test]
    fn dead_time_delays_the_pressure_rise() {
        let mut ph = phys();
        ph.fx.dead_load_s = 0.004;
        let mut pl = Plant::new(ph, at(0.0), neutral());
        pl.command(0.0, 1.0);
        pl.advance(0.0039);
        assert!((pl.x.p - k::P_AMB).abs() < 1.0);
        pl.advance(0.006);
        assert!(pl.x.p > k::P_AMB + 5000.0);
    }
}
