//! The candidate filter's dot products on Intel AMX tiles in bf16 (Sapphire Rapids and later).
//!
//! The filter of the search (module `knn`) only has to *bound* each score; the answer comes
//! from the exact f64 re-check. So its dot products may be as coarse as their error is known:
//! here both sides are rounded from f32 to bf16 (8 significant bits) and multiplied on the
//! AMX tile unit, which accumulates in f32. On the 2-core benchmark machine that is 250–300 G
//! multiply-adds a second per core against about 50 G for faer's AVX-512 f32 kernel, and the
//! wider error interval costs little: a filter 30 times as loose as the f32 one let through
//! 2–35 candidates per query instead of 1–4 on FAUST_r's Algorithm 1 searches.
//!
//! # The error bound
//!
//! With `q̂ = q + e_q` and `t̂ = t + e_t` the bf16 roundings of the f32 vectors, the tile unit
//! returns `g` with
//!
//! `|g − q·t| ≤ ‖e_q‖ ‖t‖ + ‖q‖ ‖e_t‖ + ‖e_q‖ ‖e_t‖ + γ ‖q̂‖ ‖t̂‖ + d · 2⁻¹²⁶`:
//!
//! the first three terms are `q̂·t̂ − q·t = e_q·t + q·e_t + e_q·e_t` by Cauchy–Schwarz; a
//! product of two bf16 numbers is exact in f32 (8 + 8 significant bits), so what is left is
//! an f32 sum of `d` terms, within `γ Σ|q̂_a t̂_a| ≤ γ ‖q̂‖ ‖t̂‖` in any order of summation, with
//! `γ = d u / (1 − d u)` — here with `u = 2⁻²³`, twice f32's unit round-off, so that the bound
//! holds even if the unit truncated instead of rounding to nearest; the last term covers its
//! flushing of denormal partial sums to zero (Intel SDM, TDPBF16PS). Denormal bf16 inputs
//! (which the unit reads as zero) are flushed here already, so `e` accounts for them.
//! [`Bf16Queries::dot_error`] evaluates the bound with the largest target norms.

use std::arch::asm;
use std::sync::OnceLock;

/// bf16 values in one tile row (64 bytes) and rows in a tile: a tile holds 16 × 32 bf16, or
/// 16 × 16 f32.
const TILE_K: usize = 32;
const TILE_ROWS: usize = 16;
/// u16 entries of one tile (1 KiB).
const TILE_LEN: usize = TILE_ROWS * TILE_K;
/// Targets and queries are processed 32 at a time (two tiles each).
pub(crate) const PANEL: usize = 2 * TILE_ROWS;

/// Relative slack on norms computed in f64 from exact residuals (far above their rounding).
const NORM_SLACK: f64 = 1.0 + 1e-9;

/// Whether the tile unit can be used: the CPU has AMX-TILE and AMX-BF16, the kernel grants the
/// process the tile state (Linux ≥ 5.16, `arch_prctl(ARCH_REQ_XCOMP_PERM)`), and the
/// environment variable `CYCOMATCH_NO_AMX` is not set (to compare with the f32 filter).
/// Decided once per process.
pub(crate) fn available() -> bool {
    static AVAILABLE: OnceLock<bool> = OnceLock::new();
    *AVAILABLE.get_or_init(|| {
        std::env::var_os("CYCOMATCH_NO_AMX").is_none() && cpu_has_amx_bf16() && tile_permission()
    })
}

fn cpu_has_amx_bf16() -> bool {
    use std::arch::x86_64::{__cpuid, __cpuid_count};
    // CPUID leaf 7, sub-leaf 0: EDX bit 22 is AMX-BF16, bit 24 AMX-TILE.
    if __cpuid(0).eax < 7 {
        return false;
    }
    let edx = __cpuid_count(7, 0).edx;
    edx & (1 << 22) != 0 && edx & (1 << 24) != 0
}

/// Asks Linux for the AMX tile data state; without it the first tile instruction faults.
fn tile_permission() -> bool {
    const ARCH_REQ_XCOMP_PERM: libc::c_long = 0x1023;
    const XFEATURE_XTILEDATA: libc::c_long = 18;
    // SAFETY: arch_prctl with these arguments only changes this process's permitted xsave
    // features; it reads and writes no memory of ours.
    unsafe {
        libc::syscall(
            libc::SYS_arch_prctl,
            ARCH_REQ_XCOMP_PERM,
            XFEATURE_XTILEDATA,
        ) == 0
    }
}

/// `x` rounded to the nearest bf16 (ties to even), with denormals flushed to zero; `x` finite
/// and below bf16's largest value (the callers check).
fn to_bf16(x: f32) -> u16 {
    let bits = x.to_bits();
    let rounded = ((bits + 0x7fff + ((bits >> 16) & 1)) >> 16) as u16;
    if rounded & 0x7f80 == 0 {
        // Zero exponent: a denormal (or zero), which the tile unit would read as zero.
        rounded & 0x8000
    } else {
        rounded
    }
}

fn from_bf16(h: u16) -> f32 {
    f32::from_bits((h as u32) << 16)
}

/// `rounded` = the bf16 roundings of `x`; returns `(‖x̂‖, ‖x − x̂‖)`, rounded up (computed in
/// f64 over 16 lanes: a relative `(d + 2) 2⁻⁵³` at most, far inside [`NORM_SLACK`]).
fn round_with_norms(x: &[f32], rounded: &mut Vec<u16>) -> (f64, f64) {
    rounded.clear();
    rounded.extend(x.iter().map(|&v| to_bf16(v)));
    const W: usize = 16;
    let (mut sq, mut err) = ([0.0f64; W], [0.0f64; W]);
    for (xs, hs) in x.chunks(W).zip(rounded.chunks(W)) {
        for (l, (&v, &h)) in xs.iter().zip(hs).enumerate() {
            let r = from_bf16(h) as f64;
            sq[l] += r * r;
            err[l] += (v as f64 - r) * (v as f64 - r);
        }
    }
    let total = |a: [f64; W]| a.iter().sum::<f64>().sqrt() * NORM_SLACK;
    (total(sq), total(err))
}

/// Target points in the tile unit's B layout: per group of 16 targets and per block of 32
/// coordinates, one tile of 16 rows (coordinate pairs) × 16 targets × 2 (the pair), so that
/// every tile load is one contiguous KiB. Targets and coordinates are padded with zeros.
pub(crate) struct Bf16Targets {
    data: Vec<u16>,
    d: usize,
    n_pad: usize,
    k_blocks: usize,
    /// Largest `‖t̂‖` and `‖t − t̂‖` over the targets (rounded up).
    rounded_norm_max: f64,
    error_norm_max: f64,
}

impl Bf16Targets {
    /// `n` targets of dimension `d`; `row(i, out)` writes target `i`'s f32 coordinates into
    /// `out` (length `d`). Packed in parallel, 16 targets per task.
    pub(crate) fn new(n: usize, d: usize, row: impl Fn(usize, &mut [f32]) + Sync) -> Self {
        use rayon::prelude::*;
        let n_pad = n.div_ceil(PANEL) * PANEL;
        let k_blocks = d.div_ceil(TILE_K).max(1);
        let group_len = k_blocks * TILE_LEN;
        let mut data = vec![0u16; n_pad / TILE_ROWS * group_len];
        let (rounded_norm_max, error_norm_max) = data
            .par_chunks_mut(group_len)
            .enumerate()
            .map(|(group, tiles)| {
                let (mut x, mut rounded) = (vec![0f32; d], Vec::with_capacity(d));
                let mut maxima = (0.0f64, 0.0f64);
                for lane in 0..TILE_ROWS {
                    let i = group * TILE_ROWS + lane;
                    if i >= n {
                        break;
                    }
                    row(i, &mut x);
                    let (r, e) = round_with_norms(&x, &mut rounded);
                    maxima = (maxima.0.max(r), maxima.1.max(e));
                    // Coordinate j = 32 block + 2 pair + half goes to row `pair` of the
                    // block's tile, at column 2 lane + half.
                    for (block, chunk) in rounded.chunks(TILE_K).enumerate() {
                        let tile = &mut tiles[block * TILE_LEN..][..TILE_LEN];
                        for (pair, h) in chunk.chunks(2).enumerate() {
                            tile[pair * TILE_K + lane * 2..][..h.len()].copy_from_slice(h);
                        }
                    }
                }
                maxima
            })
            .reduce(|| (0.0, 0.0), |a, b| (a.0.max(b.0), a.1.max(b.1)));
        Bf16Targets {
            data,
            d,
            n_pad,
            k_blocks,
            rounded_norm_max,
            error_norm_max,
        }
    }

    /// Scores per query row: the row stride of [`Bf16Queries::scores`]' output.
    pub(crate) fn n_pad(&self) -> usize {
        self.n_pad
    }
}

/// A block of queries in the tile unit's A layout (per 16 queries and 32 coordinates one
/// tile, rows contiguous), with the norms of the error bound.
pub(crate) struct Bf16Queries {
    data: Vec<u16>,
    b_pad: usize,
    k_blocks: usize,
    /// Per query `‖q̂‖` and `‖q − q̂‖` (rounded up).
    rounded_norms: Vec<f64>,
    error_norms: Vec<f64>,
}

impl Bf16Queries {
    /// Queries given as rows of the targets' dimension `d ≥ 1`, row-major in `rows`, for the
    /// targets `t`.
    pub(crate) fn new(rows: &[f32], t: &Bf16Targets) -> Self {
        let d = t.d;
        assert!(
            d > 0 && rows.len().is_multiple_of(d),
            "whole rows of the targets' dimension"
        );
        let b = rows.len() / d;
        let b_pad = b.div_ceil(PANEL) * PANEL;
        let k_blocks = t.k_blocks;
        let mut data = vec![0u16; b_pad / TILE_ROWS * k_blocks * TILE_LEN];
        let (mut rounded_norms, mut error_norms) = (Vec::with_capacity(b), Vec::with_capacity(b));
        let mut rounded = Vec::with_capacity(d);
        for (r, x) in rows.chunks_exact(d).enumerate() {
            let (q, e) = round_with_norms(x, &mut rounded);
            rounded_norms.push(q);
            error_norms.push(e);
            // Query r's 32 coordinates of each block are row r % 16 of that block's tile.
            let tile_base = (r / TILE_ROWS) * k_blocks * TILE_LEN + (r % TILE_ROWS) * TILE_K;
            for (block, chunk) in rounded.chunks(TILE_K).enumerate() {
                data[tile_base + block * TILE_LEN..][..chunk.len()].copy_from_slice(chunk);
            }
        }
        Bf16Queries {
            data,
            b_pad,
            k_blocks,
            rounded_norms,
            error_norms,
        }
    }

    /// The bound on `|g − q·t|` for query `r` (whose f32 norm is `q_norm`) and any target of
    /// f32 norm at most `t_norm_max` (module docs).
    pub(crate) fn dot_error(&self, r: usize, q_norm: f64, t: &Bf16Targets, t_norm_max: f64) -> f64 {
        let d = (self.k_blocks * TILE_K) as f64;
        let u = f64::from(f32::EPSILON); // 2⁻²³
        let gamma = d * u / (1.0 - d * u);
        let (eq, et) = (self.error_norms[r], t.error_norm_max);
        eq * t_norm_max
            + q_norm * et
            + eq * et
            + gamma * self.rounded_norms[r] * t.rounded_norm_max
            + d * f64::from(f32::MIN_POSITIVE)
    }

    /// The length of [`Self::scores`]' output: `b_pad × n_pad`.
    pub(crate) fn scores_len(&self, t: &Bf16Targets) -> usize {
        self.b_pad * t.n_pad
    }

    /// `out[r · n_pad + y] = q̂_r · t̂_y` for every query `r` of the block and every (padded)
    /// target `y`, `n_pad = t.n_pad()`, overwriting all of `out` (length
    /// [`Self::scores_len`]). Call only where [`available`] is true.
    pub(crate) fn scores(&self, t: &Bf16Targets, out: &mut [f32]) {
        assert!(available(), "the AMX tile unit is not available");
        assert_eq!(self.k_blocks, t.k_blocks);
        assert_eq!(
            out.len(),
            self.scores_len(t),
            "one score per query and target"
        );
        let group_len = t.k_blocks * TILE_LEN;
        let row_bytes = t.n_pad * std::mem::size_of::<f32>();
        let config = TileConfig::all_full();
        // SAFETY: the unit is available and this thread may use it (`available`). Every tile
        // load reads 16 rows of 64 bytes at a stride of 64 from a tile start inside `self.data`
        // or `t.data` (sized for `b_pad`, `n_pad` and `k_blocks` whole tiles), and every store
        // writes 16 rows of 64 bytes at a stride of `row_bytes` starting at a row `< b_pad` and
        // column `< n_pad` that is a multiple of 16, inside `out` (`b_pad × n_pad`).
        unsafe {
            asm!("ldtilecfg [{0}]", in(reg) config.0.as_ptr(), options(nostack, readonly));
            for panel in 0..self.b_pad / PANEL {
                let a0 = self.data.as_ptr().add(2 * panel * group_len);
                let a1 = a0.add(group_len);
                for pair in 0..t.n_pad / PANEL {
                    let b0 = t.data.as_ptr().add(2 * pair * group_len);
                    let b1 = b0.add(group_len);
                    let c = out.as_mut_ptr().add(panel * PANEL * t.n_pad + pair * PANEL);
                    panel_product(a0, a1, b0, b1, self.k_blocks, c, row_bytes);
                }
            }
            asm!("tilerelease", options(nostack, nomem));
        }
    }
}

/// The tile configuration: palette 1, all eight tiles 16 rows of 64 bytes.
#[repr(C, align(64))]
struct TileConfig([u8; 64]);

impl TileConfig {
    fn all_full() -> Self {
        let mut c = [0u8; 64];
        c[0] = 1;
        for tile in 0..8 {
            c[16 + 2 * tile] = 64; // bytes per row (little-endian u16)
            c[48 + tile] = TILE_ROWS as u8;
        }
        TileConfig(c)
    }
}

/// One 32 × 32 block of products: queries `a0` (rows 0–15) and `a1` (16–31) against targets
/// `b0` (0–15) and `b1` (16–31), over `k_blocks` blocks of 32 coordinates (each operand
/// advancing one tile per block), stored at `c` with rows `row_bytes` apart.
///
/// # Safety
/// The tile configuration of [`TileConfig::all_full`] must be loaded on this thread, and the
/// pointers valid as [`Bf16Queries::scores`] states.
#[inline(always)]
unsafe fn panel_product(
    a0: *const u16,
    a1: *const u16,
    b0: *const u16,
    b1: *const u16,
    k_blocks: usize,
    c: *mut f32,
    row_bytes: usize,
) {
    let lower = c.byte_add(TILE_ROWS * row_bytes);
    asm!(
        "tilezero tmm0",
        "tilezero tmm1",
        "tilezero tmm2",
        "tilezero tmm3",
        "2:",
        "tileloadd tmm4, [{a0} + {s64}]",
        "tileloadd tmm6, [{b0} + {s64}]",
        "tdpbf16ps tmm0, tmm4, tmm6",
        "tileloadd tmm7, [{b1} + {s64}]",
        "tdpbf16ps tmm1, tmm4, tmm7",
        "tileloadd tmm5, [{a1} + {s64}]",
        "tdpbf16ps tmm2, tmm5, tmm6",
        "tdpbf16ps tmm3, tmm5, tmm7",
        "add {a0}, 1024",
        "add {a1}, 1024",
        "add {b0}, 1024",
        "add {b1}, 1024",
        "dec {blocks}",
        "jnz 2b",
        "tilestored [{c00} + {ldc}], tmm0",
        "tilestored [{c01} + {ldc}], tmm1",
        "tilestored [{c10} + {ldc}], tmm2",
        "tilestored [{c11} + {ldc}], tmm3",
        a0 = inout(reg) a0 => _,
        a1 = inout(reg) a1 => _,
        b0 = inout(reg) b0 => _,
        b1 = inout(reg) b1 => _,
        blocks = inout(reg) k_blocks => _,
        s64 = in(reg) 64usize,
        c00 = in(reg) c,
        c01 = in(reg) c.add(TILE_ROWS),
        c10 = in(reg) lower,
        c11 = in(reg) lower.add(TILE_ROWS),
        ldc = in(reg) row_bytes,
        options(nostack),
    );
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::SplitMix64;

    #[test]
    fn bf16_rounding_is_to_nearest_even_and_flushes_denormals() {
        assert_eq!(from_bf16(to_bf16(1.0)), 1.0);
        // 1 + 2⁻⁸ is half-way between 1 and 1 + 2⁻⁷: ties to even (1).
        assert_eq!(from_bf16(to_bf16(1.0 + 1.0 / 256.0)), 1.0);
        assert_eq!(from_bf16(to_bf16(1.0 + 3.0 / 256.0)), 1.0 + 4.0 / 256.0);
        assert_eq!(from_bf16(to_bf16(-0.3)), -0.30078125);
        assert_eq!(from_bf16(to_bf16(1e-39)), 0.0);
        let x = 0.123_456_79f32;
        assert!((from_bf16(to_bf16(x)) - x).abs() <= x * (1.0 / 256.0));
    }

    /// The tile products equal an f64 dot product of the bf16 values to f32 accumulation
    /// accuracy, and the f32 vectors' dot product to within the stated bound.
    #[test]
    fn tile_products_are_within_the_bound() {
        if !available() {
            eprintln!("skipped: no AMX tile unit on this machine (or CYCOMATCH_NO_AMX is set)");
            return;
        }
        let mut rng = SplitMix64::new(4);
        for &(b, n, d) in &[(1, 1, 1), (37, 70, 45), (64, 96, 500), (5, 33, 352)] {
            let q: Vec<f32> = (0..b * d).map(|_| (rng.uniform() - 0.5) as f32).collect();
            let t: Vec<f32> = (0..n * d)
                .map(|_| (3.0 * (rng.uniform() - 0.5)) as f32)
                .collect();
            let targets = Bf16Targets::new(n, d, |i, out| out.copy_from_slice(&t[i * d..][..d]));
            let queries = Bf16Queries::new(&q, &targets);
            let mut out = vec![f32::NAN; queries.scores_len(&targets)];
            queries.scores(&targets, &mut out);
            let t_norm_max = (0..n)
                .map(|i| {
                    t[i * d..][..d]
                        .iter()
                        .map(|&x| (x as f64).powi(2))
                        .sum::<f64>()
                })
                .fold(0.0f64, f64::max)
                .sqrt();
            for r in 0..b {
                let qr = &q[r * d..][..d];
                let q_norm = qr.iter().map(|&x| (x as f64).powi(2)).sum::<f64>().sqrt();
                let bound = queries.dot_error(r, q_norm, &targets, t_norm_max);
                for y in 0..n {
                    let ty = &t[y * d..][..d];
                    let g = out[r * targets.n_pad() + y] as f64;
                    let rounded: f64 = qr
                        .iter()
                        .zip(ty)
                        .map(|(&a, &c)| from_bf16(to_bf16(a)) as f64 * from_bf16(to_bf16(c)) as f64)
                        .sum();
                    let exact: f64 = qr.iter().zip(ty).map(|(&a, &c)| a as f64 * c as f64).sum();
                    assert!(
                        (g - rounded).abs() <= 1e-5 * (1.0 + rounded.abs()),
                        "{g} {rounded}"
                    );
                    assert!(
                        (g - exact).abs() <= bound,
                        "b {b} n {n} d {d}: {g} {exact} {bound}"
                    );
                }
            }
        }
    }
}
