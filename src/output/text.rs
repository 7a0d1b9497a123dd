//! Human-readable tables with units (angles in mrad).

use crate::reductions::Reductions;

/// (column, label, factor to display units, unit)
const ROWS: &[(&str, &str, f64, &str)] = &[
    ("gamma_max", "largest backlash angle", 1e3, "mrad"),
    ("t_gamma_max", "  at", 1.0, "s"),
    ("gamma_min", "smallest backlash angle", 1e3, "mrad"),
    ("t_gamma_min", "  at", 1.0, "s"),
    ("peak_to_peak", "peak to peak", 1e3, "mrad"),
    ("abs_max", "largest |angle|", 1e3, "mrad"),
    ("initial_direction", "initial direction (+1 muzzle up)", 1.0, ""),
    ("gamma_first", "angle at the first extremum", 1e3, "mrad"),
    ("t_first", "  at", 1.0, "s"),
    ("gamma_exit", "angle at muzzle exit", 1e3, "mrad"),
    ("gamma_dot_exit", "angular velocity at exit", 1e3, "mrad/s"),
    ("jump", "jump (departure angle)", 1e3, "mrad"),
    ("jump_rate", "  of it from γ̇·x_p/v", 1e3, "mrad"),
    ("frequency_hz", "vibration frequency", 1.0, "Hz"),
    ("f_n0_hz", "natural frequency f_n0", 1.0, "Hz"),
    ("f_d0_hz", "damped frequency f_d0", 1.0, "Hz"),
    ("zeta0", "initial damping ratio", 1.0, ""),
    ("c", "trunnion friction c", 1.0, "N·m·s/rad"),
    ("muzzle_velocity", "muzzle velocity", 1.0, "m/s"),
    ("recoil_length", "recoil length", 1.0, "m"),
    ("t_recoil", "end of recoil", 1.0, "s"),
    ("p_max", "largest bore pressure", 1e-6, "MPa"),
    ("t_p_max", "  at", 1.0, "s"),
    ("p_exit", "bore pressure at exit", 1e-6, "MPa"),
    ("psi_exit", "powder burnt at exit", 1.0, ""),
    ("t_exit", "projectile exit t_g", 1.0, "s"),
    ("t_ignition", "ignition to shot start", 1.0, "s"),
    ("gear_engagements", "gear engagements", 1.0, ""),
    ("engagement_speed_max", "fastest engagement |γ̇|", 1e3, "mrad/s"),
    ("t_free", "time in the free play", 1.0, "s"),
];

/// The reductions as an aligned table: column, meaning, value, unit.
pub fn reductions_table(r: &Reductions) -> String {
    let values = r.values();
    let mut out = String::new();
    for (name, label, factor, unit) in ROWS {
        let v = values.iter().find(|(n, _)| n == name).map(|(_, v)| *v).unwrap_or(f64::NAN);
        let shown = if *name == "initial_direction" {
            format!("{:+}", v as i32)
        } else if *name == "gear_engagements" {
            format!("{}", v as u32)
        } else if v.is_nan() {
            "—".to_string()
        } else {
            format!("{:.8}", v * factor)
        };
        out.push_str(&format!("{name:<20} {label:<34} {shown:>16} {unit}\n"));
    }
    out
}
