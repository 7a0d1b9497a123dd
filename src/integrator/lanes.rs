//! [`Lanes`]: the state of a group of cases that share some components and
//! step together, stored as structure of arrays.
//!
//! Layout: the `shared` components first, then for each of the `width`
//! per-case components its value in every lane (`lanes` values in a row).
//! The shared block and every row start on a 64-byte line and are padded
//! to whole lines (with zeros when made). Every stage combination is then
//! one pass over contiguous memory, which the compiler vectorises, and no
//! AVX-512 load straddles two lines (measured: 12 % off a batched solve).
//! Case `l` consists of its own `width` components followed by the shared
//! ones: that is the order its error norm sums in,
//! so a group of one lane is tested exactly like a single state laid out as
//! `[lane components, shared components]`.

use super::{combine_n_slices, recip, Interpolant, StateVec, Stepper, System, MAX_STAGES};

/// Most shared components a group state may have.
pub const MAX_SHARED: usize = 8;

/// Values per 64-byte line: the shared block and every per-case row start
/// on a line boundary and take whole lines (zero-padded), so the vector
/// kernels' AVX-512 loads never straddle two cache lines.
const LINE: usize = 8;

pub struct Lanes {
    shared: usize,
    width: usize,
    lanes: usize,
    /// Values per per-case row: `lanes` rounded up to whole lines.
    stride: usize,
    data: LineVec,
}

impl std::fmt::Debug for Lanes {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Lanes")
            .field("shared", &self.shared())
            .field("width", &self.width)
            .field("lanes", &self.lanes)
            .finish_non_exhaustive()
    }
}

/// Index of the first 64-byte boundary in `data` (within one line).
fn line_offset(data: &[f64]) -> usize {
    let misalign = data.as_ptr() as usize % (LINE * 8);
    ((LINE * 8 - misalign) % (LINE * 8)) / 8
}

/// A growable array of f64 whose first value sits on a 64-byte line: the
/// storage of [`Lanes`], and of per-lane constants read beside its rows by
/// the same kernels.
#[derive(Default)]
pub struct LineVec {
    data: Vec<f64>,
    off: usize,
    len: usize,
}

impl LineVec {
    pub fn new() -> LineVec {
        LineVec::default()
    }

    /// Empty, with room for `n` values (so pushing them never reallocates).
    pub fn with_capacity(n: usize) -> LineVec {
        LineVec::aligned(n, &[])
    }

    /// `n` zeros.
    pub fn zeros(n: usize) -> LineVec {
        let mut v = LineVec::with_capacity(n);
        v.resize(n, 0.0);
        v
    }

    /// A new buffer aligned on a line, with room for `n` values, holding
    /// `values`. Only what is written is initialised: `data` holds the
    /// alignment's padding and `values`, and grows (zero-filled) into its
    /// capacity as values are needed.
    fn aligned(n: usize, values: &[f64]) -> LineVec {
        let mut data = Vec::with_capacity(n.max(values.len()) + LINE - 1);
        let off = line_offset(&data);
        data.resize(off, 0.0);
        data.extend_from_slice(values);
        LineVec { data, off, len: values.len() }
    }

    /// Room for `n` values, the first `len` kept and any others that the
    /// buffer holds; values it never held are zero.
    fn reserve(&mut self, n: usize) {
        let need = self.off + n;
        if need <= self.data.len() {
            return;
        }
        if need > self.data.capacity() {
            self.grow(n);
        }
        self.data.resize(self.off + n, 0.0);
    }

    /// Moves the values to a new aligned buffer with room for `n`.
    fn grow(&mut self, n: usize) {
        let mut grown = LineVec::aligned(n, &self.data[self.off..self.off + self.len]);
        grown.len = self.len;
        *self = grown;
    }

    #[inline]
    pub fn push(&mut self, x: f64) {
        let i = self.off + self.len;
        if i < self.data.len() {
            self.data[i] = x;
        } else {
            if i == self.data.capacity() {
                self.grow(self.len + 1 + self.len.max(LINE));
            }
            self.data.push(x);
        }
        self.len += 1;
    }

    /// Sets the length to `n`, new values `x` (the allocation only grows).
    pub fn resize(&mut self, n: usize, x: f64) {
        let old = self.len.min(n);
        self.set_len(n);
        self.data[self.off + old..self.off + n].fill(x);
    }

    /// Value `i` with one bounds test (of the buffer; `i` must be below the
    /// length, which is checked in debug builds).
    #[inline]
    fn at(&self, i: usize) -> f64 {
        debug_assert!(i < self.len);
        self.data[self.off + i]
    }

    /// Sets the length to `n` without setting values: those past the old
    /// length are what the buffer holds there (zeros where it is new).
    fn set_len(&mut self, n: usize) {
        self.reserve(n);
        self.len = n;
    }
}

impl std::ops::Deref for LineVec {
    type Target = [f64];
    #[inline]
    fn deref(&self) -> &[f64] {
        &self.data[self.off..self.off + self.len]
    }
}

impl std::ops::DerefMut for LineVec {
    #[inline]
    fn deref_mut(&mut self) -> &mut [f64] {
        &mut self.data[self.off..self.off + self.len]
    }
}

impl AsRef<[f64]> for LineVec {
    fn as_ref(&self) -> &[f64] {
        self
    }
}

impl Clone for LineVec {
    /// Copied once into a new aligned buffer (not zeroed first).
    fn clone(&self) -> LineVec {
        LineVec::aligned(self.len, self)
    }

    fn clone_from(&mut self, src: &LineVec) {
        self.set_len(src.len);
        self.copy_from_slice(src);
    }
}

impl std::fmt::Debug for LineVec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_list().entries(self.iter()).finish()
    }
}

impl Clone for Lanes {
    fn clone(&self) -> Lanes {
        Lanes { data: self.data.clone(), ..*self }
    }

    fn clone_from(&mut self, src: &Lanes) {
        (self.shared, self.width, self.lanes, self.stride) = (src.shared, src.width, src.lanes, src.stride);
        self.data.clone_from(&src.data);
    }
}

impl Lanes {
    pub fn zeros(shared: usize, width: usize, lanes: usize) -> Lanes {
        assert!(shared <= MAX_SHARED, "at most {MAX_SHARED} shared components");
        assert!(lanes >= 1, "a group has at least one lane");
        let mut y = Lanes { shared, width, lanes: 0, stride: 0, data: LineVec::new() };
        y.reshape(lanes);
        y
    }

    pub fn lanes(&self) -> usize {
        self.lanes
    }

    /// Changes the number of lanes, keeping the allocation: the buffer
    /// only ever grows, so a subset that shrinks and grows from step to step
    /// is not refilled each time. Every value is left unset, the padding
    /// too, which is therefore no longer zero: only the elementwise kernels
    /// touch padding, and what they write there is never read. (A
    /// stepper's own states, whose every value its finiteness test reads,
    /// are made by [`Lanes::zeros`] and never reshaped.)
    pub fn reshape(&mut self, lanes: usize) {
        self.lanes = lanes;
        self.stride = lanes.div_ceil(LINE) * LINE;
        self.data.set_len(self.len());
    }

    /// Values in use: the shared block and `width` rows of `stride`.
    #[inline]
    fn len(&self) -> usize {
        MAX_SHARED + self.width * self.stride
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
        MAX_SHARED + j * self.stride + l
    }

    /// Flat index range of per-case component `j` over all lanes.
    #[inline]
    pub fn range(&self, j: usize) -> std::ops::Range<usize> {
        let a = MAX_SHARED + j * self.stride;
        a..a + self.lanes
    }

    /// Per-case component `j` of every lane.
    #[inline]
    pub fn comp(&self, j: usize) -> &[f64] {
        &self.as_slice()[self.range(j)]
    }

    #[inline]
    pub fn comp_mut(&mut self, j: usize) -> &mut [f64] {
        let r = self.range(j);
        &mut self.as_mut_slice()[r]
    }

    /// The shared components and the per-case component arrays (each of
    /// `lanes()` values), split for writing a right-hand side.
    #[inline]
    pub fn split_mut(&mut self) -> (&mut [f64], impl Iterator<Item = &mut [f64]>) {
        let (sh, lanes, stride) = (self.shared, self.lanes, self.stride);
        let (head, rest) = self.as_mut_slice().split_at_mut(MAX_SHARED);
        (&mut head[..sh], rest.chunks_exact_mut(stride).map(move |r| &mut r[..lanes]))
    }
}

impl StateVec for Lanes {
    /// Padding included (see [`Lanes::reshape`]).
    #[inline]
    fn as_slice(&self) -> &[f64] {
        &self.data
    }

    /// One pass over the stages for all the outputs (see
    /// `combine_n_slices` in the integrator).
    #[inline]
    fn combine_n<const M: usize>(
        outs: [&mut Self; M],
        bases: [Option<&[f64]>; M],
        ks: &[Self],
        weights: [&[f64]; M],
        scales: [f64; M],
    ) {
        combine_n_slices(outs, bases, ks, weights, scales)
    }

    #[inline]
    fn at(&self, i: usize) -> f64 {
        self.data.at(i)
    }

    #[inline]
    fn as_mut_slice(&mut self) -> &mut [f64] {
        &mut self.data
    }

    fn max_over_cases_ranked(
        a: &Self,
        b: &Self,
        w: &Self,
        rank: impl Fn(f64, f64) -> (f64, f64),
        mut f: impl FnMut(f64, f64, usize) -> f64,
    ) -> f64 {
        let n = a.shared + a.width;
        let mut best: Option<(f64, f64, f64)> = None;
        let mut nan = false;
        // One scratch row for every block (each block writes what it reads).
        let mut r = [0.0; BLOCK];
        a.fold_sums(b, w, |sa, sb| {
            // The rank, its largest value and NaN test as plain loops (so
            // they vectorise), then the first lane with that rank.
            let m = sa.len();
            let (top, block_nan) = ranks(sa, sb, &rank, &mut r[..m]);
            let r = &r[..m];
            nan |= block_nan;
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

    fn max_over_cases(a: &Self, b: &Self, w: &Self, mut f: impl FnMut(f64, f64, usize) -> f64) -> f64 {
        let n = a.shared + a.width;
        let mut best = f64::NEG_INFINITY;
        let mut nan = false;
        a.fold_sums(b, w, |sa, sb| {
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
    /// Each lane's `Σ (a_i·w_i)²` and `Σ (b_i·w_i)²` over its own components
    /// then the shared ones (its canonical order), handed to `each` in
    /// blocks of lanes.
    fn fold_sums(&self, b: &Lanes, w: &Lanes, mut each: impl FnMut(&[f64], &[f64])) {
        let a = self;
        let sh = a.shared;
        // The shared terms are the same for every lane: square them once.
        let mut t = SharedSquares { a: [0.0; MAX_SHARED], b: [0.0; MAX_SHARED], n: sh };
        for i in 0..sh {
            let x = a.at(i) * w.at(i);
            let y = b.at(i) * w.at(i);
            t.a[i] = x * x;
            t.b[i] = y * y;
        }
        let (mut sa, mut sb) = ([0.0; BLOCK], [0.0; BLOCK]);
        let mut first = 0;
        while first < a.lanes {
            let m = BLOCK.min(a.lanes - first);
            let (sa, sb) = (&mut sa[..m], &mut sb[..m]);
            // The first component's squares start the sums (0 + x² is x²
            // to the bit: a square is never −0), the last one's pass adds
            // the shared terms after them, as a separate pass would.
            for j in 0..a.width {
                let r = a.index(j, first)..a.index(j, first) + m;
                let (x, y, z) = (&a.as_slice()[r.clone()], &b.as_slice()[r.clone()], &w.as_slice()[r]);
                match (j == 0, j + 1 == a.width) {
                    (true, true) => sum_squares::<true, true>(sa, sb, x, y, z, &t),
                    (true, false) => sum_squares::<true, false>(sa, sb, x, y, z, &t),
                    (false, true) => sum_squares::<false, true>(sa, sb, x, y, z, &t),
                    (false, false) => sum_squares::<false, false>(sa, sb, x, y, z, &t),
                }
            }
            if a.width == 0 {
                // No own components (no group has none): the shared terms alone.
                for (u, v) in sa.iter_mut().zip(sb.iter_mut()) {
                    (*u, *v) = (0.0, 0.0);
                    for k in 0..sh {
                        *u += t.a[k];
                        *v += t.b[k];
                    }
                }
            }
            each(sa, sb);
            first += m;
        }
    }
}

/// `r = num/den` for `(num, den) = rank(sa, sb)`, elementwise, the quotient
/// as `num · recip(den)` ([`recip`]: the fast reciprocal for every lane in
/// one vectorised pass, then all again with the exact fallback if any lane
/// needs it, which gives the fast lanes the same bits); returns the largest
/// rank and whether any is NaN. The largest is kept in
/// eight running maxima, one per residue of the lane index, so the loop
/// vectorises (a maximum is exact whatever the order; with a NaN the caller
/// discards it; +0 and −0, the only values equal in comparison but not in
/// bits, find the same first lane in the caller's search).
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2+fma"))]
fn ranks<R: Fn(f64, f64) -> (f64, f64)>(sa: &[f64], sb: &[f64], rank: &R, r: &mut [f64]) -> (f64, bool) {
    let n = r.len();
    let (sa, sb) = (&sa[..n], &sb[..n]);
    let mut ok = true;
    for i in 0..n {
        let (num, den) = rank(sa[i], sb[i]);
        ok &= recip::fast_ok(den);
        r[i] = num * recip::recip_fast(den);
    }
    if !ok {
        for i in 0..n {
            let (num, den) = rank(sa[i], sb[i]);
            r[i] = num * recip::recip(den);
        }
    }
    let mut top = [f64::NEG_INFINITY; 8];
    let mut nan = [false; 8];
    let mut rows = r.chunks_exact(8);
    for row in rows.by_ref() {
        for j in 0..8 {
            top[j] = if row[j] > top[j] { row[j] } else { top[j] };
            nan[j] |= row[j].is_nan();
        }
    }
    for (j, &x) in rows.remainder().iter().enumerate() {
        top[j] = if x > top[j] { x } else { top[j] };
        nan[j] |= x.is_nan();
    }
    let max = top.iter().fold(f64::NEG_INFINITY, |acc, &x| if x > acc { x } else { acc });
    (max, nan.iter().any(|&x| x))
}

/// The squared shared terms of the error sums, `a[i]`, `b[i]` for the first
/// `n` slots and +0 in the others.
struct SharedSquares {
    a: [f64; MAX_SHARED],
    b: [f64; MAX_SHARED],
    n: usize,
}

/// `sa += (a·w)²`, `sb += (b·w)²`, elementwise, each a fused multiply-add
/// (`sa = …`, `sb = …` for the `FIRST` component); for the `LAST` one,
/// then the shared terms `t` one at a time, in order (every lane adds them
/// after its own components).
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2+fma"))]
fn sum_squares<const FIRST: bool, const LAST: bool>(
    sa: &mut [f64],
    sb: &mut [f64],
    a: &[f64],
    b: &[f64],
    w: &[f64],
    t: &SharedSquares,
) {
    // The shared count as a constant, so the loop over the shared terms
    // unrolls inside the vectorised one: the model's four, or all the
    // slots (those past `t.n` hold +0, and a sum of squares plus +0 is the
    // same sum to the bit).
    match t.n {
        4 => squares::<FIRST, LAST, 4>(sa, sb, a, b, w, t),
        _ => squares::<FIRST, LAST, MAX_SHARED>(sa, sb, a, b, w, t),
    }
}

/// The loop of [`sum_squares`] with `SH` shared terms.
#[inline(always)]
fn squares<const FIRST: bool, const LAST: bool, const SH: usize>(
    sa: &mut [f64],
    sb: &mut [f64],
    a: &[f64],
    b: &[f64],
    w: &[f64],
    t: &SharedSquares,
) {
    let n = sa.len();
    let (sb, a, b, w) = (&mut sb[..n], &a[..n], &b[..n], &w[..n]);
    for i in 0..n {
        let (x, y) = (a[i] * w[i], b[i] * w[i]);
        let (mut u, mut v) = if FIRST { (x * x, y * y) } else { (x.mul_add(x, sa[i]), y.mul_add(y, sb[i])) };
        if LAST {
            for k in 0..SH {
                u += t.a[k];
                v += t.b[k];
            }
        }
        sa[i] = u;
        sb[i] = v;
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
pub(super) unsafe fn gather_kernel(dst: &mut [f64], src: &[f64], lanes: &[usize]) {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_line_vec_stays_on_a_line_as_it_grows_and_holds_its_values() {
        let on_line = |v: &LineVec| (v.as_ptr() as usize).is_multiple_of(LINE * 8);
        for start in [0, 1, 5, 64] {
            let mut v = LineVec::with_capacity(start);
            for i in 0..1000 {
                v.push(i as f64);
                assert!(on_line(&v), "after {} pushes from capacity {start}", i + 1);
            }
            assert!(v.iter().enumerate().all(|(i, &x)| x == i as f64));
            let c = v.clone();
            assert!(on_line(&c) && *c == *v);
            // Shrunk and grown again: the values it held come back, new
            // ones are zero.
            let mut w = v.clone();
            w.set_len(10);
            w.set_len(1000);
            assert_eq!(*w, *v);
            w.set_len(3000);
            assert!(on_line(&w) && w[..1000] == v[..] && w[1000..].iter().all(|&x| x == 0.0));
            w.resize(5, 7.0);
            w.resize(8, 7.0);
            assert_eq!(*w, [0.0, 1.0, 2.0, 3.0, 4.0, 7.0, 7.0, 7.0]);
        }
    }

    fn aligned(y: &Lanes) -> bool {
        (0..y.width).all(|j| (y.comp(j).as_ptr() as usize).is_multiple_of(64))
            && (y.as_slice().as_ptr() as usize).is_multiple_of(64)
    }

    #[test]
    fn rows_start_on_cache_lines_with_zero_padding_and_stay_aligned_when_reshaped() {
        for lanes in [1, 7, 8, 9, 100, 256] {
            let mut y = Lanes::zeros(4, 2, lanes);
            assert!(aligned(&y), "{lanes} lanes");
            assert!(y.as_slice().iter().all(|&x| x == 0.0));
            assert_eq!(y.as_slice().len(), MAX_SHARED + 2 * lanes.div_ceil(8) * 8);
            for (i, v) in y.as_mut_slice().iter_mut().enumerate() {
                *v = i as f64 + 1.0;
            }
            // A subset shape reuses the buffer, on the same lines.
            let ptr = y.as_slice().as_ptr();
            y.reshape(lanes.div_ceil(2));
            assert!(aligned(&y));
            assert_eq!(y.as_slice().as_ptr(), ptr);
            let n = y.lanes();
            for j in 0..2 {
                assert_eq!(y.comp(j).len(), n);
                assert_eq!(y.range(j).start, MAX_SHARED + j * n.div_ceil(8) * 8);
            }
            let c = y.clone();
            assert!(aligned(&c));
            assert_eq!(c.as_slice(), y.as_slice());
            let mut big = Lanes::zeros(4, 2, 300);
            big.clone_from(&y);
            assert!(aligned(&big));
            assert_eq!(big.as_slice(), y.as_slice());
            assert_eq!(big.comp(1), y.comp(1));
        }
    }

    #[test]
    fn a_line_vec_starts_on_a_cache_line_as_it_grows() {
        let mut v = LineVec::new();
        for i in 0..300 {
            v.push(i as f64);
            assert_eq!(v.as_ptr() as usize % 64, 0);
            assert_eq!(v.len(), i + 1);
        }
        assert!(v.iter().enumerate().all(|(i, &x)| x == i as f64));
        v.resize(1000, -1.0);
        assert_eq!(v.as_ptr() as usize % 64, 0);
        assert_eq!((v[299], v[300], v[999]), (299.0, -1.0, -1.0));
        v.resize(3, 0.0);
        assert_eq!(&v[..], &[0.0, 1.0, 2.0]);
        let c = v.clone();
        assert_eq!(c.as_ptr() as usize % 64, 0);
        assert_eq!(&c[..], &v[..]);
    }

    /// The fused pass gives each output what its own combination gives,
    /// to the bit: for group sizes that exercise the wide blocks, the
    /// narrow ones and the single values, with zero weights (a skipped
    /// term, not a fused ±0) and −0 stage values among the terms.
    #[test]
    fn several_combinations_in_one_pass_are_each_combination_alone() {
        use rand::rngs::ChaCha8Rng;
        use rand::{RngExt, SeedableRng};
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for lanes in [1, 7, 8, 13, 32, 40, 77, 256, 261] {
            let ks: Vec<Lanes> = (0..12)
                .map(|_| {
                    let mut k = Lanes::zeros(4, 2, lanes);
                    for x in k.as_mut_slice() {
                        *x = match rng.random_range(0..10) {
                            0 => -0.0,
                            1 => 0.0,
                            _ => rng.random_range(-1e3..1e3),
                        };
                    }
                    k
                })
                .collect();
            // A stage some outputs weigh 0 holds an infinity: for them a
            // term skipped leaves the sums finite, a fused 0·∞ would not.
            let mut ks = ks;
            let last = ks[4].as_slice().len() - 1;
            ks[4].as_mut_slice()[last] = f64::INFINITY;
            let base = {
                let mut b = Lanes::zeros(4, 2, lanes);
                b.as_mut_slice().iter_mut().for_each(|x| *x = rng.random_range(-1.0..1.0));
                b
            };
            // Each output has its own zero weights: outputs 0 and 3 weigh
            // stage 4 (which holds the ∞) 0, outputs 1 and 2 do not.
            let weights: Vec<Vec<f64>> = (0..4)
                .map(|m| {
                    (0..12).map(|j| if (j + m % 3) % 3 == 1 { 0.0 } else { rng.random_range(-5.0..5.0) }).collect()
                })
                .collect();
            let scales = [1e-3, 1.0, 0.37, 2.5];
            let bases = [Some(base.as_slice()), None, Some(base.as_slice()), None];
            let mut fused: Vec<Lanes> = (0..4).map(|_| Lanes::zeros(4, 2, lanes)).collect();
            {
                let [a, b, c, d] = &mut fused[..] else { unreachable!() };
                Lanes::combine_n(
                    [a, b, c, d],
                    bases,
                    &ks,
                    [&weights[0], &weights[1], &weights[2], &weights[3]],
                    scales,
                );
            }
            for m in 0..4 {
                let mut alone = Lanes::zeros(4, 2, lanes);
                Lanes::combine(&mut alone, bases[m], &ks, &weights[m], scales[m]);
                let same = fused[m].as_slice().iter().zip(alone.as_slice()).all(|(x, y)| x.to_bits() == y.to_bits());
                assert!(same, "{lanes} lanes, output {m}");
                if m == 0 || m == 3 {
                    assert!(fused[m].as_slice().iter().all(|x| x.is_finite()), "{lanes} lanes, output {m}: ∞ skipped");
                }
            }
        }
    }
}
