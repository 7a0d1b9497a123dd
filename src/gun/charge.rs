//! A gun's charge (`pressure = {"interior_ballistics": …}`) checked into a
//! [`Charge`] (powders by name from the bundled table, every field named
//! in its error by its dotted path), and solved once per charge: guns with
//! the same charge share one [`Trajectory`].

use std::collections::HashMap;
use std::sync::{Arc, Mutex, OnceLock};

use super::spec::{ChargeSpec, PowderSpec, POWDER_FIELDS};
use super::GunError;
use crate::ballistics::{powders, BallisticsError, Charge, Igniter, Powder, Trajectory, MAX_POWDERS};

const ROOT: &str = "pressure.interior_ballistics";
/// The coldest charge temperature accepted, K.
const MIN_TEMPERATURE: f64 = 173.15;

fn err(path: &str, msg: String) -> GunError {
    GunError::Field { path: format!("{ROOT}.{path}"), msg }
}

/// `x` finite and above `lo` (or at it, when `inclusive`).
fn check(path: &str, x: f64, lo: f64, inclusive: bool, what: &str) -> Result<f64, GunError> {
    check_at(|| path.to_string(), x, lo, inclusive, what)
}

/// [`check`] with the path made only for an error (a sampled study checks
/// every case's powders).
fn check_at(path: impl FnOnce() -> String, x: f64, lo: f64, inclusive: bool, what: &str) -> Result<f64, GunError> {
    if !x.is_finite() {
        return Err(err(&path(), format!("must be a finite number, got {x}")));
    }
    let ok = if inclusive { x >= lo } else { x > lo };
    if ok {
        Ok(x)
    } else {
        let rel = if inclusive { "≥" } else { ">" };
        Err(err(&path(), format!("{what} must be {rel} {lo}, got {x}")))
    }
}

/// The charge of a gun whose projectile mass, bore area and φ1 are `m`,
/// `area` and `phi1` (already checked positive).
pub fn charge(s: &ChargeSpec, m: f64, area: f64, phi1: f64) -> Result<Charge, GunError> {
    let chamber_volume = check("chamber_volume", s.chamber_volume, 0.0, false, "the chamber volume W0 (m³)")?;
    let travel = check("travel", s.travel, 0.0, false, "the projectile's travel to the muzzle L (m)")?;
    let shot_start_pressure =
        check("shot_start_pressure", s.shot_start_pressure, 0.0, false, "the shot-start pressure p0 (Pa)")?;
    // Below −100 °C no charge is fired: such a value is a temperature in
    // degrees Celsius.
    let charge_temperature = s.charge_temperature;
    if !(charge_temperature.is_finite() && charge_temperature >= MIN_TEMPERATURE) {
        let hint = if charge_temperature.is_finite() && charge_temperature > -274.0 && charge_temperature < 150.0 {
            format!(" (temperatures are in kelvin: {charge_temperature} °C is {:.2} K)", charge_temperature + 273.15)
        } else {
            String::new()
        };
        return Err(err(
            "charge_temperature",
            format!(
                "the charge temperature T0 must be ≥ {MIN_TEMPERATURE} K (−100 °C), got {charge_temperature}{hint}"
            ),
        ));
    }
    if let Some(beta) = s.after_effect_beta {
        check("after_effect_beta", beta, 0.5, false, "the after-effect coefficient β")?;
    }
    let ig = &s.igniter;
    let igniter = Igniter {
        pressure: check("igniter.pressure", ig.pressure, 0.0, false, "the igniter pressure (Pa)")?,
        f: check("igniter.f", ig.f, 0.0, false, "the igniter's impetus (J/kg)")?,
        b: check("igniter.b", ig.b, 0.0, true, "the igniter's covolume (m³/kg)")?,
        k: check("igniter.k", ig.k, 1.0, false, "the igniter's adiabatic index")?,
        t: check("igniter.T", ig.T, 0.0, false, "the igniter's temperature (K)")?,
    };
    if s.powders.is_empty() || s.powders.len() > MAX_POWDERS {
        return Err(err("powders", format!("a charge has 1 to {MAX_POWDERS} powders, got {}", s.powders.len())));
    }
    let powders =
        s.powders.iter().enumerate().map(|(i, p)| powder(i, p, charge_temperature)).collect::<Result<Vec<_>, _>>()?;
    let ch =
        Charge { chamber_volume, travel, shot_start_pressure, charge_temperature, igniter, powders, area, m, phi1 };
    let own: f64 = ch.powders.iter().map(|p| p.omega / p.delta).sum();
    if !(ch.free_volume() > 0.0) {
        return Err(err(
            "chamber_volume",
            format!(
                "W0 = {chamber_volume} m³ is not larger than the powders' own volume Σ ω_i/δ_i = {own:.6e} m³: \
                 give a larger chamber or less powder"
            ),
        ));
    }
    Ok(ch)
}

/// The solved charge `s` of a gun with `m`, `area`, `phi1`: checked and
/// solved, or (a grid's next case, with the same charge) the last one this
/// thread resolved, compared field by field: the same inputs give the same
/// trajectory, so nothing is checked or looked up twice in a row.
pub fn resolve(s: &ChargeSpec, m: f64, area: f64, phi1: f64) -> Result<Arc<Trajectory>, GunError> {
    type Last = Option<(ChargeSpec, [u64; 3], Result<Arc<Trajectory>, GunError>)>;
    thread_local! {
        static LAST: std::cell::RefCell<Last> = const { std::cell::RefCell::new(None) };
    }
    let gun_bits = [m.to_bits(), area.to_bits(), phi1.to_bits()];
    let hit = LAST.with(|l| match &*l.borrow() {
        Some((spec, bits, r)) if *bits == gun_bits && spec == s => Some(r.clone()),
        _ => None,
    });
    if let Some(r) = hit {
        return r;
    }
    let r = charge(s, m, area, phi1)
        .and_then(|ch| trajectory(&ch).map_err(|e| GunError::Field { path: ROOT.into(), msg: e.to_string() }));
    LAST.with(|l| *l.borrow_mut() = Some((s.clone(), gun_bits, r.clone())));
    r
}

/// The value of `POWDER_FIELDS[j]`: given, else the bundled powder's, else
/// the inline default (ν = 1; μ1, μ2, κ2, λ2, k_I, k_f = 0), else missing.
fn powder(i: usize, s: &PowderSpec, t0: f64) -> Result<Powder, GunError> {
    let base = match &s.powder {
        Some(name) => Some(
            powders::bundled(name)
                .ok_or_else(|| {
                    err(
                        &format!("powders.{i}.powder"),
                        format!("`{name}` is not a bundled powder; the bundled powders are {}", powders::names()),
                    )
                })?
                .powder,
        ),
        None => None,
    };
    let mut v = [0.0; 17];
    for (j, name) in POWDER_FIELDS.iter().enumerate() {
        let bundled = base.map(|b| bundled_field(&b, j));
        let default = match *name {
            "nu" => Some(1.0),
            "mu_1" | "mu_2" | "kappa_2" | "lambda_2" | "k_I" | "k_f" => Some(0.0),
            _ => None,
        };
        v[j] = match (s.given(j), bundled, default) {
            (Some(x), _, _) => x,
            (None, Some(x), _) if *name != "omega" => x,
            (None, _, Some(x)) => x,
            _ => {
                let hint = if *name == "omega" {
                    "give the powder's mass ω (kg)".to_string()
                } else {
                    format!("give it, or name a bundled powder ({})", powders::names())
                };
                return Err(err(&format!("powders.{i}.{name}"), format!("missing: {hint}")));
            }
        };
    }
    let path = |name: &str| format!("powders.{i}.{name}");
    let check =
        |name: &str, x: f64, lo: f64, inclusive: bool, what: &str| check_at(|| path(name), x, lo, inclusive, what);
    let p = Powder {
        omega: check("omega", v[0], 0.0, false, "the powder mass ω (kg)")?,
        f: check("f", v[1], 0.0, false, "the impetus (J/kg)")?,
        b: check("b", v[2], 0.0, true, "the covolume (m³/kg)")?,
        delta: check("delta", v[3], 0.0, false, "the powder density δ (kg/m³)")?,
        k: check("k", v[4], 1.0, false, "the adiabatic index")?,
        t_p: check("T_p", v[5], 0.0, false, "the flame temperature (K)")?,
        i_e: check("I_e", v[6], 0.0, false, "the pressure impulse of burning (Pa·s)")?,
        nu: check("nu", v[7], 0.0, false, "the burning-law exponent")?,
        z_e: check("z_e", v[8], 1.0, true, "the relative thickness at complete burning z_e")?,
        kappa_1: check("kappa_1", v[9], 0.0, false, "the form function's κ1")?,
        lambda_1: check("lambda_1", v[10], f64::NEG_INFINITY, false, "λ1")?,
        mu_1: check("mu_1", v[11], f64::NEG_INFINITY, false, "μ1")?,
        kappa_2: check("kappa_2", v[12], f64::NEG_INFINITY, false, "κ2")?,
        lambda_2: check("lambda_2", v[13], f64::NEG_INFINITY, false, "λ2")?,
        mu_2: check("mu_2", v[14], f64::NEG_INFINITY, false, "μ2")?,
        k_i: check("k_I", v[15], f64::NEG_INFINITY, false, "k_I")?,
        k_f: check("k_f", v[16], f64::NEG_INFINITY, false, "k_f")?,
    };
    let dt = t0 - crate::ballistics::REFERENCE_TEMPERATURE;
    if !(1.0 - p.k_i * dt > 0.0) || !(1.0 + p.k_f * dt > 0.0) {
        return Err(err(
            &path("k_I"),
            format!(
                "at T0 = {t0} K the temperature coefficients k_I = {}, k_f = {} leave no positive burning impulse or impetus",
                p.k_i, p.k_f
            ),
        ));
    }
    Ok(p)
}

fn bundled_field(p: &Powder, j: usize) -> f64 {
    [
        p.omega, p.f, p.b, p.delta, p.k, p.t_p, p.i_e, p.nu, p.z_e, p.kappa_1, p.lambda_1, p.mu_1, p.kappa_2,
        p.lambda_2, p.mu_2, p.k_i, p.k_f,
    ][j]
}

/// The value of a powder field in `s`: given, or the bundled powder's.
pub fn powder_field(s: &PowderSpec, j: usize) -> Option<f64> {
    s.given(j).or_else(|| {
        let b = powders::bundled(s.powder.as_deref()?)?;
        (j != 0).then(|| bundled_field(&b.powder, j))
    })
}

/// Trajectories solved so far, by charge: a grid over the elevating part
/// solves its charge once, and so do the designs of an optimisation that
/// fire the same rounds. Bounded (cleared when full): a sampled study
/// whose every case has its own charge gains nothing from keeping them.
const CACHE_SIZE: usize = 256;

type Solved = HashMap<Vec<u64>, Result<Arc<Trajectory>, BallisticsError>>;
type Cache = Mutex<Solved>;

fn cache() -> std::sync::MutexGuard<'static, Solved> {
    static CACHE: OnceLock<Cache> = OnceLock::new();
    CACHE.get_or_init(|| Mutex::new(HashMap::new())).lock().unwrap_or_else(|e| e.into_inner())
}

/// Keeps `r`, the trajectory of the charge `key`, in the cache.
fn keep(c: &mut Solved, key: Vec<u64>, r: &Result<Arc<Trajectory>, BallisticsError>) {
    if c.len() >= CACHE_SIZE {
        c.clear();
    }
    c.insert(key, r.clone());
}

thread_local! {
    /// Trajectories of the guns this thread is building ([`with_solved`]).
    static SOLVED: std::cell::RefCell<Option<Solved>> = const { std::cell::RefCell::new(None) };
}

/// Lanes of the ensemble that solves the charges of [`with_solved`].
const LANES: usize = 128;

/// Runs `build` (which builds guns on this thread) with the trajectories
/// of `charges` at hand: from the cache, or solved first, side by side in
/// lanes ([`solve_many`](crate::ballistics::ensemble::solve_many)) and
/// kept there; a gun whose charge is one of them takes its trajectory from
/// there. Each has its bits solved alone, so a gun is the same either way.
pub fn with_solved<R>(charges: Vec<Charge>, build: impl FnOnce() -> R) -> R {
    let mut map: Solved = HashMap::with_capacity(charges.len());
    let mut missing: Vec<(Vec<u64>, Charge)> = Vec::new();
    let mut seen = std::collections::HashSet::with_capacity(charges.len());
    {
        let c = cache();
        for ch in charges {
            let key = ch.key();
            if !seen.insert(key.clone()) {
                continue;
            }
            match c.get(&key) {
                Some(r) => {
                    map.insert(key, r.clone());
                }
                None => missing.push((key, ch)),
            }
        }
    }
    if !missing.is_empty() {
        let (keys, distinct): (Vec<_>, Vec<_>) = missing.into_iter().unzip();
        let solved = crate::ballistics::ensemble::solve_many(&distinct, LANES);
        let mut c = cache();
        for (key, r) in keys.into_iter().zip(solved) {
            let r = r.map(Arc::new);
            keep(&mut c, key.clone(), &r);
            map.insert(key, r);
        }
    }
    let before = SOLVED.with(|s| s.replace(Some(map)));
    // Put back what was there however `build` ends.
    struct Restore(Option<Solved>);
    impl Drop for Restore {
        fn drop(&mut self) {
            let before = self.0.take();
            SOLVED.with(|s| *s.borrow_mut() = before);
        }
    }
    let _restore = Restore(before);
    build()
}

/// The solved `charge`: at hand for the guns being built
/// ([`with_solved`]), from the cache, or solved now (the same bits every
/// way: the solve is deterministic).
pub fn trajectory(charge: &Charge) -> Result<Arc<Trajectory>, BallisticsError> {
    let key = charge.key();
    if let Some(r) = SOLVED.with(|s| s.borrow().as_ref().and_then(|m| m.get(&key).cloned())) {
        return r;
    }
    if let Some(r) = cache().get(&key) {
        return r.clone();
    }
    let r = Trajectory::solve(charge).map(Arc::new);
    keep(&mut cache(), key, &r);
    r
}
