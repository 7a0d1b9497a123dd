//! The physics of the elevating part (`docs/model.md`, sections 2-3): bore
//! force, projectile and recoil motion, inertia J(t), the moment Mo(t), the
//! rotation equation, and the phase logic with its event functions.
//!
//! This module knows nothing of the integrator: it offers a right-hand side
//! per phase, event functions that are positive inside a phase, and the
//! transitions. The case driver (`solve`) combines the two.

use nalgebra::SVector;

use crate::gun::{BoreMoment, Gun, ProjectileInertia, Recoil};

pub mod ensemble;
pub mod exp;
pub mod group;

/// State `[γ, γ̇, s, v, X, V]`.
pub type State = SVector<f64, 6>;

pub const GAMMA: usize = 0;
pub const GAMMA_DOT: usize = 1;
pub const S: usize = 2;
pub const V_P: usize = 3;
pub const X: usize = 4;
pub const V: usize = 5;

/// The static deflection γ_s at which the gear holds the unbalanced moment
/// ΔM at rest, on the flank ΔM presses (`docs/model.md`, section 12):
/// δ_up + ΔM/k for ΔM > 0, −δ_down + ΔM/k for ΔM < 0, 0 for ΔM = 0.
pub fn static_deflection(g: &Gun) -> f64 {
    if g.delta_M > 0.0 {
        g.clearance_up + g.delta_M / g.k
    } else if g.delta_M < 0.0 {
        -g.clearance_down + g.delta_M / g.k
    } else {
        0.0
    }
}

/// Whether the projectile is still in the bore.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Bore {
    In,
    Out,
}

/// Motion of the recoiling part.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Motion {
    /// At rest (V = 0) and held by friction: before first motion, or stopped
    /// away from battery.
    Held,
    /// Moving rearward, V > 0.
    Recoil,
    /// Returning, V < 0.
    CounterRecoil,
    /// Returned to battery: X = V = 0 from then on (inelastic return).
    Battery,
    /// Recoil model `locked`.
    Locked,
}

/// The elevating gear's state (`docs/model.md`, section 8).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Gear {
    /// No clearance: the linear spring k·γ, no gear events.
    Linear,
    /// Teeth engaged on the muzzle-up flank, γ ≥ δ_up: k·(γ − δ_up).
    Up,
    /// In the free play, −δ_down ≤ γ ≤ δ_up: no gear moment.
    Free,
    /// Teeth engaged on the muzzle-down flank, γ ≤ −δ_down: k·(γ + δ_down).
    Down,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Phase {
    pub bore: Bore,
    pub motion: Motion,
    pub gear: Gear,
}

/// Events that end a phase. Each has a function that is positive inside the
/// phase it ends.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Event {
    /// Recoil: V falls to 0 (end of recoil, recoil length reached).
    RecoilStops,
    /// Counter-recoil: X returns to 0.
    ReachesBattery,
    /// Counter-recoil: V rises to 0 before battery.
    CounterRecoilStops,
    /// Held: the bore force overcomes the resistance at rest.
    StartsRecoil,
    /// Held away from battery: the recuperator overcomes the bore force.
    StartsCounterRecoil,
    /// Free play: γ reaches δ_up, the muzzle-up flank engages.
    EngagesUp,
    /// Free play: γ reaches −δ_down, the muzzle-down flank engages.
    EngagesDown,
    /// Engaged up: γ falls back to δ_up, into the free play.
    LeavesUp,
    /// Engaged down: γ rises back to −δ_down, into the free play.
    LeavesDown,
}

impl Event {
    /// Whether the event is a gear engagement (free play → a flank).
    pub fn engages(self) -> bool {
        matches!(self, Event::EngagesUp | Event::EngagesDown)
    }
}

const RECOIL_EVENTS: &[Event] = &[Event::RecoilStops];
const COUNTER_EVENTS: &[Event] = &[Event::ReachesBattery, Event::CounterRecoilStops];
const HELD_EVENTS: &[Event] = &[Event::StartsRecoil, Event::StartsCounterRecoil];

/// The model of one case: the gun plus every constant derived from it.
#[derive(Debug, Clone)]
pub struct Model {
    pub gun: Gun,
    /// The rotation equation's own constants (κ, σ, c, …).
    rot: Rotation,
    /// Bore force at exit, N.
    f_exit: f64,
    /// Constants of the right-hand side, computed once per case.
    /// 1 / (m(1 + ω/2m)): inverse effective projectile mass, 1/kg.
    inv_m_eff: f64,
    inv_big_m: f64,
    m_g_cos: f64,
    big_m_g_cos: f64,
    big_m_g_sin: f64,
    /// The gear's clearances δ_up, δ_down (both 0: linear gear).
    delta_up: f64,
    delta_down: f64,
    /// The static deflection γ_s at which the gear holds ΔM at rest
    /// (`docs/model.md`, section 12): the gear's moment is M_g(γ + γ_s).
    gamma_s: f64,
    /// ΔM as the right-hand side's moment carries it: 0 with the linear
    /// gear, where M_g(γ + γ_s) = k·γ + ΔM cancels Mo's ΔM exactly.
    rhs_delta_m: f64,
}

/// The constants of the rotation equation that the options and a case's
/// own fields give (what differs between the cases of a group).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Rotation {
    pub kappa_in: f64,
    pub kappa_out: f64,
    pub sigma: f64,
    pub c: f64,
    pub j_out_term: f64,
    pub m_over_rho: f64,
    pub d_plus_e: f64,
}

impl Rotation {
    pub(crate) fn of(g: &Gun) -> Rotation {
        let kappa_in = match g.bore_moment {
            BoreMoment::Paper => 1.0 / (1.0 + g.omega / (2.0 * g.m)),
            BoreMoment::GasMomentum => 1.0,
        };
        let kappa_out = match g.bore_moment {
            BoreMoment::Paper => 0.0,
            BoreMoment::GasMomentum => 1.0,
        };
        let sigma = match g.projectile_inertia {
            ProjectileInertia::Paper => -1.0,
            ProjectileInertia::RigidBody => 1.0,
            ProjectileInertia::None => 0.0,
        };
        let de = g.d + g.e;
        Rotation {
            kappa_in,
            kappa_out,
            sigma,
            c: g.c(),
            j_out_term: sigma * g.m * (g.x_p0 * g.x_p0 + de * de),
            m_over_rho: g.m / g.rho,
            d_plus_e: de,
        }
    }
}

impl Model {
    pub fn new(gun: &Gun) -> Model {
        let g = gun.clone();
        Model {
            rot: Rotation::of(&g),
            f_exit: g.bore_force(g.t_g),
            inv_m_eff: 1.0 / (g.m * (1.0 + g.omega / (2.0 * g.m))),
            inv_big_m: 1.0 / g.M,
            m_g_cos: g.m * g.g * g.phi.cos(),
            big_m_g_cos: g.M * g.g * g.phi.cos(),
            big_m_g_sin: g.M * g.g * g.phi.sin(),
            delta_up: g.clearance_up,
            delta_down: g.clearance_down,
            gamma_s: static_deflection(&g),
            rhs_delta_m: if g.clearance_up > 0.0 || g.clearance_down > 0.0 { g.delta_M } else { 0.0 },
            gun: g,
        }
    }

    /// Trunnion friction coefficient c, N·m·s/rad.
    pub fn c(&self) -> f64 {
        self.rot.c
    }

    pub fn initial_state(&self) -> State {
        State::from([self.gun.gamma0, self.gun.gamma_dot0, 0.0, 0.0, 0.0, 0.0])
    }

    pub fn initial_phase(&self) -> Phase {
        let motion = match self.gun.recoil {
            Recoil::Locked => Motion::Locked,
            _ => self.at_rest(Bore::In, 0.0, 0.0),
        };
        let mut phase = Phase { bore: Bore::In, motion, gear: Gear::Linear };
        phase.gear = self.initial_gear(phase);
        phase
    }

    /// Whether the gear has a clearance (and so gear phases and events).
    pub fn has_clearance(&self) -> bool {
        self.delta_up > 0.0 || self.delta_down > 0.0
    }

    /// The gear phase at t = 0: from γ0, and on a flank's boundary the side
    /// the motion enters, which γ̇0 gives, or γ̈(0) when γ̇0 = 0 (the gear
    /// moment is 0 on the boundary either way, so γ̈(0) is the free play's).
    fn initial_gear(&self, phase: Phase) -> Gear {
        if !self.has_clearance() {
            return Gear::Linear;
        }
        let y = self.initial_state();
        let g = y[GAMMA];
        let (up, down) = (self.gear_boundary(Event::EngagesUp).0, self.gear_boundary(Event::EngagesDown).0);
        if g > up {
            return Gear::Up;
        }
        if g < down {
            return Gear::Down;
        }
        if g > down && g < up {
            return Gear::Free;
        }
        let dir = if y[GAMMA_DOT] != 0.0 {
            y[GAMMA_DOT]
        } else {
            self.rhs(Phase { gear: Gear::Free, ..phase }, 0.0, &y)[GAMMA_DOT]
        };
        if g == up && dir > 0.0 {
            Gear::Up
        } else if g == down && dir < 0.0 {
            Gear::Down
        } else {
            Gear::Free
        }
    }

    /// The gear's restoring moment M_g(γ + γ_s) in a gear phase, less the
    /// ΔM the linear gear holds at rest (which cancels Mo's: see
    /// `rhs_delta_m`).
    #[inline]
    pub fn gear_moment(&self, gear: Gear, gamma: f64) -> f64 {
        let g = gamma + self.gamma_s;
        match gear {
            Gear::Linear => self.gun.k * gamma,
            Gear::Up => self.gun.k * (g - self.delta_up),
            Gear::Free => 0.0,
            Gear::Down => self.gun.k * (g + self.delta_down),
        }
    }

    /// Times where the right-hand side changes form and the integration must
    /// stop: projectile exit t_g, the nodes of a tabulated F_R(t) and those
    /// of a measured p(t) in the bore.
    pub fn breakpoints(&self) -> Vec<f64> {
        let mut b = vec![self.gun.t_g];
        if let Recoil::Table { t, .. } = &self.gun.recoil {
            b.extend(t.iter().copied().filter(|&x| x > 0.0));
        }
        // A measured pressure's nodes in the bore (after t_g the
        // after-effect law holds).
        b.extend(self.gun.pressure.nodes().iter().copied().filter(|&x| x > 0.0 && x < self.gun.t_g));
        b.sort_by(f64::total_cmp);
        b.dedup();
        b
    }

    /// Bore resultant force F(t), N (eqs. 20, 21).
    #[inline]
    pub fn force(&self, bore: Bore, t: f64) -> f64 {
        match bore {
            Bore::In => self.gun.bore_force(t),
            Bore::Out => self.f_exit * exp::exp(-(t - self.gun.t_g) / self.gun.b),
        }
    }

    fn table_force(t_nodes: &[f64], f_nodes: &[f64], t: f64) -> f64 {
        // Constant beyond the ends of the table.
        if t <= t_nodes[0] {
            return f_nodes[0];
        }
        let n = t_nodes.len();
        if t >= t_nodes[n - 1] {
            return f_nodes[n - 1];
        }
        let i = t_nodes.partition_point(|&x| x <= t) - 1;
        let w = (t - t_nodes[i]) / (t_nodes[i + 1] - t_nodes[i]);
        f_nodes[i] + w * (f_nodes[i + 1] - f_nodes[i])
    }

    /// The mean bore pressure p(t) (Pa) and the powders' burnt share ψ in
    /// the bore (ψ NaN without a charge); both NaN after exit.
    pub fn bore_pressure(&self, bore: Bore, t: f64) -> (f64, f64) {
        match (bore, &self.gun.pressure) {
            (Bore::Out, _) => (f64::NAN, f64::NAN),
            (Bore::In, crate::gun::Pressure::Charge(c)) => c.pressure_and_burnt(t),
            (Bore::In, p) => (p.at(t), f64::NAN),
        }
    }

    /// Recoil resistance F_R while moving rearward (and at rest, V = 0+), N.
    #[inline]
    fn resist_recoil(&self, t: f64, x: f64, v: f64) -> f64 {
        match &self.gun.recoil {
            Recoil::Hydraulic { F_f0, k_f, F_T, K_b, .. } => F_f0 + k_f * x + K_b * v * v + F_T - self.big_m_g_sin,
            Recoil::Table { t: tn, F_R } => Self::table_force(tn, F_R, t),
            Recoil::Locked => 0.0,
        }
    }

    /// Recoil resistance F_R while returning (and at rest, V = 0−), N.
    #[inline]
    fn resist_counter(&self, t: f64, x: f64, v: f64) -> f64 {
        match &self.gun.recoil {
            Recoil::Hydraulic { F_f0, k_f, F_T, K_cb, .. } => F_f0 + k_f * x - K_cb * v * v - F_T - self.big_m_g_sin,
            Recoil::Table { t: tn, F_R } => Self::table_force(tn, F_R, t),
            Recoil::Locked => 0.0,
        }
    }

    /// M·V̇ of the recoiling part, N.
    #[inline]
    fn recoil_force(&self, phase: Phase, f: f64, t: f64, y: &State) -> f64 {
        self.recoil_force_at(phase, f, t, y[X], y[V])
    }

    /// M·V̇ of the recoiling part at recoil travel `x` and velocity `v`, N.
    #[inline]
    pub(crate) fn recoil_force_at(&self, phase: Phase, f: f64, t: f64, x: f64, v: f64) -> f64 {
        match phase.motion {
            Motion::Recoil => f - self.resist_recoil(t, x, v),
            Motion::CounterRecoil => f - self.resist_counter(t, x, v),
            Motion::Held | Motion::Battery | Motion::Locked => 0.0,
        }
    }

    /// Inertia J(t) about the trunnion and its rate J̇, kg·m² and kg·m²/s.
    #[inline]
    pub fn inertia(&self, bore: Bore, y: &State) -> (f64, f64) {
        let g = &self.gun;
        let arm = g.x_R0 - y[X];
        let dj_r = g.M * (arm * arm - g.x_R0 * g.x_R0);
        let jdot_r = -2.0 * g.M * arm * y[V];
        match bore {
            Bore::In => {
                let xp = g.x_p0 + y[S];
                let j = g.J_k0 + dj_r + self.rot.sigma * g.m * (xp * xp - g.x_p0 * g.x_p0);
                (j, jdot_r + self.rot.sigma * 2.0 * g.m * xp * y[V_P])
            }
            Bore::Out => (g.J_k0 + dj_r - self.rot.j_out_term, jdot_r),
        }
    }

    /// The moment Mo(t) about the trunnion, N·m, given M·V̇ and F, with the
    /// balancer moment `delta_m` (ΔM, or 0 where the gear cancels it).
    #[inline]
    fn moment_from(&self, bore: Bore, f: f64, m_vdot: f64, y: &State, delta_m: f64) -> f64 {
        let g = &self.gun;
        let common = -m_vdot * g.d + delta_m + self.big_m_g_cos * y[X];
        match bore {
            Bore::In => {
                let xp = g.x_p0 + y[S];
                let v = y[V_P];
                common + self.rot.kappa_in * f * self.rot.d_plus_e + self.rot.m_over_rho * v * v * xp
                    - self.m_g_cos * xp
            }
            Bore::Out => common + self.rot.kappa_out * f * self.rot.d_plus_e,
        }
    }

    /// The moment Mo(t) about the trunnion, N·m.
    pub fn moment(&self, phase: Phase, t: f64, y: &State) -> f64 {
        let f = self.force(phase.bore, t);
        let m_vdot = self.recoil_force(phase, f, t, y);
        self.moment_from(phase.bore, f, m_vdot, y, self.gun.delta_M)
    }

    /// The recoil resistance F_R, N: what M·V̇ = F − F_R leaves of the bore
    /// force in this phase (F itself while the recoiling part is held or the
    /// gun is locked; the table's value for a tabulated law in motion).
    pub fn recoil_resistance(&self, phase: Phase, t: f64, y: &State) -> f64 {
        let f = self.force(phase.bore, t);
        f - self.recoil_force(phase, f, t, y)
    }

    /// The right-hand side dy/dt in a phase.
    #[inline]
    pub fn rhs(&self, phase: Phase, t: f64, y: &State) -> State {
        let f = self.force(phase.bore, t);
        let m_vdot = self.recoil_force(phase, f, t, y);
        let mo = self.moment_from(phase.bore, f, m_vdot, y, self.rhs_delta_m);
        let (j, jdot) = self.inertia(phase.bore, y);
        let gamma_ddot = (mo - (jdot + self.rot.c) * y[GAMMA_DOT] - self.gear_moment(phase.gear, y[GAMMA])) / j;
        let (s_dot, v_dot) = match phase.bore {
            Bore::In => (y[V_P], f * self.inv_m_eff),
            Bore::Out => (0.0, 0.0),
        };
        State::from([y[GAMMA_DOT], gamma_ddot, s_dot, v_dot, y[V], m_vdot * self.inv_big_m])
    }

    /// The recoil events that can end `phase`.
    pub fn recoil_events(&self, phase: Phase) -> &'static [Event] {
        match phase.motion {
            Motion::Recoil => RECOIL_EVENTS,
            Motion::CounterRecoil => COUNTER_EVENTS,
            Motion::Held => HELD_EVENTS,
            Motion::Battery | Motion::Locked => &[],
        }
    }

    /// The gear events that can end `phase`.
    pub fn gear_events(&self, phase: Phase) -> &'static [Event] {
        match phase.gear {
            Gear::Linear => &[],
            Gear::Free => &[Event::EngagesUp, Event::EngagesDown],
            Gear::Up => &[Event::LeavesUp],
            Gear::Down => &[Event::LeavesDown],
        }
    }

    /// A gear event's boundary b and sign s: its event function is s·(γ − b),
    /// where γ + γ_s crosses δ_up or −δ_down.
    pub fn gear_boundary(&self, event: Event) -> (f64, f64) {
        let (up, down) = (self.delta_up - self.gamma_s, -self.delta_down - self.gamma_s);
        match event {
            Event::EngagesUp => (up, -1.0),
            Event::EngagesDown => (down, 1.0),
            Event::LeavesUp => (up, 1.0),
            Event::LeavesDown => (down, -1.0),
            _ => (f64::NAN, f64::NAN),
        }
    }

    /// The event function: positive while the phase it ends goes on.
    #[inline]
    pub fn event_value(&self, event: Event, bore: Bore, t: f64, y: &State) -> f64 {
        match event {
            Event::EngagesUp | Event::EngagesDown | Event::LeavesUp | Event::LeavesDown => {
                let (boundary, sign) = self.gear_boundary(event);
                sign * (y[GAMMA] - boundary)
            }
            Event::RecoilStops => y[V],
            Event::ReachesBattery => y[X],
            Event::CounterRecoilStops => -y[V],
            Event::StartsRecoil => self.resist_recoil(t, y[X], 0.0) - self.force(bore, t),
            Event::StartsCounterRecoil => {
                if y[X] > 0.0 {
                    self.force(bore, t) - self.resist_counter(t, y[X], 0.0)
                } else {
                    // In battery the recuperator cannot pull further forward.
                    1.0
                }
            }
        }
    }

    /// What a recoiling part at rest at `x` does next at time `t`.
    fn at_rest(&self, bore: Bore, t: f64, x: f64) -> Motion {
        let f = self.force(bore, t);
        if f - self.resist_recoil(t, x, 0.0) > 0.0 {
            Motion::Recoil
        } else if x > 0.0 && self.resist_counter(t, x, 0.0) - f > 0.0 {
            Motion::CounterRecoil
        } else {
            Motion::Held
        }
    }

    /// The phase and (snapped) state after `event` at `(t, y)`.
    pub fn after_event(&self, phase: Phase, event: Event, t: f64, y: &State) -> (Phase, State) {
        let mut y = *y;
        // Gear events: γ onto the flank's boundary exactly, the other gear phase.
        let gear = match event {
            Event::EngagesUp => Some(Gear::Up),
            Event::EngagesDown => Some(Gear::Down),
            Event::LeavesUp | Event::LeavesDown => Some(Gear::Free),
            _ => None,
        };
        if let Some(gear) = gear {
            y[GAMMA] = self.gear_boundary(event).0;
            return (Phase { gear, ..phase }, y);
        }
        let motion = match event {
            Event::RecoilStops | Event::CounterRecoilStops => {
                y[V] = 0.0;
                y[X] = y[X].max(0.0);
                self.at_rest(phase.bore, t, y[X])
            }
            Event::ReachesBattery => {
                y[X] = 0.0;
                y[V] = 0.0;
                Motion::Battery
            }
            Event::StartsRecoil => Motion::Recoil,
            Event::StartsCounterRecoil => Motion::CounterRecoil,
            Event::EngagesUp | Event::EngagesDown | Event::LeavesUp | Event::LeavesDown => {
                unreachable!("gear events return above")
            }
        };
        (Phase { motion, ..phase }, y)
    }

    /// The phase after the projectile leaves the muzzle at t_g.
    pub fn after_exit(&self, phase: Phase) -> Phase {
        Phase { bore: Bore::Out, ..phase }
    }
}
