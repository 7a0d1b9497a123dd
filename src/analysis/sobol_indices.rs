//! Sobol' indices from the outputs of a Saltelli design, as SALib's
//! `sobol.analyze` computes them: the outputs standardised first, (Y −
//! mean)/sd over every analysed row (A, B, AB and BA alike; sd of the
//! population, numpy's default), which removes what the first- and
//! second-order estimators would otherwise pick up from a large mean; then
//! first order after Saltelli et al. (2010), total after Jansen (1999),
//! second order after Saltelli (2002); confidence half-widths z · sd (n − 1)
//! of the estimates over bootstrap resamples of the base rows.

use rand::rngs::ChaCha8Rng;
use rand::{RngExt, SeedableRng};

use super::{sd, z_value};

/// The outputs of one Saltelli design, per base row j: `a[j]`, `b[j]`,
/// `ab[i][j]` (A with column i from B) and, for second order, `ba[i][j]`.
#[derive(Debug, Clone)]
pub struct Outputs {
    pub a: Vec<f64>,
    pub b: Vec<f64>,
    pub ab: Vec<Vec<f64>>,
    pub ba: Option<Vec<Vec<f64>>>,
}

/// The indices of every parameter.
#[derive(Debug, Clone, PartialEq)]
pub struct Indices {
    pub s1: Vec<f64>,
    pub s1_conf: Vec<f64>,
    pub st: Vec<f64>,
    pub st_conf: Vec<f64>,
    /// (i, j, S2, confidence) for i < j, with second order.
    pub s2: Vec<(usize, usize, f64, f64)>,
}

/// Bootstrap settings.
#[derive(Debug, Clone, Copy)]
pub struct Bootstrap {
    pub resamples: usize,
    pub confidence: f64,
    pub seed: u64,
}

fn var_pop(a: &[f64], b: &[f64], rows: &[usize]) -> f64 {
    let n = 2 * rows.len();
    let m = rows.iter().map(|&r| a[r] + b[r]).sum::<f64>() / n as f64;
    rows.iter().map(|&r| (a[r] - m).powi(2) + (b[r] - m).powi(2)).sum::<f64>() / n as f64
}

/// Point estimates over the base rows `rows` (repeats allowed).
fn estimate(o: &Outputs, rows: &[usize]) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let n = rows.len() as f64;
    let v = var_pop(&o.a, &o.b, rows);
    let d = o.ab.len();
    let mut s1 = Vec::with_capacity(d);
    let mut st = Vec::with_capacity(d);
    for ab in &o.ab {
        s1.push(rows.iter().map(|&r| o.b[r] * (ab[r] - o.a[r])).sum::<f64>() / n / v);
        st.push(0.5 * rows.iter().map(|&r| (o.a[r] - ab[r]).powi(2)).sum::<f64>() / n / v);
    }
    let mut s2 = Vec::new();
    if let Some(ba) = &o.ba {
        for i in 0..d {
            for j in i + 1..d {
                let vij = rows.iter().map(|&r| ba[i][r] * o.ab[j][r] - o.a[r] * o.b[r]).sum::<f64>() / n / v;
                s2.push(vij - s1[i] - s1[j]);
            }
        }
    }
    (s1, st, s2)
}

/// The outputs standardised as SALib does: (Y − mean)/sd over every value
/// (sd of the population); left as they are when they are all equal.
pub fn standardised(o: &Outputs) -> Outputs {
    let all: Vec<f64> =
        o.a.iter().chain(&o.b).chain(o.ab.iter().flatten()).chain(o.ba.iter().flatten().flatten()).copied().collect();
    if all.is_empty() {
        return o.clone();
    }
    let n = all.len() as f64;
    let mean = all.iter().sum::<f64>() / n;
    let sd = (all.iter().map(|y| (y - mean) * (y - mean)).sum::<f64>() / n).sqrt();
    if !(sd > 0.0) {
        return o.clone();
    }
    let f = |v: &Vec<f64>| v.iter().map(|y| (y - mean) / sd).collect::<Vec<f64>>();
    Outputs {
        a: f(&o.a),
        b: f(&o.b),
        ab: o.ab.iter().map(f).collect(),
        ba: o.ba.as_ref().map(|ba| ba.iter().map(f).collect()),
    }
}

/// Sobol' indices and their bootstrap confidence half-widths
/// (z · standard deviation of the resampled estimates, as SALib reports),
/// from the outputs standardised as SALib does ([`standardised`]).
pub fn indices(o: &Outputs, boot: Bootstrap) -> Indices {
    let o = &standardised(o);
    let n = o.a.len();
    let all: Vec<usize> = (0..n).collect();
    let (s1, st, s2) = estimate(o, &all);
    let d = s1.len();
    let mut rng = ChaCha8Rng::seed_from_u64(boot.seed);
    let mut b1 = (0..d).map(|_| Vec::with_capacity(boot.resamples)).collect::<Vec<_>>();
    let mut bt = (0..d).map(|_| Vec::with_capacity(boot.resamples)).collect::<Vec<_>>();
    let mut b2 = (0..s2.len()).map(|_| Vec::with_capacity(boot.resamples)).collect::<Vec<_>>();
    let mut rows = vec![0usize; n];
    if n > 0 {
        for _ in 0..boot.resamples {
            rows.iter_mut().for_each(|r| *r = rng.random_range(0..n));
            let (r1, rt, r2) = estimate(o, &rows);
            for i in 0..d {
                b1[i].push(r1[i]);
                bt[i].push(rt[i]);
            }
            for (k, x) in r2.into_iter().enumerate() {
                b2[k].push(x);
            }
        }
    }
    let z = z_value(boot.confidence);
    let conf = |xs: &[f64]| z * sd(xs);
    let mut pairs = Vec::new();
    let mut k = 0;
    for i in 0..d {
        for j in i + 1..d {
            if let Some(x) = s2.get(k) {
                pairs.push((i, j, *x, conf(&b2[k])));
            }
            k += 1;
        }
    }
    Indices {
        s1_conf: b1.iter().map(|x| conf(x)).collect(),
        st_conf: bt.iter().map(|x| conf(x)).collect(),
        s1,
        st,
        s2: pairs,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::design::{generate, Kind, Role, Settings};

    /// Evaluates `f` on a Saltelli design over [lo, hi]^d.
    fn run(f: impl Fn(&[f64]) -> f64, d: usize, n: u32, lo: f64, hi: f64, second_order: bool) -> Outputs {
        let design =
            generate(&Settings { kind: Kind::Saltelli { second_order }, n, dims: d, seed: 3, scramble: true }).unwrap();
        let mut o = Outputs {
            a: vec![0.0; n as usize],
            b: vec![0.0; n as usize],
            ab: vec![vec![0.0; n as usize]; d],
            ba: second_order.then(|| vec![vec![0.0; n as usize]; d]),
        };
        for r in 0..design.rows() {
            let x: Vec<f64> = design.row(r).iter().map(|u| lo + u * (hi - lo)).collect();
            let y = f(&x);
            let j = design.base[r] as usize;
            match design.roles[r] {
                Role::A => o.a[j] = y,
                Role::B => o.b[j] = y,
                Role::AB(i) => o.ab[i][j] = y,
                Role::BA(i) => o.ba.as_mut().unwrap()[i][j] = y,
                _ => unreachable!(),
            }
        }
        o
    }

    const BOOT: Bootstrap = Bootstrap { resamples: 200, confidence: 0.95, seed: 1 };

    #[test]
    fn ishigami_indices() {
        let (a, b) = (7.0, 0.1);
        let f = |x: &[f64]| x[0].sin() + a * x[1].sin().powi(2) + b * x[2].powi(4) * x[0].sin();
        let pi = std::f64::consts::PI;
        let o = run(f, 3, 1 << 14, -pi, pi, true);
        let r = indices(&o, BOOT);
        let (s1, st) = ([0.3139, 0.4424, 0.0], [0.5576, 0.4424, 0.2437]);
        for i in 0..3 {
            assert!((r.s1[i] - s1[i]).abs() < 0.02, "S1[{i}] = {} vs {}", r.s1[i], s1[i]);
            assert!((r.st[i] - st[i]).abs() < 0.02, "ST[{i}] = {} vs {}", r.st[i], st[i]);
            assert!(r.s1_conf[i] > 0.0 && r.s1_conf[i] < 0.05, "S1_conf[{i}] = {}", r.s1_conf[i]);
            // The analytic value lies within a few half-widths.
            assert!((r.st[i] - st[i]).abs() < 3.0 * r.st_conf[i] + 1e-3);
        }
        // Only x1 and x3 interact: S13 = ST1 − S1 = 0.2437, the others 0.
        let s2 = |i, j| r.s2.iter().find(|p| p.0 == i && p.1 == j).unwrap().2;
        assert!((s2(0, 2) - 0.2437).abs() < 0.03, "S13 = {}", s2(0, 2));
        assert!(s2(0, 1).abs() < 0.03 && s2(1, 2).abs() < 0.03);
    }

    #[test]
    fn linear_model_indices() {
        // y = Σ c_i x_i with independent uniform x_i: S1_i = ST_i = c_i² / Σ c².
        let c = [1.0, 2.0, 0.5, 0.0];
        let total: f64 = c.iter().map(|x| x * x).sum();
        let o = run(|x| x.iter().zip(&c).map(|(x, c)| x * c).sum(), 4, 1 << 12, 0.0, 1.0, false);
        let r = indices(&o, BOOT);
        for (i, ci) in c.iter().enumerate() {
            let want = ci * ci / total;
            assert!((r.s1[i] - want).abs() < 0.01, "S1[{i}] = {} vs {want}", r.s1[i]);
            assert!((r.st[i] - want).abs() < 0.01, "ST[{i}] = {} vs {want}", r.st[i]);
        }
        // A parameter without effect has exactly zero indices and spread.
        assert_eq!((r.s1[3], r.st[3], r.st_conf[3]), (0.0, 0.0, 0.0));
        assert!(r.s2.is_empty());
    }
}
