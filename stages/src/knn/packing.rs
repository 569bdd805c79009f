//! Row-major copies of selected rows, in the input's own precision: the layout every search
//! reads (contiguous rows for the exact re-check, and the source of the filters' f32 and bf16
//! copies), filled in parallel and reused between the calls of a repeated search.

use faer::MatRef;
use rayon::prelude::*;

use super::KnnScalar;

/// Rows per task in the parallel reductions over targets (the mean).
pub(super) const ROW_CHUNK: usize = 512;

/// Selected rows of a matrix, copied row-major in their own precision (contiguous rows for the
/// exact re-check, which promotes them to f64). The default is empty (a buffer for
/// [`RowMajor::refill`]).
pub(crate) struct RowMajor<S> {
    pub(super) data: Vec<S>,
    pub(super) n: usize,
    pub(super) d: usize,
}

impl<S> Default for RowMajor<S> {
    fn default() -> Self {
        RowMajor {
            data: Vec::new(),
            n: 0,
            d: 0,
        }
    }
}

/// Rows per task of the transposing copy: 32 output rows stay in cache while the columns
/// stream past (a plain column loop strides by d per write).
const TILE: usize = 32;

impl<S: KnnScalar> RowMajor<S> {
    pub(crate) fn from_rows(m: MatRef<'_, S>, rows: &[u32]) -> Self {
        let mut out = RowMajor::default();
        out.refill(m, rows);
        out
    }

    /// Overwrites `self` with `rows` of `m`, reusing its buffer when it is large enough: the
    /// repeated searches of a refinement copy 20–40 MB per call, and fresh allocations of that
    /// size come from the kernel as zeroed pages (page faults were 10 % of Algorithm 1's time).
    pub(crate) fn refill(&mut self, m: MatRef<'_, S>, rows: &[u32]) {
        let d = m.ncols();
        self.n = rows.len();
        self.d = d;
        // Every entry is written below; the resize only touches new capacity.
        self.data.resize(rows.len() * d, S::ZERO);
        if d == 0 {
            return;
        }
        // Row-major input (a transposed product, as `PointMapSearch` makes): rows are copied
        // whole instead of gathered column by column.
        if m.col_stride() == 1 {
            self.data
                .par_chunks_mut(TILE * d)
                .zip(rows.par_chunks(TILE))
                .for_each(|(out, chunk)| {
                    for (dst, &r) in out.chunks_exact_mut(d).zip(chunk) {
                        let row = m.row(r as usize).try_as_row_major();
                        dst.copy_from_slice(row.expect("unit column stride").as_slice());
                    }
                });
            return;
        }
        self.data
            .par_chunks_mut(TILE * d)
            .zip(rows.par_chunks(TILE))
            .for_each(|(out, chunk)| {
                for j in 0..d {
                    let col = m.col(j);
                    for (k, &r) in chunk.iter().enumerate() {
                        out[k * d + j] = col[r as usize];
                    }
                }
            });
    }

    /// The first row with a NaN or infinite entry.
    pub(crate) fn first_non_finite_row(&self) -> Option<usize> {
        let d = self.d.max(1);
        self.data
            .par_chunks(ROW_CHUNK * d)
            .enumerate()
            .find_map_first(|(chunk, rows)| {
                rows.chunks_exact(d)
                    .position(|row| row.iter().any(|x| !x.to_f64().is_finite()))
                    .map(|i| chunk * ROW_CHUNK + i)
            })
    }

    pub(crate) fn row(&self, i: usize) -> &[S] {
        &self.data[i * self.d..(i + 1) * self.d]
    }
}
