//! Morris elementary effects: per parameter the mean μ, the mean of
//! magnitudes μ* (Campolongo et al. 2007) and the standard deviation σ of
//! the effects, in unit space, with a bootstrap confidence half-width of μ*.

use rand::rngs::ChaCha8Rng;
use rand::{RngExt, SeedableRng};

use super::{mean, sd, z_value};
use crate::analysis::sobol_indices::Bootstrap;

/// Summary of one parameter's effects.
#[derive(Debug, Clone, PartialEq)]
pub struct Effects {
    pub mu: f64,
    pub mu_star: f64,
    pub sigma: f64,
    pub mu_star_conf: f64,
}

/// One trajectory step: the parameter moved, the signed unit step
/// (±Δ) and the outputs before and after.
#[derive(Debug, Clone, Copy)]
pub struct Step {
    pub param: usize,
    pub delta: f64,
    pub before: f64,
    pub after: f64,
}

/// Elementary effects per parameter: `ee[i][r]` of trajectory r.
pub fn elementary_effects(trajectories: &[Vec<Step>], dims: usize) -> Vec<Vec<f64>> {
    let mut ee = (0..dims).map(|_| Vec::with_capacity(trajectories.len())).collect::<Vec<_>>();
    for t in trajectories {
        for s in t {
            ee[s.param].push((s.after - s.before) / s.delta);
        }
    }
    ee
}

/// μ, μ*, σ (n − 1) of each parameter's effects; the μ* confidence is z ·
/// the standard deviation of μ* over trajectories resampled with replacement.
pub fn summarize(ee: &[Vec<f64>], boot: Bootstrap) -> Vec<Effects> {
    let mut rng = ChaCha8Rng::seed_from_u64(boot.seed);
    let z = z_value(boot.confidence);
    ee.iter()
        .map(|e| {
            let abs: Vec<f64> = e.iter().map(|x| x.abs()).collect();
            let n = e.len();
            let resampled: Vec<f64> = if n == 0 {
                Vec::new()
            } else {
                (0..boot.resamples)
                    .map(|_| (0..n).map(|_| abs[rng.random_range(0..n)]).sum::<f64>() / n as f64)
                    .collect()
            };
            Effects { mu: mean(e), mu_star: mean(&abs), sigma: sd(e), mu_star_conf: z * sd(&resampled) }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::design::{generate, morris_delta, Kind, Role, Settings};

    fn effects(f: impl Fn(&[f64]) -> f64, d: usize, n: u32) -> Vec<Vec<f64>> {
        let design =
            generate(&Settings { kind: Kind::Morris { levels: 4 }, n, dims: d, seed: 5, scramble: false }).unwrap();
        // p/(2(p − 1)) for p = 4 levels, written out.
        let delta = 2.0 / 3.0;
        assert_eq!(morris_delta(4), delta);
        let mut trajectories = vec![Vec::new(); n as usize];
        for r in 0..design.rows() {
            if let Role::Move(i) = design.roles[r] {
                let (prev, next) = (design.row(r - 1), design.row(r));
                trajectories[design.base[r] as usize].push(Step {
                    param: i,
                    delta: if next[i] > prev[i] { delta } else { -delta },
                    before: f(prev),
                    after: f(next),
                });
            }
        }
        elementary_effects(&trajectories, d)
    }

    #[test]
    fn linear_effects_are_the_slopes() {
        let c = [3.0, -1.0, 0.0];
        let ee = effects(|x| x.iter().zip(&c).map(|(x, c)| x * c).sum(), 3, 30);
        let s = summarize(&ee, Bootstrap { resamples: 100, confidence: 0.95, seed: 2 });
        for i in 0..3 {
            assert!((s[i].mu - c[i]).abs() < 1e-12, "mu[{i}] = {}", s[i].mu);
            assert!((s[i].mu_star - c[i].abs()).abs() < 1e-12);
            assert!(s[i].sigma < 1e-12 && s[i].mu_star_conf < 1e-12);
        }
    }

    #[test]
    fn interaction_shows_in_sigma() {
        // y = x0·x1: each effect depends on the other parameter, so σ > 0;
        // x2 has no effect at all.
        let ee = effects(|x| x[0] * x[1], 3, 50);
        let s = summarize(&ee, Bootstrap { resamples: 100, confidence: 0.95, seed: 2 });
        assert!(s[0].sigma > 0.1 && s[1].sigma > 0.1);
        assert!(s[0].mu_star > 0.2 && s[0].mu_star < 0.8);
        assert_eq!((s[2].mu_star, s[2].sigma), (0.0, 0.0));
        assert!(s[0].mu_star_conf > 0.0);
    }
}
