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

use super::{Interpolant, StateVec, Stepper, System, MAX_STAGES};

/// Most shared components a group state may have.
pub const MAX_SHARED: usize = 8;

#[derive(Debug, Clone)]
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

    /// Changes the number of lanes, keeping the allocation (values unset:
    /// the buffer only ever grows, so a subset that shrinks and grows from
    /// step to step is not zero-filled each time).
    pub fn reshape(&mut self, lanes: usize) {
        self.lanes = lanes;
        let need = self.len();
        if self.data.len() < need {
            self.data.resize(need, 0.0);
        }
    }

    /// Components in use: the shared ones and `width` per lane.
    #[inline]
    fn len(&self) -> usize {
        self.shared + self.width * self.lanes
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
        let n = self.len();
        let (sh, rest) = self.data[..n].split_at_mut(self.shared);
        (sh, rest.chunks_exact_mut(self.lanes))
    }
}

impl StateVec for Lanes {
    #[inline]
    fn as_slice(&self) -> &[f64] {
        &self.data[..self.len()]
    }

    /// One bounds test (the buffer may be longer than the components in
    /// use; `i` is one of them).
    #[inline]
    fn at(&self, i: usize) -> f64 {
        debug_assert!(i < self.len());
        self.data[i]
    }

    #[inline]
    fn as_mut_slice(&mut self) -> &mut [f64] {
        let n = self.len();
        &mut self.data[..n]
    }

    fn max_over_cases_ranked(
        a: &Self,
        b: &Self,
        s: &Self,
        rank: impl Fn(f64, f64) -> f64,
        mut f: impl FnMut(f64, f64, usize) -> f64,
    ) -> f64 {
        let n = a.shared + a.width;
        let mut best: Option<(f64, f64, f64)> = None;
        let mut nan = false;
        a.fold_sums(b, s, |sa, sb| {
            // The rank, its largest value and NaN test as plain loops (so
            // they vectorise), then the first lane with that rank.
            let m = sa.len();
            let mut r = [0.0; BLOCK];
            ranks(sa, sb, &rank, &mut r[..m]);
            let r = &r[..m];
            nan |= r.iter().fold(false, |acc, x| acc | x.is_nan());
            let top = r.iter().fold(f64::NEG_INFINITY, |acc, &x| if x > acc { x } else { acc });
            if best.is_none_or(|(b, _, _)| top > b) {
                if let Some(i) = r.iter().position(|&x| x == top) {
                    best = Some((top, sa[i], sb[i]));
                }
            }
        });
        if nan {
            return f64::NAN;
        }
        let (_, x, y) = best.expect("a group has at least one lane");
        f(x, y, n)
    }

    fn max_over_cases(a: &Self, b: &Self, s: &Self, mut f: impl FnMut(f64, f64, usize) -> f64) -> f64 {
        let n = a.shared + a.width;
        let mut best = f64::NEG_INFINITY;
        let mut nan = false;
        a.fold_sums(b, s, |sa, sb| {
            // The fold as a plain loop (so it vectorises), then the largest.
            let mut v = [0.0; BLOCK];
            for ((v, &x), &y) in v.iter_mut().zip(sa).zip(sb) {
                *v = f(x, y, n);
            }
            for &v in &v[..sa.len()] {
                if v.is_nan() {
                    nan = true;
                } else if v > best {
                    best = v;
                }
            }
        });
        if nan {
            f64::NAN
        } else {
            best
        }
    }
}

/// Lanes per block of the error sums.
const BLOCK: usize = 64;

impl Lanes {
    /// Each lane's `Σ (a_i/s_i)²` and `Σ (b_i/s_i)²` over its own components
    /// then the shared ones (its canonical order), handed to `each` in
    /// blocks of lanes.
    fn fold_sums(&self, b: &Lanes, s: &Lanes, mut each: impl FnMut(&[f64], &[f64])) {
        let a = self;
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
        let (mut sa, mut sb) = ([0.0; BLOCK], [0.0; BLOCK]);
        let mut first = 0;
        while first < a.lanes {
            let m = BLOCK.min(a.lanes - first);
            let (sa, sb) = (&mut sa[..m], &mut sb[..m]);
            sa.fill(0.0);
            sb.fill(0.0);
            for j in 0..a.width {
                let r = a.index(j, first)..a.index(j, first) + m;
                sum_squares(sa, sb, &a.data[r.clone()], &b.data[r.clone()], &s.data[r]);
            }
            add_shared(sa, sb, &ta[..sh], &tb[..sh]);
            each(sa, sb);
            first += m;
        }
    }
}

/// `r = rank(sa, sb)`, elementwise (compiled for AVX-512 and AVX2 like the
/// other kernels: the rank's division per lane is most of the error norm).
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2+fma"))]
fn ranks<R: Fn(f64, f64) -> f64>(sa: &[f64], sb: &[f64], rank: &R, r: &mut [f64]) {
    let n = r.len();
    let (sa, sb) = (&sa[..n], &sb[..n]);
    for i in 0..n {
        r[i] = rank(sa[i], sb[i]);
    }
}

/// `sa += ta[i]`, `sb += tb[i]` for i in order: every lane adds the shared
/// terms after its own, one at a time (its canonical order).
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2+fma"))]
fn add_shared(sa: &mut [f64], sb: &mut [f64], ta: &[f64], tb: &[f64]) {
    let n = sa.len();
    let sb = &mut sb[..n];
    for (&a, &b) in ta.iter().zip(tb) {
        for j in 0..n {
            sa[j] += a;
            sb[j] += b;
        }
    }
}

/// `sa += (a/s)²`, `sb += (b/s)²`, elementwise.
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2+fma"))]
fn sum_squares(sa: &mut [f64], sb: &mut [f64], a: &[f64], b: &[f64], s: &[f64]) {
    let n = sa.len();
    let (sb, a, b, s) = (&mut sb[..n], &a[..n], &b[..n], &s[..n]);
    for i in 0..n {
        let x = a[i] / s[i];
        let y = b[i] / s[i];
        sa[i] += x * x;
        sb[i] += y * y;
    }
}

/// A right-hand side of a group that can also be evaluated for some of its
/// lanes alone.
pub trait LaneSystem: System<Lanes> {
    /// `dy` for the state `y` of group lanes `lanes` (lane `i` of `y` and
    /// `dy` is group lane `lanes[i]`; the shared components are the group's).
    fn rhs_lanes(&mut self, t: f64, y: &Lanes, lanes: &[usize], dy: &mut Lanes);
}

/// `dst` = the shared components of `src` and its lanes `lanes`.
///
/// # Safety
/// Every lane of `lanes` is below `src.lanes()`.
unsafe fn gather(src: &Lanes, lanes: &[usize], dst: &mut Lanes) {
    dst.reshape(lanes.len());
    dst.shared_mut().copy_from_slice(src.shared());
    for j in 0..src.width {
        // SAFETY: the caller's promise; `src.comp(j)` has `src.lanes()` values.
        unsafe { gather_kernel(dst.comp_mut(j), src.comp(j), lanes) };
    }
}

/// `dst[i] = src[lanes[i]]` (vectorised into gathers where the target has
/// them).
///
/// # Safety
/// Every lane of `lanes` is below `src.len()`.
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2+fma"))]
unsafe fn gather_kernel(dst: &mut [f64], src: &[f64], lanes: &[usize]) {
    for (d, &l) in dst.iter_mut().zip(lanes) {
        // SAFETY: the caller's promise.
        *d = unsafe { *src.get_unchecked(l) };
    }
}

/// Dense output of the last step for some lanes of a group only: the lanes
/// whose observers need it. Their stages are gathered into a compact group
/// state and the dense-output construction of the stepper runs on it, so
/// each lane's interpolant is exactly what the whole group's would give.
pub struct SubsetDense {
    lanes: Vec<usize>,
    k: Vec<Lanes>,
    y_old: Lanes,
    y: Lanes,
    yi: Lanes,
    dense: Interpolant<Lanes>,
}

impl SubsetDense {
    /// Buffers for subsets of groups shaped like `template`.
    pub fn new(template: &Lanes) -> SubsetDense {
        SubsetDense {
            lanes: Vec::new(),
            k: (0..MAX_STAGES).map(|_| template.clone()).collect(),
            y_old: template.clone(),
            y: template.clone(),
            yi: template.clone(),
            dense: Interpolant::new(template),
        }
    }

    /// Builds the dense output of `rk`'s last accepted step for group lanes
    /// `lanes` (increasing); returns the right-hand-side evaluations made.
    pub fn compute<F: LaneSystem>(&mut self, rk: &Stepper<Lanes>, f: &mut F, lanes: &[usize]) -> u64 {
        let (step, k, y_old, y) = rk.last_step();
        self.lanes.clear();
        self.lanes.extend_from_slice(lanes);
        let s = step.tab.stages();
        let n = y.lanes();
        assert!(lanes.iter().all(|&l| l < n), "the lanes of a subset are lanes of the group");
        for (i, (dst, src)) in self.k.iter_mut().zip(&k[..s]).enumerate() {
            // A stage the dense output never reads is left unset (every
            // combination skips a zero weight without reading its stage).
            if step.tab.dense_reads(i) {
                // SAFETY: every lane is below `n` (checked above), and every
                // stage has the group's lanes.
                unsafe { gather(src, lanes, dst) };
            } else {
                dst.reshape(lanes.len());
            }
        }
        for dst in &mut self.k[s..] {
            dst.reshape(lanes.len());
        }
        // SAFETY: as above.
        unsafe {
            gather(y_old, lanes, &mut self.y_old);
            gather(y, lanes, &mut self.y);
        }
        self.yi.reshape(lanes.len());
        self.dense.reshape(lanes.len());
        let mut sub = Subset { f, lanes: &self.lanes };
        step.build_dense(&mut self.k, &self.y_old, &self.y, &mut self.yi, &mut self.dense, &mut sub);
        step.tab.dense.extra_c.len() as u64
    }

    /// The group lanes of the interpolant, in its lane order.
    pub fn lanes(&self) -> &[usize] {
        &self.lanes
    }

    pub fn interpolant(&self) -> &Interpolant<Lanes> {
        &self.dense
    }
}

/// A [`LaneSystem`] restricted to some lanes, as a system of its own.
struct Subset<'a, F> {
    f: &'a mut F,
    lanes: &'a [usize],
}

impl<F: LaneSystem> System<Lanes> for Subset<'_, F> {
    fn rhs(&mut self, t: f64, y: &Lanes, dy: &mut Lanes) {
        self.f.rhs_lanes(t, y, self.lanes, dy);
    }
}
