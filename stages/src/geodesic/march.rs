//! Marching from a set of sources: the hot loop of the whole stage.
//!
//! A `Workspace` holds the per-thread scratch (accepted flags and the heap) so that the
//! all-pairs matrix allocates nothing per source: only O(n) per thread, reset in O(n).

use super::heap::RadixHeap;
use super::solver::{GeodesicSolver, Stencil};
use super::GeodesicError;

/// Reusable scratch for one thread marching one source set at a time.
#[derive(Debug, Clone, Default)]
pub struct Workspace {
    pub(crate) accepted: Vec<bool>,
    pub(crate) heap: RadixHeap,
    /// Distances of the current march, in the marcher's internal vertex order.
    pub(crate) dist: Vec<f64>,
}

impl Workspace {
    pub fn new(n_vertices: usize) -> Self {
        Self {
            accepted: vec![false; n_vertices],
            heap: RadixHeap::default(),
            dist: vec![f64::INFINITY; n_vertices],
        }
    }

    /// Prepares for a march over `n` vertices: all far, nothing queued.
    pub(crate) fn reset(&mut self, n: usize) {
        self.accepted.clear();
        self.accepted.resize(n, false);
        self.dist.clear();
        self.dist.resize(n, f64::INFINITY);
        self.heap.clear();
    }
}

/// Checks the source list: non-empty, every index a vertex.
pub(crate) fn check_sources(n: usize, sources: &[u32]) -> Result<(), GeodesicError> {
    if sources.is_empty() {
        return Err(GeodesicError::NoSources);
    }
    if let Some(&s) = sources.iter().find(|&&s| s as usize >= n) {
        return Err(GeodesicError::SourceOutOfRange {
            vertex: s,
            n_vertices: n,
        });
    }
    Ok(())
}

/// Planar first-order update of the target from two accepted supports at distances `da`
/// (the vertex just accepted) and `db`; `None` when the wave would not arrive from inside the
/// angle. Distances are shifted by their minimum first, so the quadratic works on numbers of
/// the size of an edge rather than of the whole distance (no cancellation far from the source).
#[inline(always)]
fn two_point(inc: &Stencil, da: f64, db: f64) -> Option<f64> {
    let (qa, qc, qb) = (inc.q_self as f64, inc.q_cross as f64, inc.q_other as f64);
    let s = qa + 2.0 * qc + qb;
    if s.is_nan() || s <= 0.0 {
        return None;
    }
    let m = da.min(db);
    let (ta, tb) = (da - m, db - m);
    let qta = qa * ta + qc * tb;
    let qtb = qc * ta + qb * tb;
    let p = qta + qtb;
    let r = ta * qta + tb * qtb;
    let disc = p * p - s * (r - 1.0);
    if disc.is_nan() || disc < 0.0 {
        return None;
    }
    let d = (p + disc.sqrt()) / s;
    // Causality: the upwind direction -g = Eᵀλ with λ = Q (d 1 - t) ≥ 0 lies in the angle;
    // and the value is not below a support's (which the obtuse fallback could otherwise give).
    let (ua, ub) = (d - ta, d - tb);
    if qa * ua + qc * ub >= 0.0 && qc * ua + qb * ub >= 0.0 && ua >= 0.0 && ub >= 0.0 {
        // Never below the accepted value, even by rounding: keeps the queue monotone.
        Some((m + d).max(da))
    } else {
        None
    }
}

impl GeodesicSolver {
    /// Marches from `sources` (input indices, already checked) into `ws.dist`, in internal order.
    pub(crate) fn march(&self, sources: &[u32], ws: &mut Workspace) {
        self.march_until(sources, None, ws);
    }

    /// [`GeodesicSolver::march`], stopped once the vertex `stop` (internal order) is accepted:
    /// its distance is then final and bit-identical to the full march's, and the march has
    /// only covered the ball of that radius (what a geodesic error needs: small for a good map).
    pub(crate) fn march_until(&self, sources: &[u32], stop: Option<u32>, ws: &mut Workspace) {
        ws.reset(self.n);
        let Workspace {
            accepted,
            heap,
            dist,
        } = ws;
        for &s in sources {
            let s = self.rank[s as usize];
            dist[s as usize] = 0.0;
            heap.push(0.0, s);
        }
        while let Some((dv, v)) = heap.pop() {
            let vi = v as usize;
            if accepted[vi] || dv > dist[vi] {
                continue; // stale entry (lazy deletion)
            }
            accepted[vi] = true;
            if stop == Some(v) {
                break;
            }
            // The range includes the next vertex's first target (or the sentinel), whose
            // `start` ends the last target's stencils.
            let targets = &self.targets[self.offsets[vi]..=self.offsets[vi + 1]];
            for pair in targets.windows(2) {
                let t = pair[0];
                let w = t.vertex as usize;
                if accepted[w] {
                    continue;
                }
                let mut cand = dv + t.len as f64;
                for st in &self.stencils[t.start..pair[1].start] {
                    let o = st.other as usize;
                    if accepted[o] {
                        if let Some(c) = two_point(st, dv, dist[o]) {
                            cand = cand.min(c);
                        }
                    }
                }
                if cand < dist[w] {
                    dist[w] = cand;
                    heap.push(cand, t.vertex);
                }
            }
        }
    }

    /// The last march's distances in input vertex order, converted by `f`, into `out`.
    #[inline]
    pub(crate) fn gather<T>(&self, ws: &Workspace, out: &mut [T], f: impl Fn(f64) -> T) {
        for (o, &r) in out.iter_mut().zip(&self.rank) {
            *o = f(ws.dist[r as usize]);
        }
    }

    /// Geodesic distance from the nearest of `sources` to every vertex (`+inf` if unreachable).
    pub fn distances_from(&self, sources: &[u32]) -> Result<Vec<f64>, GeodesicError> {
        let mut out = vec![0.0; self.n];
        self.distances_from_into(sources, &mut Workspace::new(self.n), &mut out)?;
        Ok(out)
    }

    /// The distance from `from` to `to` for each pair, each by a march stopped at `to` (in
    /// parallel): exactly the value the full march from `from` gives at `to`.
    pub fn distances_between(&self, pairs: &[(u32, u32)]) -> Result<Vec<f64>, GeodesicError> {
        use rayon::prelude::*;
        for &(a, b) in pairs {
            check_sources(self.n, &[a, b])?;
        }
        Ok(pairs
            .par_iter()
            .map_init(
                || Workspace::new(self.n),
                |ws, &(a, b)| {
                    let stop = self.rank[b as usize];
                    self.march_until(&[a], Some(stop), ws);
                    ws.dist[stop as usize]
                },
            )
            .collect())
    }

    /// As [`GeodesicSolver::distances_from`], into `out` (length n) with caller-owned scratch,
    /// for callers that query many source sets and want no allocation per query.
    pub fn distances_from_into(
        &self,
        sources: &[u32],
        ws: &mut Workspace,
        out: &mut [f64],
    ) -> Result<(), GeodesicError> {
        check_sources(self.n, sources)?;
        if out.len() != self.n {
            return Err(GeodesicError::OutputLength {
                expected: self.n,
                got: out.len(),
            });
        }
        self.march(sources, ws);
        self.gather(ws, out, |d| d);
        Ok(())
    }
}
