//! The functional cycle residual `‖C_{c1} ⋯ C_{cm} − I‖_F` of each cycle, for logging.
//!
//! Only the leading `k × k` blocks are multiplied: at k = 500 a triangle costs two 500³
//! products, too much to log for hundreds of cycles, and the leading block is what the
//! refinement works on. `eval::cycle_error` measures the same thing on point maps.

use super::basis::WeightedCycle;
use super::CyclesError;
use faer::{Accum, Mat, MatRef, Par};
use rayon::prelude::*;

/// Product of the leading `k × k` blocks along `edges` (`maps` in graph edge order).
pub fn block_product(blocks: &[MatRef<'_, f64>], edges: &[usize]) -> Mat<f64> {
    let k = blocks.first().map(|b| b.nrows()).unwrap_or(0);
    let mut p = Mat::<f64>::identity(k, k);
    let mut tmp = Mat::<f64>::zeros(k, k);
    for &e in edges {
        faer::linalg::matmul::matmul(&mut tmp, Accum::Replace, &p, blocks[e], 1.0, Par::Seq);
        std::mem::swap(&mut p, &mut tmp);
    }
    p
}

/// `‖Π − I‖_F` per cycle, on the leading `min(k, smallest map dimension)` block.
pub fn cycle_residuals(
    maps: &[Mat<f64>],
    cycles: &[WeightedCycle],
    k: usize,
) -> Result<Vec<f64>, CyclesError> {
    if let Some(&e) = cycles.iter().flat_map(|c| &c.edges).max() {
        if e >= maps.len() {
            return Err(CyclesError::Length {
                what: "functional maps (a cycle names a later edge)",
                expected: e + 1,
                got: maps.len(),
            });
        }
    }
    let k = maps
        .iter()
        .map(|m| m.nrows().min(m.ncols()))
        .min()
        .unwrap_or(0)
        .min(k);
    let blocks: Vec<MatRef<'_, f64>> = maps
        .iter()
        .map(|m| m.as_ref().submatrix(0, 0, k, k))
        .collect();
    Ok(cycles
        .par_iter()
        .map(|c| {
            let p = block_product(&blocks, &c.edges);
            let mut s = 0.0;
            for j in 0..k {
                for i in 0..k {
                    let v = p[(i, j)] - if i == j { 1.0 } else { 0.0 };
                    s += v * v;
                }
            }
            s.sqrt()
        })
        .collect())
}
