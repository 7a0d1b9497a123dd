//! Sobol' points from the Joe–Kuo direction numbers (`new-joe-kuo-6`, as
//! shipped by the `sobol` crate), in Gray-code order like the reference
//! generator, optionally scrambled by a seeded linear matrix scramble and
//! digital shift (Matoušek's LMS, as SciPy's `qmc.Sobol` does).

use rand::{Rng, RngExt};
use sobol::params::JoeKuoD6;
use sobol::Sobol;

/// Bits per coordinate: every point is exact in an f64.
const BITS: usize = 53;

/// Most dimensions one sequence may have (the Joe–Kuo table shipped).
pub const MAX_DIMS: usize = 1000;

/// A Sobol' sequence of `dims` dimensions.
pub struct Sequence {
    /// Direction numbers per dimension, top-aligned in a u64 (bit 63 is 1/2).
    dirs: Vec<Vec<u64>>,
    /// Digital shift per dimension (0 unscrambled).
    shift: Vec<u64>,
}

impl Sequence {
    /// The plain Joe–Kuo sequence; its point 0 is the origin.
    pub fn plain(dims: usize) -> Result<Sequence, String> {
        if dims == 0 || dims > MAX_DIMS {
            return Err(format!("a Sobol' sequence has 1 to {MAX_DIMS} dimensions, not {dims}"));
        }
        let params = if dims <= 100 { JoeKuoD6::minimal() } else { JoeKuoD6::standard() };
        let dirs = Sobol::<f64>::init_direction_vals::<u32>(dims, BITS, &params);
        Ok(Sequence { dirs, shift: vec![0; dims] })
    }

    /// The sequence with a linear matrix scramble and a digital shift drawn
    /// from `rng`: each dimension's direction numbers are multiplied by a
    /// random lower-triangular binary matrix with unit diagonal (which keeps
    /// the (t, s) net property), then every point is XOR-ed with a random shift.
    pub fn scrambled(dims: usize, rng: &mut impl Rng) -> Result<Sequence, String> {
        let mut s = Sequence::plain(dims)?;
        for d in 0..dims {
            // Row i of the matrix as a mask over the top-aligned digits: digit
            // i (weight 2^-(i+1), bit 63 - i) of the result is the parity of
            // the input's digits j ≤ i selected by the row.
            let rows: Vec<u64> = (0..BITS)
                .map(|i| {
                    let below = if i == 0 { 0 } else { rng.random::<u64>() & !(u64::MAX >> i) };
                    below | (1u64 << (63 - i))
                })
                .collect();
            for v in &mut s.dirs[d] {
                let mut out = 0u64;
                for (i, row) in rows.iter().enumerate() {
                    out |= u64::from((*v & row).count_ones() & 1) << (63 - i);
                }
                *v = out;
            }
            s.shift[d] = rng.random::<u64>() & !(u64::MAX >> BITS);
        }
        Ok(s)
    }

    pub fn dims(&self) -> usize {
        self.dirs.len()
    }

    /// Points `start .. start + count`, row-major (`count × dims`).
    pub fn points(&self, start: u64, count: usize) -> Vec<f64> {
        let dims = self.dims();
        let mut out = Vec::with_capacity(count * dims);
        // Point i is the XOR of the direction numbers selected by the Gray
        // code of i; from there each next point flips one direction.
        let gray = start ^ (start >> 1);
        let mut x: Vec<u64> = (0..dims)
            .map(|d| {
                let mut acc = self.shift[d];
                for (b, v) in self.dirs[d].iter().enumerate() {
                    if gray >> b & 1 == 1 {
                        acc ^= v;
                    }
                }
                acc
            })
            .collect();
        for k in 0..count as u64 {
            out.extend(x.iter().map(|&v| to_unit(v)));
            let c = (start + k + 1).trailing_zeros() as usize;
            for (x, dirs) in x.iter_mut().zip(&self.dirs) {
                *x ^= dirs[c];
            }
        }
        out
    }
}

fn to_unit(v: u64) -> f64 {
    (v >> (64 - BITS)) as f64 / (1u64 << BITS) as f64
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn first_points_are_the_joe_kuo_sequence() {
        // SciPy's qmc.Sobol(d=3, scramble=False) points 0..7.
        let want = [
            [0.0, 0.0, 0.0],
            [0.5, 0.5, 0.5],
            [0.75, 0.25, 0.25],
            [0.25, 0.75, 0.75],
            [0.375, 0.375, 0.625],
            [0.875, 0.875, 0.125],
            [0.625, 0.125, 0.875],
            [0.125, 0.625, 0.375],
        ];
        let s = Sequence::plain(3).unwrap();
        let p = s.points(0, 8);
        for (i, w) in want.iter().enumerate() {
            assert_eq!(&p[3 * i..3 * i + 3], w, "point {i}");
        }
        // Starting in the middle gives the same points.
        assert_eq!(s.points(5, 3), p[15..24].to_vec());
    }

    #[test]
    fn scrambled_points_stay_balanced() {
        let mut rng = rand::rngs::ChaCha8Rng::seed_from_u64(1);
        let s = Sequence::scrambled(5, &mut rng).unwrap();
        let n = 64;
        let p = s.points(0, n);
        // A (0, m, 1)-net in each dimension: one point in each of n strata.
        for d in 0..5 {
            let mut seen = vec![false; n];
            for i in 0..n {
                let k = (p[i * 5 + d] * n as f64) as usize;
                assert!(!seen[k], "dimension {d}: stratum {k} twice");
                seen[k] = true;
            }
        }
        assert_ne!(p[..5], Sequence::plain(5).unwrap().points(0, 1)[..]);
    }
}
