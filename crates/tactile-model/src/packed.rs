//! The batch-1 inference path: the same network as [`MsCnn`](crate::net::MsCnn), computed
//! without candle.
//!
//! Candle pays per operation: a tensor allocation, a dispatch, and for the matmuls a split
//! over every thread, for maps of 9 to 80 cells. At batch 1 that overhead is most of the
//! time. [`PackedNet`] is built once from the model's tensors: every layer's weights are
//! packed into the order the kernel reads them, the gather tables of every convolution
//! ([`Plan::gather`]) are precomputed, and a [`PackedScratch`] holds every intermediate, so a
//! forward pass allocates nothing.
//!
//! Every layer (each convolution region, FC1, the output layer) is one affine map
//! `y = b + W x` followed by ReLU (not the output layer). The convolutions gather one output
//! cell's receptive field into a column `x` (taps outermost, then input channels; padding
//! cells read 0, exactly like the candle path's `index_select` sentinel) and apply the
//! region's filters to it. `W` is packed k-major in panels of at most [`PANEL`] outputs:
//! panel `p` holds, for each input `k`, the panel's outputs contiguously, so the kernel
//! streams the weights once, front to back, keeping the panel's accumulators in registers.
//!
//! Activations are laid out `(region, cell, channel)`, which is candle's region-major layout
//! for one sample and FC1's input order.
//!
//! Weights are kept in `f32` ([`WeightFormat::F32`]) or rounded to bf16
//! ([`WeightFormat::Bf16`]: the upper half of the f32, rounded to nearest even; the kernel
//! widens it back to f32 and accumulates in f32): half the bytes, for the FC1 weights that
//! dominate the memory traffic. Activations stay f32 in both.
//!
//! The kernel has AVX-512F and AVX2 + FMA versions (the best one the CPU has is chosen at
//! run time with `is_x86_feature_detected!`) and a portable one; tests compare each, and
//! the whole net, against the candle path.

use crate::arch::ParamKind::{Bias, Weight};
use crate::arch::{pack_conv_weight, Arch, Output, ParamId, Plan, PAD};
use crate::{ModelError, Result};

/// Most outputs one panel holds: 8 AVX2 registers of accumulators.
pub const PANEL: usize = 64;
/// Lanes of one AVX2 register.
const LANES: usize = 8;
/// Panel widths are padded to this: a whole number of AVX-512 (and AVX2) registers.
const ALIGN: usize = 16;

/// Which forward pass a [`Model`](crate::Model) runs for `predict`. The variants keep the
/// names of the values they parse from (`--backend fast`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Backend {
    /// [`PackedNet`] with f32 weights: the same numbers as candle within rounding.
    #[default]
    Fast,
    /// [`PackedNet`] with bf16 weights (see [`WeightFormat::Bf16`]).
    FastBf16,
    /// The candle graph ([`MsCnn`](crate::net::MsCnn)), as in training.
    Candle,
}

impl Backend {
    pub const ALL: [Backend; 3] = [Backend::Fast, Backend::FastBf16, Backend::Candle];

    pub fn as_str(self) -> &'static str {
        match self {
            Backend::Fast => "fast",
            Backend::FastBf16 => "fast-bf16",
            Backend::Candle => "candle",
        }
    }

    /// `fast`, `fast-bf16` or `candle`.
    pub fn parse(s: &str) -> Option<Backend> {
        Backend::ALL.into_iter().find(|b| b.as_str() == s)
    }

    /// The weight format of the packed path, `None` for candle.
    pub fn weight_format(self) -> Option<WeightFormat> {
        match self {
            Backend::Fast => Some(WeightFormat::F32),
            Backend::FastBf16 => Some(WeightFormat::Bf16),
            Backend::Candle => None,
        }
    }
}

impl std::fmt::Display for Backend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.pad(self.as_str())
    }
}

/// How the packed weights are stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum WeightFormat {
    /// As trained.
    #[default]
    F32,
    /// Rounded to bfloat16 (8 bits of mantissa), widened to f32 in the kernel.
    Bf16,
}

impl WeightFormat {
    pub fn as_str(self) -> &'static str {
        match self {
            WeightFormat::F32 => "f32",
            WeightFormat::Bf16 => "bf16",
        }
    }
}

/// Packed weight storage of one affine map.
#[derive(Debug, Clone)]
enum Weights {
    F32(Vec<f32>),
    Bf16(Vec<u16>),
}

/// `f32` -> bf16 bits, rounded to nearest even (NaN stays NaN).
pub fn bf16_bits(v: f32) -> u16 {
    let b = v.to_bits();
    if v.is_nan() {
        return ((b >> 16) as u16) | 0x40;
    }
    let round = 0x7fff + ((b >> 16) & 1);
    (b.wrapping_add(round) >> 16) as u16
}

/// bf16 bits -> `f32` (exact).
pub fn bf16_to_f32(h: u16) -> f32 {
    f32::from_bits((h as u32) << 16)
}

/// `y = b + W x` (optionally ReLU) with `W` packed for the kernel: `k` inputs, `n` outputs.
#[derive(Debug, Clone)]
pub struct Affine {
    k: usize,
    n: usize,
    /// Panels: `(start output, width padded to ALIGN)`; panel data is `k * width` values,
    /// panels one after the other.
    panels: Vec<(usize, usize)>,
    weights: Weights,
    /// Bias padded per panel (`width` values each).
    bias: Vec<f32>,
}

impl Affine {
    /// From a row-major `(n, k)` weight (`w[o * k + i]`, candle's `Linear` layout) and `n`
    /// biases.
    pub fn from_rows(w: &[f32], b: &[f32], n: usize, k: usize, format: WeightFormat) -> Affine {
        Affine::build(n, k, format, |o, i| w[o * k + i], b)
    }

    /// `weight(o, i)` gives output `o`'s weight for input `i`.
    fn build(
        n: usize,
        k: usize,
        format: WeightFormat,
        weight: impl Fn(usize, usize) -> f32,
        b: &[f32],
    ) -> Affine {
        let mut panels = Vec::new();
        let mut start = 0;
        while start < n {
            let width = (n - start).min(PANEL).div_ceil(ALIGN) * ALIGN;
            panels.push((start, width));
            start += PANEL;
        }
        let total: usize = panels.iter().map(|(_, w)| k * w).sum();
        let mut packed = Vec::with_capacity(total);
        let mut bias = Vec::new();
        for &(s, width) in &panels {
            for i in 0..k {
                for j in 0..width {
                    let o = s + j;
                    packed.push(if o < n { weight(o, i) } else { 0.0 });
                }
            }
            for j in 0..width {
                bias.push(b.get(s + j).copied().unwrap_or(0.0));
            }
        }
        let weights = match format {
            WeightFormat::F32 => Weights::F32(packed),
            WeightFormat::Bf16 => Weights::Bf16(packed.iter().map(|&v| bf16_bits(v)).collect()),
        };
        Affine {
            k,
            n,
            panels,
            weights,
            bias,
        }
    }

    pub fn inputs(&self) -> usize {
        self.k
    }
    pub fn outputs(&self) -> usize {
        self.n
    }
    /// Bytes of packed weights.
    pub fn weight_bytes(&self) -> usize {
        match &self.weights {
            Weights::F32(v) => v.len() * 4,
            Weights::Bf16(v) => v.len() * 2,
        }
    }

    /// `out = b + W x`, then ReLU if `relu`. `x.len()` must be `k`, `out.len()` `n`.
    pub fn apply(&self, x: &[f32], out: &mut [f32], relu: bool, kernel: Kernel) {
        assert!(
            x.len() == self.k,
            "affine map of {} inputs given {}",
            self.k,
            x.len()
        );
        self.apply_segments(x, &[0], self.k, out, relu, kernel);
    }

    /// `out = b + W x` where `x` is `segments.len()` pieces of `len` values,
    /// `src[s..s + len]` for each entry `s` of `segments`, or zeros for [`PAD`] (skipped):
    /// a convolution's receptive field read in place, one piece per filter tap.
    fn apply_segments(
        &self,
        src: &[f32],
        segments: &[u32],
        len: usize,
        out: &mut [f32],
        relu: bool,
        kernel: Kernel,
    ) {
        assert!(
            segments.len() * len == self.k && out.len() == self.n,
            "affine map of {} -> {} given {} x {len} -> {}",
            self.k,
            self.n,
            segments.len(),
            out.len()
        );
        let x = Segments {
            src,
            starts: segments,
            len,
            blocks: segments.len(),
            sparse: false,
        };
        self.apply_input(&x, out, relu, kernel);
    }

    /// `out = b + W x` reading only the non-zero entries of `x` (FC1 after ReLU features):
    /// `nonzero` is a buffer of at least `k` entries for their indices.
    pub fn apply_nonzero(
        &self,
        x: &[f32],
        nonzero: &mut [u32],
        out: &mut [f32],
        relu: bool,
        kernel: Kernel,
    ) {
        assert!(
            x.len() == self.k && nonzero.len() >= self.k && out.len() == self.n,
            "affine map of {} -> {} given {} -> {}",
            self.k,
            self.n,
            x.len(),
            out.len()
        );
        // Branch-free compaction: always write, advance only past a non-zero.
        let mut count = 0;
        for (i, &v) in x.iter().enumerate() {
            nonzero[count] = i as u32;
            count += usize::from(v != 0.0);
        }
        let x = Segments {
            src: x,
            starts: &nonzero[..count],
            len: 1,
            blocks: self.k,
            sparse: true,
        };
        self.apply_input(&x, out, relu, kernel);
    }

    fn apply_input(&self, x: &Segments, out: &mut [f32], relu: bool, kernel: Kernel) {
        let mut offset = 0;
        let mut bias_at = 0;
        for &(start, width) in &self.panels {
            let len = self.k * width;
            let bias = &self.bias[bias_at..bias_at + width];
            let dst = &mut out[start..(start + width).min(self.n)];
            match &self.weights {
                Weights::F32(w) => panel(kernel, &w[offset..offset + len], x, bias, dst, relu),
                Weights::Bf16(w) => panel(kernel, &w[offset..offset + len], x, bias, dst, relu),
            }
            offset += len;
            bias_at += width;
        }
    }
}

/// Which implementation of the panel kernel runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kernel {
    /// Plain Rust, any target.
    Portable,
    /// AVX2 + FMA intrinsics; only constructed where the CPU has both.
    #[cfg(target_arch = "x86_64")]
    Avx2Fma,
    /// AVX-512F intrinsics; only constructed where the CPU has them.
    #[cfg(target_arch = "x86_64")]
    Avx512,
}

impl Kernel {
    /// The fastest kernel this CPU runs.
    pub fn detect() -> Kernel {
        // `ALL` lists them slowest first.
        Kernel::ALL
            .into_iter()
            .rev()
            .find(|k| k.is_supported())
            .unwrap_or(Kernel::Portable)
    }

    /// Every kernel built for this target, whether or not this CPU runs it.
    #[cfg(target_arch = "x86_64")]
    pub const ALL: [Kernel; 3] = [Kernel::Portable, Kernel::Avx2Fma, Kernel::Avx512];
    /// Every kernel built for this target, whether or not this CPU runs it.
    #[cfg(not(target_arch = "x86_64"))]
    pub const ALL: [Kernel; 1] = [Kernel::Portable];

    /// Whether this CPU has the instructions the kernel needs.
    pub fn is_supported(self) -> bool {
        match self {
            Kernel::Portable => true,
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx2Fma => {
                std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
            }
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx512 => std::arch::is_x86_feature_detected!("avx512f"),
        }
    }

    /// Every kernel this CPU runs (for tests).
    pub fn available() -> Vec<Kernel> {
        Kernel::ALL
            .into_iter()
            .filter(|k| k.is_supported())
            .collect()
    }

    /// The kernels this CPU lacks (tests say which they skip).
    pub fn unavailable() -> Vec<Kernel> {
        Kernel::ALL
            .into_iter()
            .filter(|k| !k.is_supported())
            .collect()
    }

    pub fn as_str(self) -> &'static str {
        match self {
            Kernel::Portable => "portable",
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx2Fma => "avx2+fma",
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx512 => "avx512f",
        }
    }
}

/// A packed weight element the kernels read.
trait PackedWeight: Copy {
    fn widen(self) -> f32;
}
impl PackedWeight for f32 {
    #[inline(always)]
    fn widen(self) -> f32 {
        self
    }
}
impl PackedWeight for u16 {
    #[inline(always)]
    fn widen(self) -> f32 {
        bf16_to_f32(self)
    }
}

/// The input of an affine map, `blocks * len` values: block `b` is `len` values of `src`
/// multiplied by the weights of inputs `b * len .. (b + 1) * len`.
///
/// Dense (`sparse == false`): block `i` starts at `src[starts[i]]`, or is zeros for [`PAD`].
/// Sparse: `len == 1` and only blocks `starts[..]` are non-zero, each at `src[block]`.
struct Segments<'a> {
    src: &'a [f32],
    starts: &'a [u32],
    len: usize,
    blocks: usize,
    sparse: bool,
}

impl<'a> Segments<'a> {
    /// `(block, values)` of the non-zero blocks, in increasing block order; every block is
    /// `< self.blocks` and every slice `self.len` long.
    #[inline(always)]
    fn pieces(&self) -> impl Iterator<Item = (usize, &'a [f32])> + '_ {
        let (src, len, blocks, sparse) = (self.src, self.len, self.blocks, self.sparse);
        self.starts.iter().enumerate().filter_map(move |(i, &s)| {
            let block = if sparse { s as usize } else { i };
            (s != PAD && block < blocks).then(|| (block, &src[s as usize..s as usize + len]))
        })
    }
}

/// One panel: `dst[j] = bias[j] + sum_i x[i] * w[i * width + j]` for `j < dst.len()`, where
/// `width = bias.len()` (a multiple of [`ALIGN`], at most [`PANEL`]), `x` is the
/// concatenation of the pieces (zeros for padding) and `w.len() == x.len() * width`.
fn panel<W: AvxLoad>(
    kernel: Kernel,
    w: &[W],
    x: &Segments,
    bias: &[f32],
    dst: &mut [f32],
    relu: bool,
) {
    let width = bias.len();
    assert!(
        width.is_multiple_of(ALIGN)
            && (ALIGN..=PANEL).contains(&width)
            && w.len() == x.blocks * x.len * width
            && dst.len() <= width,
        "panel shape"
    );
    match kernel {
        Kernel::Portable => panel_portable(w, x, bias, dst, relu),
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `Kernel::Avx2Fma` is only returned by `Kernel::detect` when the CPU has
        // AVX2 and FMA; the shapes were checked above, which is all `avx2` relies on.
        Kernel::Avx2Fma => unsafe { avx2::panel(w, x, bias, dst, relu) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `Kernel::Avx512` is only returned by `Kernel::detect` when the CPU has
        // AVX-512F; the shapes were checked above.
        Kernel::Avx512 => unsafe { avx512::panel(w, x, bias, dst, relu) },
    }
}

fn panel_portable<W: PackedWeight>(
    w: &[W],
    x: &Segments,
    bias: &[f32],
    dst: &mut [f32],
    relu: bool,
) {
    let width = bias.len();
    let mut acc = [0f32; PANEL];
    acc[..width].copy_from_slice(bias);
    let block_len = x.len * width;
    for (block, piece) in x.pieces() {
        let rows = &w[block * block_len..(block + 1) * block_len];
        for (&xv, row) in piece.iter().zip(rows.chunks_exact(width)) {
            for (a, &wv) in acc[..width].iter_mut().zip(row) {
                *a += xv * wv.widen();
            }
        }
    }
    for (d, &a) in dst.iter_mut().zip(&acc) {
        *d = if relu { a.max(0.0) } else { a };
    }
}

/// Weight types the AVX2 kernel can load 8 at a time as f32.
#[cfg(target_arch = "x86_64")]
trait AvxLoad: PackedWeight {
    /// Loads `LANES` weights from `p` widened to f32.
    ///
    /// # Safety
    /// `p..p + LANES` must be readable; the CPU must have AVX2.
    unsafe fn load8(p: *const Self) -> std::arch::x86_64::__m256;
    /// Loads 16 weights from `p` widened to f32.
    ///
    /// # Safety
    /// `p..p + 16` must be readable; the CPU must have AVX-512F.
    unsafe fn load16(p: *const Self) -> std::arch::x86_64::__m512;
}
#[cfg(not(target_arch = "x86_64"))]
trait AvxLoad: PackedWeight {}
#[cfg(not(target_arch = "x86_64"))]
impl<T: PackedWeight> AvxLoad for T {}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    //! The panel kernel with AVX2 + FMA: the panel's accumulators (`width / 8` registers,
    //! at most 8) stay in registers while the weights stream past once.
    use std::arch::x86_64::*;

    use super::{AvxLoad, Segments, LANES, PANEL};

    impl AvxLoad for f32 {
        #[inline(always)]
        unsafe fn load8(p: *const f32) -> __m256 {
            _mm256_loadu_ps(p)
        }
        #[inline(always)]
        unsafe fn load16(p: *const f32) -> __m512 {
            _mm512_loadu_ps(p)
        }
    }
    impl AvxLoad for u16 {
        #[inline(always)]
        unsafe fn load8(p: *const u16) -> __m256 {
            // bf16 -> f32: zero-extend to 32 bits and shift into the upper half.
            let h = _mm_loadu_si128(p as *const __m128i);
            _mm256_castsi256_ps(_mm256_slli_epi32(_mm256_cvtepu16_epi32(h), 16))
        }
        #[inline(always)]
        unsafe fn load16(p: *const u16) -> __m512 {
            let h = _mm256_loadu_si256(p as *const __m256i);
            _mm512_castsi512_ps(_mm512_slli_epi32(_mm512_cvtepu16_epi32(h), 16))
        }
    }

    /// # Safety
    /// The CPU has AVX2 and FMA; `bias.len()` is a multiple of 8 in `8..=64`,
    /// `w.len() == pieces * piece length * bias.len()`, `dst.len() <= bias.len()` (checked
    /// by the caller).
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn panel<W: AvxLoad>(
        w: &[W],
        x: &Segments,
        bias: &[f32],
        dst: &mut [f32],
        relu: bool,
    ) {
        match bias.len() / LANES {
            1 => panel_n::<W, 1>(w, x, bias, dst, relu),
            2 => panel_n::<W, 2>(w, x, bias, dst, relu),
            3 => panel_n::<W, 3>(w, x, bias, dst, relu),
            4 => panel_n::<W, 4>(w, x, bias, dst, relu),
            5 => panel_n::<W, 5>(w, x, bias, dst, relu),
            6 => panel_n::<W, 6>(w, x, bias, dst, relu),
            7 => panel_n::<W, 7>(w, x, bias, dst, relu),
            _ => panel_n::<W, 8>(w, x, bias, dst, relu),
        }
    }

    /// `NV` registers of accumulators. Narrow panels (`NV <= 4`) keep two sets, for even
    /// and odd inputs, so that enough FMAs are in flight to hide their latency.
    #[target_feature(enable = "avx2,fma")]
    unsafe fn panel_n<W: AvxLoad, const NV: usize>(
        w: &[W],
        x: &Segments,
        bias: &[f32],
        dst: &mut [f32],
        relu: bool,
    ) {
        let width = NV * LANES;
        let mut acc = [_mm256_setzero_ps(); NV];
        let mut acc2 = [_mm256_setzero_ps(); NV];
        for (v, a) in acc.iter_mut().enumerate() {
            *a = _mm256_loadu_ps(bias.as_ptr().add(v * LANES));
        }
        // `w` holds `x.len * width` weights per block, `x.blocks` blocks (the caller
        // checked the length), and every block `pieces` yields is `< x.blocks`, each piece
        // `x.len` long: `p` stays inside the block's weights.
        let block_len = x.len * width;
        for (block, mut rest) in x.pieces() {
            let mut p = w.as_ptr().add(block * block_len);
            if NV <= 4 {
                while let [x0, x1, tail @ ..] = rest {
                    let b0 = _mm256_set1_ps(*x0);
                    let b1 = _mm256_set1_ps(*x1);
                    for v in 0..NV {
                        acc[v] = _mm256_fmadd_ps(b0, W::load8(p.add(v * LANES)), acc[v]);
                        acc2[v] = _mm256_fmadd_ps(b1, W::load8(p.add(width + v * LANES)), acc2[v]);
                    }
                    p = p.add(2 * width);
                    rest = tail;
                }
            }
            for &xv in rest {
                let b = _mm256_set1_ps(xv);
                for (v, a) in acc.iter_mut().enumerate() {
                    *a = _mm256_fmadd_ps(b, W::load8(p.add(v * LANES)), *a);
                }
                p = p.add(width);
            }
        }
        let mut out = [0f32; PANEL];
        let zero = _mm256_setzero_ps();
        for v in 0..NV {
            let mut a = _mm256_add_ps(acc[v], acc2[v]);
            if relu {
                a = _mm256_max_ps(a, zero);
            }
            _mm256_storeu_ps(out.as_mut_ptr().add(v * LANES), a);
        }
        dst.copy_from_slice(&out[..dst.len()]);
    }
}

#[cfg(target_arch = "x86_64")]
mod avx512 {
    //! The panel kernel with AVX-512F: `width / 16` registers of accumulators (at most 4),
    //! two sets (even and odd inputs) so that eight FMAs are in flight.
    use std::arch::x86_64::*;

    use super::{AvxLoad, Segments, PANEL};

    const Z: usize = 16;

    /// # Safety
    /// The CPU has AVX-512F; `bias.len()` is a multiple of 16 in `16..=64`,
    /// `w.len() == blocks * piece length * bias.len()`, `dst.len() <= bias.len()` (checked
    /// by the caller).
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn panel<W: AvxLoad>(
        w: &[W],
        x: &Segments,
        bias: &[f32],
        dst: &mut [f32],
        relu: bool,
    ) {
        match bias.len() / Z {
            1 => panel_n::<W, 1>(w, x, bias, dst, relu),
            2 => panel_n::<W, 2>(w, x, bias, dst, relu),
            3 => panel_n::<W, 3>(w, x, bias, dst, relu),
            _ => panel_n::<W, 4>(w, x, bias, dst, relu),
        }
    }

    #[target_feature(enable = "avx512f")]
    unsafe fn panel_n<W: AvxLoad, const NV: usize>(
        w: &[W],
        x: &Segments,
        bias: &[f32],
        dst: &mut [f32],
        relu: bool,
    ) {
        let width = NV * Z;
        let mut acc = [_mm512_setzero_ps(); NV];
        let mut acc2 = [_mm512_setzero_ps(); NV];
        for (v, a) in acc.iter_mut().enumerate() {
            *a = _mm512_loadu_ps(bias.as_ptr().add(v * Z));
        }
        // As in the AVX2 kernel: every block `pieces` yields is `< x.blocks`, each piece
        // `x.len` long, so `p` stays inside the block's `x.len * width` weights.
        let block_len = x.len * width;
        for (block, mut rest) in x.pieces() {
            let mut p = w.as_ptr().add(block * block_len);
            while let [x0, x1, tail @ ..] = rest {
                let b0 = _mm512_set1_ps(*x0);
                let b1 = _mm512_set1_ps(*x1);
                for v in 0..NV {
                    acc[v] = _mm512_fmadd_ps(b0, W::load16(p.add(v * Z)), acc[v]);
                    acc2[v] = _mm512_fmadd_ps(b1, W::load16(p.add(width + v * Z)), acc2[v]);
                }
                p = p.add(2 * width);
                rest = tail;
            }
            for &xv in rest {
                let b = _mm512_set1_ps(xv);
                for (v, a) in acc.iter_mut().enumerate() {
                    *a = _mm512_fmadd_ps(b, W::load16(p.add(v * Z)), *a);
                }
                p = p.add(width);
            }
        }
        let mut out = [0f32; PANEL];
        let zero = _mm512_setzero_ps();
        for v in 0..NV {
            let mut a = _mm512_add_ps(acc[v], acc2[v]);
            if relu {
                a = _mm512_max_ps(a, zero);
            }
            _mm512_storeu_ps(out.as_mut_ptr().add(v * Z), a);
        }
        dst.copy_from_slice(&out[..dst.len()]);
    }
}

/// One convolution layer: per region an [`Affine`] over the gathered column.
#[derive(Debug, Clone)]
struct PackedConv {
    /// Per region: its filters (`k = taps * in_channels` inputs, `out_channels` outputs).
    regions: Vec<Affine>,
    /// Output cells per region.
    out_cells: usize,
    out_channels: usize,
    /// Values per cell of the layer's input (its input channels).
    in_channels: usize,
    /// Per region, per output cell, per filter tap: where the tap's `in_channels` values
    /// start in the layer's channel-last input (`PAD`: zero padding), concatenated over
    /// regions.
    taps: Vec<u32>,
}

impl PackedConv {
    /// Layer `layer` (0-based) of `plan`, its filters from `sized(id, len)` (a parameter's
    /// values, checked to be `len`).
    fn new(
        plan: &Plan,
        layer: usize,
        sized: &dyn Fn(ParamId, usize) -> Result<Vec<f32>>,
        format: WeightFormat,
    ) -> Result<PackedConv> {
        let bad = |reason: String| ModelError::Architecture {
            arch: plan.config.arch,
            reason,
        };
        let c = &plan.convs[layer];
        let ic = c.in_channels;
        // Channels in, so that a tap of an input cell stays inside the layer's input.
        let given = match layer.checked_sub(1) {
            None => ("the hand map", plan.map_channels),
            Some(prev) => ("the layer before", plan.convs[prev].out_channels),
        };
        if ic != given.1 {
            return Err(bad(format!(
                "conv{} takes {ic} channels, {} has {}",
                layer + 1,
                given.0,
                given.1
            )));
        }
        let mut regions = Vec::with_capacity(c.regions.len());
        let mut taps = Vec::new();
        for (ri, r) in c.regions.iter().enumerate() {
            let shape = c.weight_shape(r);
            let w = sized(c.param_id(r, Weight), shape.iter().product())?;
            let b = sized(c.param_id(r, Bias), c.out_channels)?;
            // Candle's (out, in, fh, fw) -> the im2col matrix, rows (tap, in).
            let m = pack_conv_weight(&w, shape);
            let (n, k) = (c.out_channels, r.fh * r.fw * ic);
            regions.push(Affine::build(n, k, format, |o, kk| m[kk * n + o], &b));
            // Each tap reads the `ic` channel-last values of its input cell.
            for cell in plan.gather(layer, ri, r.fh * r.fw)? {
                taps.push(match cell {
                    PAD => PAD,
                    cell => u32::try_from(cell as usize * ic)
                        .ok()
                        .filter(|&s| s != PAD)
                        .ok_or_else(|| bad("an input offset does not fit 32 bits".into()))?,
                });
            }
        }
        Ok(PackedConv {
            regions,
            out_cells: c.out_cells(),
            out_channels: c.out_channels,
            in_channels: ic,
            taps,
        })
    }

    fn out_len(&self) -> usize {
        self.regions.len() * self.out_cells * self.out_channels
    }
}

/// The whole network, packed for batch-1 inference.
#[derive(Debug, Clone)]
pub struct PackedNet {
    arch: Arch,
    /// Per-value shift and scale when the network standardises its input.
    standardize: Option<(Vec<f32>, Vec<f32>)>,
    convs: Vec<PackedConv>,
    fc1: Affine,
    out: Affine,
    frame_len: usize,
    map_len: usize,
    plane_len: usize,
    map_channels: usize,
    output: Output,
    format: WeightFormat,
    kernel: Kernel,
    /// Fingerprint of the standardisation and the convolution layers.
    features_id: u64,
}

/// Every intermediate of one forward pass, allocated once per [`PackedNet`] shape.
#[derive(Debug, Clone)]
pub struct PackedScratch {
    /// The (standardised) frame.
    input: Vec<f32>,
    /// Its hand map channel-last, `(cell, channel)`: conv1's input.
    map: Vec<f32>,
    /// Output of conv1 and conv2.
    acts: [Vec<f32>; 2],
    /// conv3 output then the joints: FC1's input.
    features: Vec<f32>,
    hidden: Vec<f32>,
    /// Indices of FC1's non-zero inputs.
    nonzero: Vec<u32>,
}

impl PackedNet {
    /// Packs the network of `plan` from its parameters; `param(id)` gives a parameter's
    /// values flattened row-major (the shapes of [`Plan::params`]). `output` is the output
    /// function ([`Output::of`] the task and the network's config).
    pub fn new(
        plan: &Plan,
        param: impl Fn(&ParamId) -> Result<Vec<f32>>,
        output: Output,
        format: WeightFormat,
    ) -> Result<PackedNet> {
        let sized = |id: ParamId, len: usize| -> Result<Vec<f32>> {
            let v = param(&id)?;
            if v.len() != len {
                return Err(ModelError::Architecture {
                    arch: plan.config.arch,
                    reason: format!("{id} has {} values, expected {len}", v.len()),
                });
            }
            Ok(v)
        };
        let standardize = if plan.config.standardize {
            Some((
                sized(ParamId::InputShift, plan.frame_len)?,
                sized(ParamId::InputScale, plan.frame_len)?,
            ))
        } else {
            None
        };
        let convs = (0..plan.convs.len())
            .map(|layer| PackedConv::new(plan, layer, &sized, format))
            .collect::<Result<Vec<_>>>()?;
        let (fc1_n, outputs, fin) = (plan.config.fc1, plan.config.outputs, plan.fc1_in());
        let fc1 = Affine::from_rows(
            &sized(ParamId::Fc1(Weight), fc1_n * fin)?,
            &sized(ParamId::Fc1(Bias), fc1_n)?,
            fc1_n,
            fin,
            format,
        );
        let out = Affine::from_rows(
            &sized(ParamId::Out(Weight), outputs * fc1_n)?,
            &sized(ParamId::Out(Bias), outputs)?,
            outputs,
            fc1_n,
            format,
        );
        Ok(PackedNet {
            features_id: Fingerprint::features(plan, &standardize, &convs),
            arch: plan.config.arch,
            standardize,
            convs,
            fc1,
            out,
            frame_len: plan.frame_len,
            map_len: plan.map_len,
            plane_len: plan.plane_len,
            map_channels: plan.map_channels,
            output,
            format,
            kernel: Kernel::detect(),
        })
    }

    /// The same network with another kernel (tests compare them).
    pub fn with_kernel(mut self, kernel: Kernel) -> PackedNet {
        self.kernel = kernel;
        self
    }

    pub fn kernel(&self) -> Kernel {
        self.kernel
    }
    pub fn format(&self) -> WeightFormat {
        self.format
    }
    pub fn frame_len(&self) -> usize {
        self.frame_len
    }
    pub fn outputs(&self) -> usize {
        self.out.outputs()
    }
    /// Bytes of packed weights of all layers.
    pub fn weight_bytes(&self) -> usize {
        self.convs
            .iter()
            .flat_map(|c| c.regions.iter())
            .map(Affine::weight_bytes)
            .sum::<usize>()
            + self.fc1.weight_bytes()
            + self.out.weight_bytes()
    }

    /// Buffers for [`PackedNet::forward`].
    pub fn scratch(&self) -> PackedScratch {
        let act = |i: usize| vec![0.0; self.convs.get(i).map_or(0, PackedConv::out_len)];
        PackedScratch {
            input: vec![0.0; self.frame_len],
            acts: [act(0), act(1)],
            map: vec![0.0; self.plane_len * self.map_channels],
            features: vec![0.0; self.fc1.inputs()],
            hidden: vec![0.0; self.fc1.outputs()],
            nonzero: vec![0; self.fc1.inputs().max(self.out.inputs())],
        }
    }

    /// Probabilities of one frame into `probs` (`outputs()` values): softmax or sigmoid.
    /// Allocates nothing. `scratch` must come from [`PackedNet::scratch`] of this network.
    pub fn forward(
        &self,
        frame: &[f32],
        scratch: &mut PackedScratch,
        probs: &mut [f32],
    ) -> Result<()> {
        if frame.len() != self.frame_len {
            return Err(ModelError::FrameLen {
                expected: self.frame_len,
                got: frame.len(),
            });
        }
        if probs.len() != self.out.outputs() || scratch.input.len() != self.frame_len {
            return Err(ModelError::Architecture {
                arch: self.arch,
                reason: format!(
                    "forward given {} outputs and a scratch for {} values; the net has {} and {}",
                    probs.len(),
                    scratch.input.len(),
                    self.out.outputs(),
                    self.frame_len
                ),
            });
        }
        let _span = tracing::trace_span!("forward_fast").entered();
        self.features(frame, scratch);
        let PackedScratch {
            features,
            hidden,
            nonzero,
            ..
        } = scratch;
        self.head(features, hidden, nonzero, probs);
        Ok(())
    }

    /// Whether `other` has the same input standardisation and convolution layers (same
    /// plan, same weights, same weight format), as a properties model made by transfer from
    /// a recognition model has: then one convolution pass serves both
    /// ([`PackedNet::forward_shared`]). Compares a 64-bit FNV-1a fingerprint of those
    /// parameters taken at packing, and their sizes.
    pub fn shares_features(&self, other: &PackedNet) -> bool {
        self.features_id == other.features_id
            && self.frame_len == other.frame_len
            && self.fc1.inputs() == other.fc1.inputs()
            && self.convs.len() == other.convs.len()
    }

    /// [`PackedNet::forward`] of `self` into `probs` and of `other` into `other_probs`,
    /// computing the convolution layers once when the two share them
    /// ([`PackedNet::shares_features`]), twice otherwise. Allocates nothing.
    pub fn forward_shared(
        &self,
        other: &PackedNet,
        frame: &[f32],
        scratch: &mut PackedScratch,
        probs: &mut [f32],
        other_scratch: &mut PackedScratch,
        other_probs: &mut [f32],
    ) -> Result<()> {
        if !self.shares_features(other) {
            self.forward(frame, scratch, probs)?;
            return other.forward(frame, other_scratch, other_probs);
        }
        self.forward(frame, scratch, probs)?;
        if other_probs.len() != other.out.outputs()
            || other_scratch.hidden.len() != other.fc1.outputs()
            || other_scratch.nonzero.len() < other.fc1.inputs().max(other.out.inputs())
        {
            return Err(ModelError::Architecture {
                arch: other.arch,
                reason: format!(
                    "forward given {} outputs and a scratch for {} hidden values; the net has {} and {}",
                    other_probs.len(),
                    other_scratch.hidden.len(),
                    other.out.outputs(),
                    other.fc1.outputs()
                ),
            });
        }
        let _span = tracing::trace_span!("forward_fast_shared_head").entered();
        other.head(
            &scratch.features,
            &mut other_scratch.hidden,
            &mut other_scratch.nonzero,
            other_probs,
        );
        Ok(())
    }

    /// Standardisation and the convolution layers: FC1's input into `scratch.features`.
    fn features(&self, frame: &[f32], scratch: &mut PackedScratch) {
        let PackedScratch {
            input,
            map,
            acts,
            features,
            ..
        } = scratch;
        match &self.standardize {
            Some((shift, scale)) => {
                for ((d, &v), (&s, &k)) in input.iter_mut().zip(frame).zip(shift.iter().zip(scale))
                {
                    *d = (v - s) * k;
                }
            }
            None => input.copy_from_slice(frame),
        }
        // Channel-major hand map -> channel-last.
        let chans = self.map_channels;
        for (c, plane) in input[..self.map_len]
            .chunks_exact(self.plane_len)
            .enumerate()
        {
            for (cell, &v) in plane.iter().enumerate() {
                map[cell * chans + c] = v;
            }
        }
        let [act1, act2] = acts;
        let last = self.convs.len().saturating_sub(1);
        for (li, conv) in self.convs.iter().enumerate() {
            let (src, dst): (&[f32], &mut [f32]) = match li {
                0 if li == last => (map, &mut features[..]),
                0 => (map, act1),
                1 if li == last => (act1, &mut features[..]),
                1 => (act1, act2),
                _ => (act2, &mut features[..]),
            };
            conv_layer(conv, src, dst, self.kernel);
        }
        let conv_len = self.convs.last().map_or(0, PackedConv::out_len);
        features[conv_len..].copy_from_slice(&input[self.map_len..]);
    }

    /// FC1, the output layer and the output function, from FC1's input `features`.
    fn head(&self, features: &[f32], hidden: &mut [f32], nonzero: &mut [u32], probs: &mut [f32]) {
        self.fc1
            .apply_nonzero(features, nonzero, hidden, true, self.kernel);
        self.out
            .apply_nonzero(hidden, nonzero, probs, false, self.kernel);
        self.output.apply(probs);
    }
}

/// 64-bit FNV-1a over 32-bit words.
struct Fingerprint(u64);

impl Fingerprint {
    fn new() -> Fingerprint {
        Fingerprint(0xcbf2_9ce4_8422_2325)
    }
    fn word(&mut self, w: u32) {
        for b in w.to_le_bytes() {
            self.0 = (self.0 ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    fn floats(&mut self, v: &[f32]) {
        self.word(v.len() as u32);
        for x in v {
            self.word(x.to_bits());
        }
    }
    /// Of the standardisation and the convolution layers of a packed net.
    fn features(
        plan: &Plan,
        standardize: &Option<(Vec<f32>, Vec<f32>)>,
        convs: &[PackedConv],
    ) -> u64 {
        let mut id = Fingerprint::new();
        id.word(plan.frame_len as u32);
        id.word(plan.map_len as u32);
        match standardize {
            Some((shift, scale)) => {
                id.floats(shift);
                id.floats(scale);
            }
            None => id.word(0),
        }
        for c in convs {
            id.word(c.in_channels as u32);
            id.word(c.out_cells as u32);
            for r in &c.regions {
                id.affine(r);
            }
            for &t in &c.taps {
                id.word(t);
            }
        }
        id.0
    }

    fn affine(&mut self, a: &Affine) {
        self.word(a.k as u32);
        self.word(a.n as u32);
        match &a.weights {
            Weights::F32(w) => self.floats(w),
            Weights::Bf16(w) => {
                self.word(u32::MAX);
                for &h in w {
                    self.word(h as u32);
                }
            }
        }
        self.floats(&a.bias);
    }
}

/// One convolution layer: `src` is the previous layer's output (or the frame), `dst` this
/// layer's `(region, cell, channel)` output.
fn conv_layer(conv: &PackedConv, src: &[f32], dst: &mut [f32], kernel: Kernel) {
    let oc = conv.out_channels;
    let ic = conv.in_channels;
    let mut at = 0;
    for (ri, region) in conv.regions.iter().enumerate() {
        let taps = region.inputs() / ic.max(1);
        for cell in 0..conv.out_cells {
            let o = (ri * conv.out_cells + cell) * oc;
            let starts = &conv.taps[at..at + taps];
            region.apply_segments(src, starts, ic, &mut dst[o..o + oc], true, kernel);
            at += taps;
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// Deterministic values in [-1, 1) from a small LCG (the training step's tests use them
    /// too).
    pub(crate) fn values(n: usize, seed: u32) -> Vec<f32> {
        let mut s = seed.wrapping_mul(2654435761).wrapping_add(1);
        (0..n)
            .map(|_| {
                s = s.wrapping_mul(1664525).wrapping_add(1013904223);
                (s >> 8) as f32 / (1u32 << 23) as f32 - 1.0
            })
            .collect()
    }

    /// Every kernel against the plain definition, on sizes around the panel and lane edges.
    #[test]
    fn affine_kernels_match_the_definition_on_odd_sizes() {
        eprintln!(
            "kernels tested: {:?}; skipped, this CPU lacks them: {:?}",
            Kernel::available(),
            Kernel::unavailable()
        );
        for &(n, k) in &[
            (1, 1),
            (7, 3),
            (8, 1),
            (9, 5),
            (14, 24),
            (63, 17),
            (64, 8),
            (65, 2),
            (130, 33),
            (256, 1360),
        ] {
            let w = values(n * k, n as u32 * 31 + k as u32);
            let b = values(n, 7);
            let x = values(k, 11);
            let want: Vec<f32> = (0..n)
                .map(|o| {
                    b[o] + (0..k)
                        .map(|i| w[o * k + i] as f64 * x[i] as f64)
                        .sum::<f64>() as f32
                })
                .collect();
            for format in [WeightFormat::F32, WeightFormat::Bf16] {
                let a = Affine::from_rows(&w, &b, n, k, format);
                // Half the inputs zero, for the sparse path.
                let mut sparse_x = x.clone();
                for v in sparse_x.iter_mut().step_by(2) {
                    *v = 0.0;
                }
                let want_sparse: Vec<f32> = (0..n)
                    .map(|o| {
                        b[o] + (0..k)
                            .map(|i| w[o * k + i] as f64 * sparse_x[i] as f64)
                            .sum::<f64>() as f32
                    })
                    .collect();
                for kernel in Kernel::available() {
                    for relu in [false, true] {
                        let mut got = vec![f32::NAN; n];
                        let mut nonzero = vec![0u32; k];
                        a.apply_nonzero(&sparse_x, &mut nonzero, &mut got, relu, kernel);
                        let tol = 2e-3 * (k as f32).sqrt() + 1e-5 * k as f32;
                        for o in 0..n {
                            let want = if relu {
                                want_sparse[o].max(0.0)
                            } else {
                                want_sparse[o]
                            };
                            assert!(
                                (got[o] - want).abs() <= tol,
                                "sparse {n}x{k} {format:?} {kernel:?}"
                            );
                        }
                        let mut got = vec![f32::NAN; n];
                        a.apply(&x, &mut got, relu, kernel);
                        // bf16 keeps 8 mantissa bits: a relative error of 2^-9 per weight.
                        let tol = match format {
                            WeightFormat::F32 => 1e-5 * k as f32,
                            WeightFormat::Bf16 => 4e-3 * (k as f32).sqrt() + 1e-5 * k as f32,
                        };
                        for o in 0..n {
                            let want = if relu { want[o].max(0.0) } else { want[o] };
                            assert!(
                                (got[o] - want).abs() <= tol,
                                "{n}x{k} {format:?} {kernel:?} relu {relu} output {o}: {} vs {want}",
                                got[o]
                            );
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn bf16_rounds_to_nearest_even() {
        assert_eq!(bf16_to_f32(bf16_bits(1.0)), 1.0);
        assert_eq!(bf16_to_f32(bf16_bits(-2.5)), -2.5);
        // 1 + 2^-8 is halfway between 1 and 1 + 2^-7: ties to even (1).
        assert_eq!(bf16_to_f32(bf16_bits(1.0 + 1.0 / 256.0)), 1.0);
        assert_eq!(bf16_to_f32(bf16_bits(1.0 + 3.0 / 256.0)), 1.0 + 4.0 / 256.0);
        assert!(bf16_to_f32(bf16_bits(f32::NAN)).is_nan());
        assert_eq!(bf16_to_f32(bf16_bits(f32::INFINITY)), f32::INFINITY);
    }
}
