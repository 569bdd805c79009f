//! `cycomatch.match`: one pair of meshes in memory, through the library's `run::pair`.

use crate::convert;
use crate::errors::OrPy;
use crate::interrupt;
use crate::mesh::{mesh_from_arrays, PyMesh};
use cycomatch::engine::{CancelToken, ShapeInput};
use cycomatch::run::pair::{self, PairInit, PairOptions, PairRefiner, PairRequest, PairTruth};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyReadonlyArray1};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};
use std::path::PathBuf;

/// A serde value as the Python value `json.loads` makes of it.
pub fn to_python<'py, T: serde::Serialize>(py: Python<'py>, v: &T) -> PyResult<Bound<'py, PyAny>> {
    let text = serde_json::to_string(v)
        .map_err(|e| pyo3::exceptions::PyRuntimeError::new_err(e.to_string()))?;
    py.import("json")?.call_method1("loads", (text,))
}

fn indices(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<Vec<u32>> {
    let a = crate::views::contiguous(obj, "int64")?;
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

fn init_of(init: &str, init_map: Option<&Bound<'_, PyAny>>) -> PyResult<PairInit> {
    if let Some(m) = init_map {
        return Ok(PairInit::Given(indices(m, "init_map")?));
    }
    match init {
        "fit_and_shot" | "fit-and-shot" => Ok(PairInit::FitAndShot),
        "shot" => Ok(PairInit::Shot),
        "descriptor_fit" | "descriptor-fit" => Ok(PairInit::DescriptorFit),
        other => Err(pyo3::exceptions::PyValueError::new_err(format!(
            "init={other:?}: one of \"fit_and_shot\" (default), \"descriptor_fit\", \"shot\" \
             (or give init_map=)"
        ))),
    }
}

fn refiner_of(refiner: &str) -> PyResult<PairRefiner> {
    match refiner {
        "algorithm1" => Ok(PairRefiner::Algorithm1),
        "zoomout" => Ok(PairRefiner::Zoomout),
        "none" => Ok(PairRefiner::None),
        other => Err(pyo3::exceptions::PyValueError::new_err(format!(
            "refiner={other:?}: one of \"algorithm1\" (default), \"zoomout\", \"none\""
        ))),
    }
}

/// Ground truth: "identity", or a pair (gt_a, gt_b) of 0-based vertex index arrays.
fn truth_of(gt: Option<&Bound<'_, PyAny>>, na: usize, nb: usize) -> PyResult<Option<PairTruth>> {
    let Some(gt) = gt else { return Ok(None) };
    if let Ok(s) = gt.extract::<String>() {
        if s != "identity" {
            return Err(pyo3::exceptions::PyValueError::new_err(format!(
                "gt={s:?}: \"identity\" or a pair (gt_a, gt_b) of vertex index arrays"
            )));
        }
        if na != nb {
            return Err(pyo3::exceptions::PyValueError::new_err(format!(
                "gt=\"identity\" needs meshes with the same vertex count ({na} and {nb})"
            )));
        }
        return Ok(Some(PairTruth {
            pairs: (0..na as u32).map(|i| (i, i)).collect(),
            symmetric: None,
        }));
    }
    let t = gt.cast::<PyTuple>().map_err(|_| {
        pyo3::exceptions::PyValueError::new_err(
            "gt: \"identity\" or a pair (gt_a, gt_b) of vertex index arrays",
        )
    })?;
    if t.len() != 2 {
        return Err(pyo3::exceptions::PyValueError::new_err(
            "gt: a pair (gt_a, gt_b) of vertex index arrays",
        ));
    }
    let (a, b) = (
        indices(&t.get_item(0)?, "gt_a")?,
        indices(&t.get_item(1)?, "gt_b")?,
    );
    if a.len() != b.len() {
        return Err(pyo3::exceptions::PyValueError::new_err(format!(
            "gt_a and gt_b have different lengths ({} and {}): they must list the same points",
            a.len(),
            b.len()
        )));
    }
    Ok(Some(PairTruth {
        pairs: a.into_iter().zip(b).collect(),
        symmetric: None,
    }))
}

/// A shape from a Mesh or from (vertices, faces).
fn shape_of(
    verts: &Bound<'_, PyAny>,
    faces: Option<&Bound<'_, PyAny>>,
    name: &str,
) -> PyResult<ShapeInput> {
    if let Ok(m) = verts.cast::<PyMesh>() {
        return Ok(m.get().shape.clone());
    }
    let faces = faces.ok_or_else(|| {
        pyo3::exceptions::PyTypeError::new_err("faces are needed with a vertex array")
    })?;
    Ok(ShapeInput::new(name, mesh_from_arrays(verts, faces)?))
}

/// The store argument: None → the default store (as `cycomatch match`), False → a temporary
/// store removed afterwards, a path → that store.
pub fn store_of(cache: Option<&Bound<'_, PyAny>>) -> PyResult<Option<PathBuf>> {
    match cache {
        None => Ok(Some(cycomatch::run::store::store_dir(None))),
        Some(c) if c.is_none() => Ok(Some(cycomatch::run::store::store_dir(None))),
        Some(c) if c.extract::<bool>().is_ok_and(|b| !b) => Ok(None),
        Some(c) => Ok(Some(cycomatch::run::store::store_dir(Some(
            &c.extract::<PathBuf>()?,
        )))),
    }
}

/// match(verts_a, faces_a, verts_b, faces_b, *, init="fit_and_shot", refiner="algorithm1",
/// cache=None, cache_overlay=None, overrides=None, gt=None, init_map=None, names=None)
///
/// Matches shape A to shape B, exactly as ``cycomatch match A B`` does (the same stages,
/// parameters and cache entries, so the same bits): both eigenbases, geodesic matrices and
/// SHOT descriptors, an initial map (``init``: both the descriptor fit and SHOT nearest
/// neighbours with Algorithm 1 from each, one kept; ``"descriptor_fit"``; ``"shot"``; or a
/// given ``init_map``, an A->B index array), then ``refiner`` (``"algorithm1"``, ``"zoomout"``,
/// ``"none"``).
///
/// ``verts_*`` are (n, 3) float arrays and ``faces_*`` (m, 3) 0-based index arrays; a
/// ``cycomatch.Mesh`` may stand for A or B (then pass None as its faces). ``overrides`` are the
/// CLI's ``--set`` keys: ``{"refine.alpha": 0.4, "zoomout.k_end": 80}``. ``cache``: None for
/// the default store (``.cycomatch-cache`` here, or ``CYCOMATCH_CACHE``), a folder, or False
/// for a temporary store removed afterwards. ``gt``: ``"identity"`` or ``(gt_a, gt_b)`` 0-based
/// index arrays of the same points, to get the geodesic error. ``names`` (default ("A", "B"))
/// only label cache entries.
///
/// Returns a ``MatchResult``: ``p2p_ab`` (for each vertex of A its vertex of B), ``fmap``,
/// ``rounds``, ``errors``, ``stages``, ``seconds``. Runs with the GIL released; Ctrl-C stops it
/// at the next stage boundary (what was computed stays cached) and raises KeyboardInterrupt.
#[pyfunction(name = "match")]
#[pyo3(signature = (verts_a, faces_a, verts_b, faces_b, *, init = "fit_and_shot", refiner = "algorithm1", cache = None, cache_overlay = None, overrides = None, gt = None, init_map = None, names = None))]
#[allow(clippy::too_many_arguments)]
pub fn match_pair(
    py: Python<'_>,
    verts_a: &Bound<'_, PyAny>,
    faces_a: Option<&Bound<'_, PyAny>>,
    verts_b: &Bound<'_, PyAny>,
    faces_b: Option<&Bound<'_, PyAny>>,
    init: &str,
    refiner: &str,
    cache: Option<&Bound<'_, PyAny>>,
    cache_overlay: Option<PathBuf>,
    overrides: Option<&Bound<'_, PyDict>>,
    gt: Option<&Bound<'_, PyAny>>,
    init_map: Option<&Bound<'_, PyAny>>,
    names: Option<(String, String)>,
) -> PyResult<MatchResult> {
    let names = names.unwrap_or_else(|| ("A".into(), "B".into()));
    let source = shape_of(verts_a, faces_a, &names.0)?;
    let target = shape_of(verts_b, faces_b, &names.1)?;
    let init = init_of(init, init_map)?;
    let refiner = refiner_of(refiner)?;
    let set = convert::overrides(overrides)?;
    let mut config = pair::settings(&set).or_py()?;
    if let Some(note) = pair::auto_samples::apply(
        &mut config,
        pair::auto_samples::samples_chosen(&set),
        [source.mesh.n_vertices(), target.mesh.n_vertices()],
        refiner,
    ) {
        eprintln!("cycomatch: {note}");
    }
    let truth = truth_of(gt, source.mesh.n_vertices(), target.mesh.n_vertices())?;
    let cancel = CancelToken::new();
    let options = PairOptions {
        store: store_of(cache)?,
        overlay: cycomatch_cache::resolve_overlay_dir(cache_overlay.as_deref()),
        cancel: Some(cancel.clone()),
    };
    let request = PairRequest {
        source,
        target,
        init,
        refiner,
        config,
        truth,
    };
    let flag = cancel.flag();
    let result = interrupt::run(py, &flag, || pair::match_pair(request, &options))?.or_py()?;
    MatchResult::new(py, result)
}

/// The result of ``cycomatch.match``: arrays are copies (owned), in the meshes' own vertex
/// order.
#[pyclass(frozen, name = "MatchResult", module = "cycomatch")]
pub struct MatchResult {
    /// (n_A,) int64: for each vertex i of A, its vertex p2p_ab[i] of B (SOURCE-to-TARGET; the
    /// CLI's map file). pyFM's ``p2p_21`` with mesh1 = B, mesh2 = A.
    #[pyo3(get)]
    p2p_ab: Py<PyAny>,
    /// (n_A,) int64: the initial map the refiner started from (the kept start's, with two).
    #[pyo3(get)]
    initial_p2p_ab: Py<PyAny>,
    /// (k_A, k_B) float64 functional map of the final map, or None (SHOT or given maps without
    /// a refiner): ``Phi_A @ fmap ~ Phi_B[p2p_ab]``, rows over A's basis, columns over B's, so it
    /// carries a function's coefficients on B to A — pyFM's ``FM_12`` with mesh1 = B,
    /// mesh2 = A. Bases: ``Mesh.eigenbasis()`` of each shape (input order).
    #[pyo3(get)]
    fmap: Py<PyAny>,
    /// Algorithm 1's outer iterations (threshold, landmarks kept, extracted dimension, mean
    /// LMD), one dict each, or None.
    #[pyo3(get)]
    rounds: Py<PyAny>,
    /// With two initial maps: which refined map was kept (0: the fit, 1: SHOT) and each one's
    /// scores; else None.
    #[pyo3(get)]
    start_choice: Py<PyAny>,
    /// With ``gt``: ``{"mean_error_diameter", "mean_error_sqrt_area",
    /// "initial_mean_error_diameter", "flip_rate"}`` (as ``cycomatch match`` prints); else None.
    #[pyo3(get)]
    errors: Py<PyAny>,
    /// The final map's orientation agreement in [-1, 1] (1: every triangle keeps its winding).
    #[pyo3(get)]
    orientation_agreement: Option<f64>,
    /// Per stage: ``{"computed", "cached", "compute_seconds"}``.
    #[pyo3(get)]
    stages: Py<PyAny>,
    /// Wall-clock seconds of the whole match.
    #[pyo3(get)]
    seconds: f64,
    /// Damaged cache entries found, quarantined and recomputed (one line each).
    #[pyo3(get)]
    repaired: Vec<String>,
    /// One line per mesh that is not one manifold component.
    #[pyo3(get)]
    warnings: Vec<String>,
}

impl MatchResult {
    fn new(py: Python<'_>, r: pair::PairResult) -> PyResult<Self> {
        let as_i64 = |m: &[u32]| m.iter().map(|&v| v as i64).collect::<Vec<_>>();
        let fmap = match &r.fmap {
            Some(f) => Array2::from_shape_vec((f.rows, f.cols), f.row_major.clone())
                .map_err(|e| pyo3::exceptions::PyRuntimeError::new_err(e.to_string()))?
                .into_pyarray(py)
                .into_any()
                .unbind(),
            None => py.None(),
        };
        let errors = match &r.errors {
            Some(e) => {
                let d = PyDict::new(py);
                d.set_item("mean_error_diameter", e.mean_error_diameter)?;
                d.set_item("mean_error_sqrt_area", e.mean_error_sqrt_area)?;
                d.set_item("initial_mean_error_diameter", e.initial_mean_error_diameter)?;
                d.set_item("flip_rate", e.flip_rate)?;
                d.into_any().unbind()
            }
            None => py.None(),
        };
        Ok(MatchResult {
            p2p_ab: as_i64(&r.map).into_pyarray(py).into_any().unbind(),
            initial_p2p_ab: as_i64(&r.initial_map).into_pyarray(py).into_any().unbind(),
            fmap,
            rounds: to_python(py, &r.rounds)?.unbind(),
            start_choice: to_python(py, &r.start_choice)?.unbind(),
            errors,
            orientation_agreement: r.orientation_agreement,
            stages: to_python(py, &r.stages)?.unbind(),
            seconds: r.seconds,
            repaired: r.repaired.iter().map(|x| x.to_string()).collect(),
            warnings: r.warnings,
        })
    }
}

#[pymethods]
impl MatchResult {
    /// The same as ``p2p_ab``: for each vertex of A, its vertex of B.
    #[getter]
    fn p2p(&self, py: Python<'_>) -> Py<PyAny> {
        self.p2p_ab.clone_ref(py)
    }

    /// Seconds of computation per stage (``stages[s]["compute_seconds"]``), and "total".
    #[getter]
    fn timings<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let out = PyDict::new(py);
        for (k, v) in self.stages.bind(py).cast::<PyDict>()?.iter() {
            out.set_item(k, v.get_item("compute_seconds")?)?;
        }
        out.set_item("total", self.seconds)?;
        Ok(out)
    }

    fn __repr__(&self, py: Python<'_>) -> String {
        let n = self.p2p_ab.bind(py).len().unwrap_or(0);
        format!(
            "<cycomatch.MatchResult: {n} vertices of A mapped to B in {:.2} s>",
            self.seconds
        )
    }
}
