//! The dense all-pairs matrix: one march per source in parallel, then in-place symmetrisation.
//!
//! Memory is the point of this file. At n = 12 500 the f32 matrix is 625 MB, so the caller
//! hands in the buffer (the top-level crate passes a memory map) and nothing here allocates
//! more than O(n) per thread: rows are written as they are computed, and ½(D + Dᵀ) is formed
//! in place, block pair by block pair.
//!
//! Determinism: every row is a pure function of its source, and every symmetrised entry is a
//! pure function of the two entries it averages, so the matrix is bit-identical whatever the
//! number of threads or the order rayon runs the tasks in.

use super::dijkstra::EdgeGraph;
use super::march::Workspace;
use super::solver::GeodesicSolver;
use super::GeodesicError;
use rayon::prelude::*;

/// Rows marched per rayon task: enough to amortise the task's scratch allocation, few
/// enough to balance two to dozens of threads on meshes of a few thousand vertices.
const ROWS_PER_TASK: usize = 8;

/// Side of the square blocks the symmetrisation walks (64² f32 = 16 KiB per block).
const BLOCK: usize = 64;

/// Something that marches from a source set: fast marching or the edge-graph baseline.
pub(crate) trait Marcher: Sync {
    fn n(&self) -> usize;
    /// Marches from `source` and writes the distances (input vertex order) as f32 into `row`.
    fn row(&self, source: u32, ws: &mut Workspace, row: &mut [f32]);
}

impl Marcher for GeodesicSolver {
    fn n(&self) -> usize {
        self.n
    }
    fn row(&self, source: u32, ws: &mut Workspace, row: &mut [f32]) {
        self.march(&[source], ws);
        self.gather(ws, row, |d| d as f32);
    }
}

impl Marcher for EdgeGraph {
    fn n(&self) -> usize {
        self.n_vertices()
    }
    fn row(&self, source: u32, ws: &mut Workspace, row: &mut [f32]) {
        self.march(&[source], ws);
        for (o, &d) in row.iter_mut().zip(&ws.dist) {
            *o = d as f32;
        }
    }
}

/// n × n, checking that it fits a `usize`.
pub(crate) fn matrix_len(n: usize) -> Result<usize, GeodesicError> {
    n.checked_mul(n).ok_or(GeodesicError::TooLarge { n })
}

/// Fills `out` (n × n, row-major) with the symmetrised all-pairs distances of `m`.
pub(crate) fn fill_matrix<M: Marcher>(m: &M, out: &mut [f32]) -> Result<(), GeodesicError> {
    let n = m.n();
    let expected = matrix_len(n)?;
    if out.len() != expected {
        return Err(GeodesicError::MatrixLength {
            n,
            expected,
            got: out.len(),
        });
    }
    out.par_chunks_mut(ROWS_PER_TASK * n)
        .enumerate()
        .for_each_init(
            || Workspace::new(n),
            |ws, (task, rows)| {
                for (r, row) in rows.chunks_mut(n).enumerate() {
                    m.row((task * ROWS_PER_TASK + r) as u32, ws, row);
                }
            },
        );
    symmetrize_in_place(out, n);
    Ok(())
}

/// A raw pointer that rayon tasks may share; see the safety argument in `symmetrize_in_place`.
#[derive(Clone, Copy)]
struct SharedMatrix(*mut f32);
// SAFETY: only used by `symmetrize_in_place`, whose tasks write disjoint entries.
unsafe impl Send for SharedMatrix {}
unsafe impl Sync for SharedMatrix {}

impl SharedMatrix {
    /// Averages entries (i, j) and (j, i) of the n × n matrix into both.
    ///
    /// # Safety
    /// `i, j < n` for the matrix the pointer came from, and no other thread touches these
    /// two entries meanwhile.
    #[inline(always)]
    unsafe fn average(self, n: usize, i: usize, j: usize) {
        let a = self.0.add(i * n + j);
        let b = self.0.add(j * n + i);
        // In f64, so the result does not depend on which of the two is read first.
        let s = ((*a as f64 + *b as f64) * 0.5) as f32;
        *a = s;
        *b = s;
    }
}

/// Replaces the row-major n × n matrix `m` by ½(m + mᵀ), in place and in parallel.
///
/// Panics if `m.len() != n * n` (a programming error: callers check the buffer first).
pub fn symmetrize_in_place(m: &mut [f32], n: usize) {
    assert_eq!(m.len(), n * n, "symmetrize_in_place: buffer is not n × n");
    let blocks = n.div_ceil(BLOCK);
    let ptr = SharedMatrix(m.as_mut_ptr());
    // Task `bi` owns every entry (r, c) with min(block(r), block(c)) = bi, so two tasks never
    // touch the same entry, and the exclusive borrow of `m` keeps everyone else out.
    (0..blocks).into_par_iter().for_each(move |bi| {
        let rows = bi * BLOCK..((bi + 1) * BLOCK).min(n);
        for bj in bi..blocks {
            let cols = bj * BLOCK..((bj + 1) * BLOCK).min(n);
            for i in rows.clone() {
                for j in cols.clone() {
                    if j > i {
                        // SAFETY: i, j < n; (i, j) and (j, i) belong to task bi only (above).
                        unsafe { ptr.average(n, i, j) };
                    }
                }
            }
        }
    });
}

/// The largest finite entry of a distance matrix: the geodesic diameter. With several
/// components it is the largest of their diameters (unreachable pairs are `+inf` and
/// ignored); 0 for a single vertex.
pub fn diameter(matrix: &[f32]) -> f32 {
    matrix
        .par_chunks(4096)
        .map(|c| {
            c.iter()
                .copied()
                .filter(|d| d.is_finite())
                .fold(0.0f32, f32::max)
        })
        .reduce(|| 0.0, f32::max)
}

impl GeodesicSolver {
    /// The symmetrised all-pairs distance matrix, f32 row-major n × n, into `out`.
    ///
    /// Runs on the current rayon pool; peak extra memory is O(n) per thread.
    /// Unreachable pairs are `+inf`; the diagonal is exactly 0.
    pub fn distance_matrix_into(&self, out: &mut [f32]) -> Result<(), GeodesicError> {
        fill_matrix(self, out)
    }

    /// As [`GeodesicSolver::distance_matrix_into`], allocating the n × n buffer.
    pub fn distance_matrix(&self) -> Result<Vec<f32>, GeodesicError> {
        let mut out = vec![0.0f32; matrix_len(self.n)?];
        fill_matrix(self, &mut out)?;
        Ok(out)
    }

    /// A cheap lower bound of the geodesic diameter when no matrix is computed: `sweeps`
    /// marches, each from the farthest vertex the previous one reached (the double-sweep
    /// heuristic; two or three sweeps usually land within a fraction of a per cent).
    ///
    /// The first march starts at `start`; only that vertex's component is explored.
    pub fn approximate_diameter(&self, start: u32, sweeps: usize) -> Result<f64, GeodesicError> {
        super::march::check_sources(self.n, &[start])?;
        let mut ws = Workspace::new(self.n);
        let mut dist = vec![0.0; self.n];
        let (mut from, mut best) = (start, 0.0f64);
        for _ in 0..sweeps.max(1) {
            self.march(&[from], &mut ws);
            self.gather(&ws, &mut dist, |d| d);
            let (far, d) = dist.iter().enumerate().filter(|(_, d)| d.is_finite()).fold(
                (from as usize, 0.0f64),
                |acc, (i, &d)| if d > acc.1 { (i, d) } else { acc },
            );
            best = best.max(d);
            from = far as u32;
        }
        Ok(best)
    }
}

impl EdgeGraph {
    /// The symmetrised all-pairs edge-path distance matrix (the baseline), into `out`.
    pub fn distance_matrix_into(&self, out: &mut [f32]) -> Result<(), GeodesicError> {
        fill_matrix(self, out)
    }
}
