//! Sampling designs in the unit hypercube: random, Latin hypercube, Sobol',
//! Saltelli's cross-sampled matrices and Morris trajectories. A design is
//! rows of D unit coordinates with each row's base index and role; the laws
//! in [`dist`] turn coordinates into values. Knows nothing of guns.
//!
//! Every design is a pure function of its settings and seed (ChaCha8, whose
//! stream is fixed across platforms), so a study gives the same rows on any
//! machine.

pub mod dist;
pub mod sobol;

use rand::rngs::ChaCha8Rng;
use rand::seq::SliceRandom;
use rand::{RngExt, SeedableRng};

/// The kind of design.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// Independent uniforms.
    Random,
    /// Latin hypercube: n strata per dimension, one point in each.
    Lhs,
    /// Sobol' low-discrepancy points.
    Sobol,
    /// Saltelli's A, B and cross matrices for Sobol' indices.
    Saltelli { second_order: bool },
    /// Morris trajectories on a `levels`-level grid.
    Morris { levels: u32 },
}

impl Kind {
    pub fn name(self) -> &'static str {
        match self {
            Kind::Random => "random",
            Kind::Lhs => "lhs",
            Kind::Sobol => "sobol",
            Kind::Saltelli { .. } => "saltelli",
            Kind::Morris { .. } => "morris",
        }
    }
}

/// What a row is within its base row (Saltelli) or trajectory (Morris).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// A row of a random, LHS or Sobol' design.
    Point,
    /// Saltelli: the A matrix's row.
    A,
    /// Saltelli: A with column `i` from B.
    AB(usize),
    /// Saltelli: B with column `i` from A (second order).
    BA(usize),
    /// Saltelli: the B matrix's row.
    B,
    /// Morris: a trajectory's start.
    Base,
    /// Morris: the step that moved parameter `i`.
    Move(usize),
}

/// Settings of a design over `dims` parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct Settings {
    pub kind: Kind,
    /// Rows (random, lhs, sobol), base rows (saltelli) or trajectories (morris).
    pub n: u32,
    pub dims: usize,
    pub seed: u64,
    /// Sobol' and Saltelli: scramble the sequence.
    pub scramble: bool,
}

/// A generated design.
#[derive(Debug, Clone)]
pub struct Design {
    pub dims: usize,
    /// Row-major unit coordinates, `rows × dims`.
    pub points: Vec<f64>,
    /// Each row's base row or trajectory.
    pub base: Vec<u32>,
    pub roles: Vec<Role>,
}

impl Design {
    pub fn rows(&self) -> usize {
        self.base.len()
    }

    pub fn row(&self, i: usize) -> &[f64] {
        &self.points[i * self.dims..(i + 1) * self.dims]
    }
}

/// Rows a design of these settings has.
pub fn row_count(s: &Settings) -> u64 {
    let (n, d) = (s.n as u64, s.dims as u64);
    match s.kind {
        Kind::Random | Kind::Lhs | Kind::Sobol => n,
        Kind::Saltelli { second_order: false } => n * (d + 2),
        Kind::Saltelli { second_order: true } => n * (2 * d + 2),
        Kind::Morris { .. } => n * (d + 1),
    }
}

/// The powers of two either side of `n`, for the message that asks for one.
pub fn nearest_powers_of_two(n: u32) -> (u32, u32) {
    let hi = n.checked_next_power_of_two().unwrap_or(1 << 31);
    (if hi > 1 { hi / 2 } else { 1 }, hi)
}

/// Generates the design; an error names the setting at fault.
pub fn generate(s: &Settings) -> Result<Design, String> {
    if s.dims == 0 {
        return Err("a design needs at least one parameter".into());
    }
    if s.n == 0 {
        return Err("n must be at least 1".into());
    }
    let mut rng = ChaCha8Rng::seed_from_u64(s.seed);
    let (n, d) = (s.n as usize, s.dims);
    let plain = |points: Vec<f64>| Design { dims: d, points, base: (0..s.n).collect(), roles: vec![Role::Point; n] };
    match s.kind {
        Kind::Random => Ok(plain((0..n * d).map(|_| rng.random::<f64>()).collect())),
        Kind::Lhs => {
            let mut points = vec![0.0; n * d];
            let mut perm: Vec<usize> = (0..n).collect();
            for j in 0..d {
                perm.shuffle(&mut rng);
                for (i, &stratum) in perm.iter().enumerate() {
                    points[i * d + j] = (stratum as f64 + rng.random::<f64>()) / n as f64;
                }
            }
            Ok(plain(points))
        }
        Kind::Sobol => Ok(plain(sobol_points(s, d, &mut rng)?)),
        Kind::Saltelli { second_order } => {
            let ab = sobol_points(s, 2 * d, &mut rng)?;
            let per = if second_order { 2 * d + 2 } else { d + 2 };
            let mut out = Design {
                dims: d,
                points: Vec::with_capacity(n * per * d),
                base: Vec::with_capacity(n * per),
                roles: Vec::with_capacity(n * per),
            };
            for j in 0..n {
                let row = &ab[j * 2 * d..(j + 1) * 2 * d];
                let (a, b) = row.split_at(d);
                let mut push = |role: Role, x: Vec<f64>| {
                    out.points.extend(x);
                    out.base.push(j as u32);
                    out.roles.push(role);
                };
                push(Role::A, a.to_vec());
                for i in 0..d {
                    let mut x = a.to_vec();
                    x[i] = b[i];
                    push(Role::AB(i), x);
                }
                if second_order {
                    for i in 0..d {
                        let mut x = b.to_vec();
                        x[i] = a[i];
                        push(Role::BA(i), x);
                    }
                }
                push(Role::B, b.to_vec());
            }
            Ok(out)
        }
        Kind::Morris { levels } => morris(n, d, levels, &mut rng),
    }
}

/// n points of a `dims`-dimensional Sobol' sequence: scrambled from point 0,
/// or plain without its first point (the origin).
fn sobol_points(s: &Settings, dims: usize, rng: &mut ChaCha8Rng) -> Result<Vec<f64>, String> {
    if !s.n.is_power_of_two() {
        let (lo, hi) = nearest_powers_of_two(s.n);
        return Err(format!(
            "n = {} is not a power of two, which {} needs to keep its balance; use {lo} or {hi}",
            s.n,
            s.kind.name()
        ));
    }
    if s.scramble {
        Ok(sobol::Sequence::scrambled(dims, rng)?.points(0, s.n as usize))
    } else {
        Ok(sobol::Sequence::plain(dims)?.points(1, s.n as usize))
    }
}

/// Morris's (1991) trajectories: a random start on the grid
/// {0, 1/(p−1), …, 1 − Δ}, then each parameter moved once by ±Δ in random
/// order, Δ = p / (2(p − 1)), so every point stays on the p-level grid.
fn morris(n: usize, d: usize, levels: u32, rng: &mut ChaCha8Rng) -> Result<Design, String> {
    if levels < 2 || !levels.is_multiple_of(2) {
        return Err(format!("levels must be an even number ≥ 2 (4 is usual), got {levels}"));
    }
    let p = levels as usize;
    let step = 1.0 / (p - 1) as f64;
    let delta = morris_delta(levels);
    let mut out = Design {
        dims: d,
        points: Vec::with_capacity(n * (d + 1) * d),
        base: Vec::with_capacity(n * (d + 1)),
        roles: Vec::with_capacity(n * (d + 1)),
    };
    let mut order: Vec<usize> = (0..d).collect();
    for r in 0..n {
        // Start where every direction of the move stays in [0, 1]: with
        // orientation +1 the start is on the lower half of the grid, with −1
        // it is Δ above that.
        let lower: Vec<f64> = (0..d).map(|_| rng.random_range(0..p / 2) as f64 * step).collect();
        let up: Vec<bool> = (0..d).map(|_| rng.random::<bool>()).collect();
        order.shuffle(rng);
        let mut x: Vec<f64> = lower.iter().zip(&up).map(|(&l, &u)| if u { l } else { l + delta }).collect();
        // Grid values are exact multiples of 1/(p−1).
        let snap = |v: f64| (v * (p - 1) as f64).round() * step;
        x.iter_mut().for_each(|v| *v = snap(*v));
        out.points.extend(&x);
        out.base.push(r as u32);
        out.roles.push(Role::Base);
        for &i in &order {
            x[i] = snap(if up[i] { x[i] + delta } else { x[i] - delta });
            out.points.extend(&x);
            out.base.push(r as u32);
            out.roles.push(Role::Move(i));
        }
    }
    Ok(out)
}

/// The Morris step in unit space, Δ = p / (2(p − 1)).
pub fn morris_delta(levels: u32) -> f64 {
    levels as f64 / (2.0 * (levels as f64 - 1.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn settings(kind: Kind, n: u32, dims: usize) -> Settings {
        Settings { kind, n, dims, seed: 7, scramble: true }
    }

    #[test]
    fn lhs_has_one_point_per_stratum() {
        let d = generate(&settings(Kind::Lhs, 50, 3)).unwrap();
        for j in 0..3 {
            let mut strata: Vec<usize> = (0..50).map(|i| (d.row(i)[j] * 50.0) as usize).collect();
            strata.sort();
            assert_eq!(strata, (0..50).collect::<Vec<_>>());
        }
    }

    #[test]
    fn saltelli_rows_cross_a_and_b() {
        let s = settings(Kind::Saltelli { second_order: true }, 8, 3);
        let d = generate(&s).unwrap();
        assert_eq!(d.rows() as u64, row_count(&s));
        let per = 2 * 3 + 2;
        for j in 0..8 {
            let a = d.row(j * per);
            let b = d.row(j * per + per - 1);
            assert_eq!(d.roles[j * per], Role::A);
            assert_eq!(d.roles[j * per + per - 1], Role::B);
            for i in 0..3 {
                let ab = d.row(j * per + 1 + i);
                let ba = d.row(j * per + 4 + i);
                assert_eq!(d.roles[j * per + 1 + i], Role::AB(i));
                for k in 0..3 {
                    assert_eq!(ab[k], if k == i { b[k] } else { a[k] });
                    assert_eq!(ba[k], if k == i { a[k] } else { b[k] });
                }
            }
        }
        let err = generate(&settings(Kind::Saltelli { second_order: false }, 1000, 3)).unwrap_err();
        assert!(err.contains("512") && err.contains("1024"), "{err}");
    }

    #[test]
    fn plain_sobol_drops_the_origin() {
        let mut s = settings(Kind::Sobol, 4, 2);
        s.scramble = false;
        let d = generate(&s).unwrap();
        assert_eq!(d.points, vec![0.5, 0.5, 0.75, 0.25, 0.25, 0.75, 0.375, 0.375]);
    }

    #[test]
    fn morris_moves_each_parameter_once_by_delta() {
        let d = generate(&settings(Kind::Morris { levels: 4 }, 20, 5)).unwrap();
        // p/(2(p − 1)) for p = 4 levels, written out.
        let delta = 2.0 / 3.0;
        assert_eq!(morris_delta(4), delta);
        for r in 0..20 {
            let rows = r * 6;
            assert_eq!(d.roles[rows], Role::Base);
            let mut moved = [false; 5];
            for k in 1..6 {
                let Role::Move(i) = d.roles[rows + k] else { panic!("not a move") };
                assert!(!moved[i]);
                moved[i] = true;
                let (prev, next) = (d.row(rows + k - 1), d.row(rows + k));
                for j in 0..5 {
                    if j == i {
                        assert!(((next[j] - prev[j]).abs() - delta).abs() < 1e-15);
                    } else {
                        assert_eq!(next[j], prev[j]);
                    }
                    assert!((0.0..=1.0).contains(&next[j]));
                    assert!(((next[j] * 3.0).round() - next[j] * 3.0).abs() < 1e-12, "off the grid");
                }
            }
        }
        assert!(generate(&settings(Kind::Morris { levels: 3 }, 2, 2)).is_err());
    }

    #[test]
    fn the_same_seed_gives_the_same_design() {
        for kind in
            [Kind::Random, Kind::Lhs, Kind::Sobol, Kind::Saltelli { second_order: false }, Kind::Morris { levels: 4 }]
        {
            let a = generate(&settings(kind, 16, 3)).unwrap();
            let b = generate(&settings(kind, 16, 3)).unwrap();
            assert_eq!(a.points, b.points);
            let mut other = settings(kind, 16, 3);
            other.seed = 8;
            assert_ne!(generate(&other).unwrap().points, a.points, "{kind:?}");
        }
    }
}
