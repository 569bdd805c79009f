//! The generalised eigenproblem W φ = λ A φ restricted to the vertices that carry mass.
//!
//! Vertices with zero lumped mass (unreferenced, or only in degenerate faces) have an all-zero
//! row in W as well (see `laplacian`), so they decouple: any vector supported on them is a
//! "zero over zero" pair. We drop them from the problem and give them the value 0 in every
//! eigenvector. This keeps Φᵀ A Φ = I exact and keeps spurious zero modes out of the basis;
//! giving them a tiny mass instead would add one meaningless λ = 0 pair per such vertex.

use faer::sparse::{SparseColMat, Triplet};

/// W and A on the active (positive-mass) vertices, and the maps to and from the mesh's indices.
pub struct ActiveProblem {
    /// Stiffness restricted to active vertices.
    pub w: SparseColMat<usize, f64>,
    /// Lumped mass of each active vertex (> 0).
    pub mass: Vec<f64>,
    /// √mass and 1/√mass, the symmetrising scalings.
    pub sqrt_mass: Vec<f64>,
    pub inv_sqrt_mass: Vec<f64>,
    /// For each active vertex, its mesh index.
    pub to_mesh: Vec<usize>,
}

impl ActiveProblem {
    pub fn new(w: &SparseColMat<usize, f64>, mass: &[f64]) -> Self {
        let n = mass.len();
        let mut from_mesh = vec![usize::MAX; n];
        let mut to_mesh = Vec::with_capacity(n);
        for (i, &m) in mass.iter().enumerate() {
            if m > 0.0 {
                from_mesh[i] = to_mesh.len();
                to_mesh.push(i);
            }
        }
        let na = to_mesh.len();
        let wr = w.as_ref();
        let (col_ptr, row_idx, val) = (wr.col_ptr(), wr.row_idx(), wr.val());
        let mut triplets = Vec::with_capacity(val.len());
        for (ja, &j) in to_mesh.iter().enumerate() {
            for p in col_ptr[j]..col_ptr[j + 1] {
                let ia = from_mesh[row_idx[p]];
                if ia != usize::MAX {
                    triplets.push(Triplet::new(ia, ja, val[p]));
                }
            }
        }
        let w = SparseColMat::try_new_from_triplets(na, na, &triplets)
            .expect("restricted indices are in range");
        let mass: Vec<f64> = to_mesh.iter().map(|&i| mass[i]).collect();
        let sqrt_mass: Vec<f64> = mass.iter().map(|m| m.sqrt()).collect();
        let inv_sqrt_mass = sqrt_mass.iter().map(|s| 1.0 / s).collect();
        Self {
            w,
            mass,
            sqrt_mass,
            inv_sqrt_mass,
            to_mesh,
        }
    }

    pub fn n(&self) -> usize {
        self.mass.len()
    }

    pub fn total_mass(&self) -> f64 {
        self.mass.iter().sum()
    }

    /// W − s·A, with the same sparsity pattern as W (W always stores its diagonal).
    pub fn shifted(&self, s: f64) -> SparseColMat<usize, f64> {
        let wr = self.w.as_ref();
        let (col_ptr, row_idx, val) = (wr.col_ptr(), wr.row_idx(), wr.val());
        let mut triplets = Vec::with_capacity(val.len() + self.n());
        for j in 0..self.n() {
            for p in col_ptr[j]..col_ptr[j + 1] {
                triplets.push(Triplet::new(row_idx[p], j, val[p]));
            }
            triplets.push(Triplet::new(j, j, -s * self.mass[j]));
        }
        SparseColMat::try_new_from_triplets(self.n(), self.n(), &triplets)
            .expect("indices are in range")
    }
}
