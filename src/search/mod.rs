//! Searches over a vector of parameters that know nothing of guns: bounded
//! weighted least squares (Levenberg-Marquardt from several starts, the
//! covariance of its optimum, identifiability, profile likelihood) and
//! derivative-free minimisation under bounds and inequality constraints
//! (COBYLA from several starts). Each takes a function of a vector; the
//! layers above the runner (`fit`, `optimize`) turn a file into one.
//!
//! Parameters are searched in internal coordinates ([`coords`]): the log of
//! a log-scaled parameter, and bounds by a smooth transform, as MINUIT and
//! lmfit do, so the unconstrained methods never step outside the box.

pub mod constrained;
pub mod coords;
pub mod least_squares;

/// Evaluates `f` at each point on the current rayon pool, results in order.
pub fn evaluate_all<T: Send>(points: &[Vec<f64>], f: &(dyn Fn(&[f64]) -> T + Sync)) -> Vec<T> {
    use rayon::prelude::*;
    points.par_iter().map(|x| f(x)).collect()
}

/// Sobol' points of `dims` dimensions in the unit cube, seeded (a linear
/// matrix scramble and digital shift), starting after the scrambled origin.
pub fn sobol_points(dims: usize, count: usize, seed: u64) -> Vec<Vec<f64>> {
    use rand::SeedableRng;
    if dims == 0 || count == 0 {
        return vec![Vec::new(); count];
    }
    let mut rng = rand::rngs::ChaCha8Rng::seed_from_u64(seed);
    let seq = crate::design::sobol::Sequence::scrambled(dims, &mut rng).expect("a Sobol' sequence of that many dims");
    let flat = seq.points(1, count);
    flat.chunks(dims).map(<[f64]>::to_vec).collect()
}
