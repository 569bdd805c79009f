//! The `geodesics` stage: its parameters and its entry point.

use super::dijkstra::EdgeGraph;
use super::solver::GeodesicSolver;
use super::GeodesicError;
use crate::mesh::Mesh;
use crate::stage::Stage;
use serde::{Deserialize, Serialize};

/// How distances are computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GeodesicMethod {
    /// First-order Kimmel–Sethian fast marching with obtuse unfolding (the reference's choice).
    #[default]
    FastMarching,
    /// Shortest paths along edges: fast but several per cent too long; for comparison only.
    EdgeDijkstra,
}

/// Parameters of the `geodesics` stage.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GeodesicParams {
    pub method: GeodesicMethod,
    /// 0 (the default): the full n × n matrix. N > 0: rows from N farthest-point samples only
    /// (`sampled.rs`, docs/algorithm.md §2b), for large shapes. Left out of the key's JSON
    /// when 0, so that full-matrix entries keep the keys they had before the option existed.
    #[serde(skip_serializing_if = "is_zero")]
    pub samples: usize,
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

/// The per-shape stage computing the dense, symmetrised geodesic distance matrix.
#[derive(Debug, Clone, Copy, Default)]
pub struct Geodesics;

impl Stage for Geodesics {
    const NAME: &'static str = "geodesics";
    const VERSION: u32 = 1;
    type Params = GeodesicParams;
}

impl Geodesics {
    /// Writes the f32 row-major n × n matrix of `mesh` into `out` (length n²), e.g. a memory map.
    pub fn run_into(
        mesh: &Mesh,
        params: &GeodesicParams,
        out: &mut [f32],
    ) -> Result<(), GeodesicError> {
        match params.method {
            GeodesicMethod::FastMarching => GeodesicSolver::new(mesh).distance_matrix_into(out),
            GeodesicMethod::EdgeDijkstra => EdgeGraph::new(mesh).distance_matrix_into(out),
        }
    }

    /// The sampled form (`params.samples > 0`): rows from that many farthest-point samples.
    pub fn run_sampled(
        mesh: &Mesh,
        params: &GeodesicParams,
    ) -> Result<super::SampledGeodesics, GeodesicError> {
        let samples = super::farthest_point_samples(mesh, params.samples);
        if samples.is_empty() {
            return Err(GeodesicError::NoSources);
        }
        super::SampledGeodesics::compute(mesh, params.method, samples)
    }

    /// As [`Geodesics::run_into`], allocating the matrix.
    pub fn run(mesh: &Mesh, params: &GeodesicParams) -> Result<Vec<f32>, GeodesicError> {
        let mut out = vec![0.0f32; super::matrix::matrix_len(mesh.n_vertices())?];
        Self::run_into(mesh, params, &mut out)?;
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn params_default_to_fast_marching_and_round_trip() {
        let p = GeodesicParams::default();
        assert_eq!(p.method, GeodesicMethod::FastMarching);
        let json = serde_json::to_string(&p).unwrap();
        assert_eq!(json, r#"{"method":"fast_marching"}"#);
        let sampled = GeodesicParams {
            samples: 2000,
            ..p.clone()
        };
        let json = serde_json::to_string(&sampled).unwrap();
        assert_eq!(json, r#"{"method":"fast_marching","samples":2000}"#);
        assert_eq!(
            serde_json::from_str::<GeodesicParams>(&json).unwrap(),
            sampled
        );
        let back: GeodesicParams = serde_json::from_str(r#"{"method":"edge_dijkstra"}"#).unwrap();
        assert_eq!(back.method, GeodesicMethod::EdgeDijkstra);
        assert_eq!(serde_json::from_str::<GeodesicParams>("{}").unwrap(), p);
        assert!(serde_json::from_str::<GeodesicParams>(r#"{"methd":"x"}"#).is_err());
        assert_eq!(Geodesics::NAME, "geodesics");
    }
}
