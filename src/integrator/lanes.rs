//! [`Lanes`]: the state of a group of cases that share some components and
//! step together, stored as structure of arrays.
//!
//! Layout: the `shared` components first, then for each of the `width`
//! per-case components its value in every lane (`lanes` values in a row).
//! Every stage combination is then one pass over contiguous memory, which
//! the compiler vectorises. Case `l` consists of its own `width` components
//! followed by the shared ones: that is the order its error norm sums in,
//! so a group of one lane is tested exactly like a single state laid out as
//! `[lane components, shared components]`.

use super::StateVec;

/// Most shared components a group state may have.
pub const MAX_SHARED: usize = 8;

#[derive(Debug, Clone, PartialEq)]
pub struct Lanes {
    shared: usize,
    width: usize,
    lanes: usize,
    data: Vec<f64>,
}

impl Lanes {
    pub fn zeros(shared: usize, width: usize, lanes: usize) -> Lanes {
        assert!(shared <= MAX_SHARED, "at most {MAX_SHARED} shared components");
        assert!(lanes >= 1, "a group has at least one lane");
        Lanes { shared, width, lanes, data: vec![0.0; shared + width * lanes] }
    }

    pub fn lanes(&self) -> usize {
        self.lanes
    }

    pub fn width(&self) -> usize {
        self.width
    }

    pub fn shared_len(&self) -> usize {
        self.shared
    }

    pub fn shared(&self) -> &[f64] {
        &self.data[..self.shared]
    }

    pub fn shared_mut(&mut self) -> &mut [f64] {
        &mut self.data[..self.shared]
    }

    /// Flat index of per-case component `j` of lane `l`.
    #[inline]
    pub fn index(&self, j: usize, l: usize) -> usize {
        self.shared + j * self.lanes + l
    }

    /// Flat index range of per-case component `j` over all lanes.
    #[inline]
    pub fn range(&self, j: usize) -> std::ops::Range<usize> {
        let a = self.shared + j * self.lanes;
        a..a + self.lanes
    }

    /// Per-case component `j` of every lane.
    #[inline]
    pub fn comp(&self, j: usize) -> &[f64] {
        &self.data[self.range(j)]
    }

    #[inline]
    pub fn comp_mut(&mut self, j: usize) -> &mut [f64] {
        let r = self.range(j);
        &mut self.data[r]
    }

    /// The shared components and the per-case component arrays, split for
    /// writing a right-hand side.
    #[inline]
    pub fn split_mut(&mut self) -> (&mut [f64], std::slice::ChunksExactMut<'_, f64>) {
        let (sh, rest) = self.data.split_at_mut(self.shared);
        (sh, rest.chunks_exact_mut(self.lanes))
    }
}

impl StateVec for Lanes {
    #[inline]
    fn as_slice(&self) -> &[f64] {
        &self.data
    }

    #[inline]
    fn as_mut_slice(&mut self) -> &mut [f64] {
        &mut self.data
    }

    fn max_over_cases(a: &Self, b: &Self, s: &Self, mut f: impl FnMut(f64, f64, usize) -> f64) -> f64 {
        let sh = a.shared;
        // The shared terms are the same for every lane: square them once.
        let mut ta = [0.0; MAX_SHARED];
        let mut tb = [0.0; MAX_SHARED];
        for i in 0..sh {
            let x = a.data[i] / s.data[i];
            let y = b.data[i] / s.data[i];
            ta[i] = x * x;
            tb[i] = y * y;
        }
        let n = sh + a.width;
        let mut best = f64::NEG_INFINITY;
        for l in 0..a.lanes {
            let (mut sa, mut sb) = (0.0, 0.0);
            for j in 0..a.width {
                let i = a.index(j, l);
                let x = a.data[i] / s.data[i];
                let y = b.data[i] / s.data[i];
                sa += x * x;
                sb += y * y;
            }
            for i in 0..sh {
                sa += ta[i];
                sb += tb[i];
            }
            let v = f(sa, sb, n);
            if v.is_nan() {
                return v;
            }
            if v > best {
                best = v;
            }
        }
        best
    }
}
