//! `cycomatch.geodesic_error`: the evaluation's per-edge figure, from numpy arrays.

use crate::errors::OrPy;
use crate::interrupt;
use crate::mesh::PyMesh;
use crate::views;
use cycomatch::stages::fmap::DistanceMatrix;
use numpy::{IntoPyArray, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;

fn indices(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<Vec<u32>> {
    let a = views::contiguous(obj, "int64")?;
    let a: PyReadonlyArray1<i64> = a.extract().map_err(|_| {
        pyo3::exceptions::PyValueError::new_err(format!("{what}: expected a 1-d integer array"))
    })?;
    a.as_array()
        .iter()
        .enumerate()
        .map(|(i, &v)| {
            u32::try_from(v).map_err(|_| {
                pyo3::exceptions::PyValueError::new_err(format!(
                    "{what}[{i}] = {v}: not a 0-based vertex index"
                ))
            })
        })
        .collect()
}

/// geodesic_error(p2p, gt_a, gt_b, D_b, *, diameter=None, area=None) -> dict
///
/// The mean geodesic error of the point map ``p2p`` from shape A to shape B (``p2p[i]`` is the
/// vertex of B matched to vertex ``i`` of A: our SOURCE-to-TARGET direction, pyFM's ``p2p_21``
/// with mesh1 = B, mesh2 = A), over the ground-truth pairs ``(gt_a[k], gt_b[k])``: 0-based vertex
/// indices of A and B of the same point (for the benchmarks' ``.vts`` files, the 1-based
/// lines minus 1). The error of pair k is ``D_b[p2p[gt_a[k]], gt_b[k]]``.
///
/// ``D_b`` is B's (n_b, n_b) geodesic matrix in the same vertex order as ``p2p`` and ``gt_b``
/// (``mesh_b.geodesics()``), or the ``Mesh`` B itself: then its stored matrix is read in place,
/// and ``diameter`` and ``area`` default to B's stored geodesic diameter and surface area, so
/// the figures are those of ``cycomatch eval`` and ``cycomatch match`` to the last bit. With an
/// array, ``diameter`` defaults to its largest finite entry (as the geodesics stage computes
/// it) and ``area`` to none (``mean_error_sqrt_area`` is then None).
///
/// Returns ``{"mean_error_diameter": float, "mean_error_sqrt_area": float | None,
/// "per_point": (len(gt_a),) float64 array of errors over the diameter}``.
#[pyfunction]
#[pyo3(signature = (p2p, gt_a, gt_b, d_b, *, diameter = None, area = None))]
pub fn geodesic_error<'py>(
    py: Python<'py>,
    p2p: &Bound<'py, PyAny>,
    gt_a: &Bound<'py, PyAny>,
    gt_b: &Bound<'py, PyAny>,
    d_b: &Bound<'py, PyAny>,
    diameter: Option<f64>,
    area: Option<f64>,
) -> PyResult<Bound<'py, PyDict>> {
    let map = indices(p2p, "p2p")?;
    let (ga, gb) = (indices(gt_a, "gt_a")?, indices(gt_b, "gt_b")?);
    if ga.len() != gb.len() {
        return Err(pyo3::exceptions::PyValueError::new_err(format!(
            "gt_a and gt_b have different lengths ({} and {}): they must list the same points",
            ga.len(),
            gb.len()
        )));
    }
    let n_source = map.len();
    let summary = if let Ok(mesh) = d_b.cast::<PyMesh>() {
        let mesh = mesh.get();
        let stages = cycomatch::run::shape::ShapeStages::open(
            mesh.cache.as_deref(),
            mesh.overlay.as_deref(),
            &[],
        )
        .or_py()?;
        let shape = &mesh.shape;
        let g = interrupt::run_uncancellable(py, || stages.geodesics(shape))?.or_py()?;
        // The stored matrix is in canonical order: translate B's indices, not the matrix.
        let n_b = shape.mesh.n_vertices();
        let check = |v: u32, what: &str| -> PyResult<u32> {
            if (v as usize) < n_b {
                Ok(shape.to_canonical(v))
            } else {
                Err(pyo3::exceptions::PyValueError::new_err(format!(
                    "{what}: vertex {v} of B, which has {n_b} vertices"
                )))
            }
        };
        let map_c = map
            .iter()
            .map(|&v| check(v, "p2p"))
            .collect::<PyResult<Vec<_>>>()?;
        let pairs = ga
            .iter()
            .zip(&gb)
            .map(|(&a, &b)| Ok((a, check(b, "gt_b")?)))
            .collect::<PyResult<Vec<_>>>()?;
        let diameter = diameter.unwrap_or(g.diameter);
        let area = area.unwrap_or_else(|| shape.mesh.total_area());
        cycomatch::stages::eval::geodesic_error(
            &map_c,
            &pairs,
            n_source,
            g.matrix(),
            diameter,
            area,
        )
        .map(|s| (s, true))
    } else {
        let d = views::contiguous(d_b, "float32")?;
        let d: PyReadonlyArray2<f32> = d.extract().map_err(|_| {
            pyo3::exceptions::PyValueError::new_err("D_b: expected a square 2-d array or a Mesh")
        })?;
        let n = d.as_array().nrows();
        let slice = d.as_slice()?;
        let matrix = DistanceMatrix::new(n, slice)
            .map_err(|e| pyo3::exceptions::PyValueError::new_err(format!("D_b: {e}")))?;
        let diameter =
            diameter.unwrap_or_else(|| cycomatch::stages::geodesic::diameter(slice) as f64);
        let pairs: Vec<(u32, u32)> = ga.iter().copied().zip(gb.iter().copied()).collect();
        cycomatch::stages::eval::geodesic_error(
            &map,
            &pairs,
            n_source,
            matrix,
            diameter,
            area.unwrap_or(f64::NAN),
        )
        .map(|s| (s, area.is_some()))
    };
    let (s, with_area) =
        summary.map_err(|e| pyo3::exceptions::PyValueError::new_err(e.to_string()))?;
    let out = PyDict::new(py);
    out.set_item("mean_error_diameter", s.mean_error_diameter)?;
    out.set_item(
        "mean_error_sqrt_area",
        with_area.then_some(s.mean_error_sqrt_area),
    )?;
    out.set_item("per_point", s.per_point.into_pyarray(py))?;
    Ok(out)
}
