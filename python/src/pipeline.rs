//! `cycomatch.Pipeline`: a pipeline file run through the library's run service (`crate::run`).

use crate::convert;
use crate::errors::OrPy;
use crate::interrupt;
use crate::matching::to_python;
use crate::views::{self, Layout};
use cycomatch::engine::CancelToken;
use cycomatch::pipeline::Pipeline;
use cycomatch::run::{Executed, RunOptions};
use numpy::IntoPyArray;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyTuple};
use std::path::PathBuf;
use std::sync::Arc;

/// A pipeline file (TOML, as ``cycomatch run`` reads it) with ``--set``-style overrides.
///
/// ``Pipeline.load(path, overrides={"refine.alpha": 0.4})``, then ``run()``, ``status()``,
/// ``eval()``, ``maps()``, ``fmaps()``, ``report(path)``. Every call goes through the
/// pipeline's store (``[cache] dir``, default ``.cycomatch-cache`` beside the file;
/// ``CYCOMATCH_CACHE`` overrides it), the same entries as the command line's: a run from Python
/// makes ``cycomatch run`` a sequence of cache hits, and the other way round. Calls other than
/// ``run`` compute what the store lacks first, as ``cycomatch eval``/``export``/``report`` do.
#[pyclass(frozen, name = "Pipeline", module = "cycomatch")]
pub struct PyPipeline {
    path: Option<PathBuf>,
    set: Vec<String>,
    overlay: Option<PathBuf>,
    pipeline: Pipeline,
}

impl PyPipeline {
    fn options(&self, show_progress: bool, cancel: &CancelToken) -> RunOptions {
        RunOptions {
            show_progress,
            overlay: cycomatch_cache::resolve_overlay_dir(self.overlay.as_deref()),
            cancel: Some(cancel.clone()),
        }
    }

    /// The pipeline executed through the cache (hits where it is stored), interruptible.
    fn execute(&self, py: Python<'_>, show_progress: bool) -> PyResult<Executed> {
        let cancel = CancelToken::new();
        let options = self.options(show_progress, &cancel);
        let (path, set) = (self.path.as_deref(), &self.set);
        interrupt::run(py, &cancel.flag(), || {
            cycomatch::run::execute(path, set, &options)
        })?
        .or_py()
    }

    /// The pipeline run through the cache, with `method`'s point maps (and with `fmaps` its
    /// functional maps) verified before the caller reads them.
    fn executed_with_verified(
        &self,
        py: Python<'_>,
        method: &str,
        fmaps: bool,
    ) -> PyResult<Executed> {
        let mut x = self.execute(py, false)?;
        let chosen = Self::method(&x, method)?.name.clone();
        interrupt::run_uncancellable(py, || {
            x.with_inputs(|x| {
                let m = x.methods.iter().find(|m| m.name == chosen).expect("found");
                Ok(x.verify_maps([m], fmaps)?)
            })
        })?
        .or_py()?;
        Ok(x)
    }

    /// The maps of `method` (verified before they are read).
    fn method<'a>(
        x: &'a Executed,
        method: &str,
    ) -> PyResult<&'a cycomatch::evaluation::MethodMaps> {
        x.methods.iter().find(|m| m.name == method).ok_or_else(|| {
            let names: Vec<&str> = x.methods.iter().map(|m| m.name.as_str()).collect();
            crate::errors::to_py(anyhow::anyhow!(
                "method {method:?}: this pipeline's methods are {names:?}"
            ))
        })
    }
}

#[pymethods]
impl PyPipeline {
    /// Pipeline.load(path=None, *, overrides=None, cache_overlay=None)
    ///
    /// Reads and checks a pipeline file (the built-in demo when ``path`` is None) with
    /// ``overrides`` as ``cycomatch run --set`` takes them. Raises ``cycomatch.ConfigError``
    /// naming the file, the line and the key (and the allowed values), or
    /// ``cycomatch.MissingFileError``.
    #[staticmethod]
    #[pyo3(signature = (path = None, *, overrides = None, cache_overlay = None))]
    fn load(
        path: Option<PathBuf>,
        overrides: Option<&Bound<'_, PyDict>>,
        cache_overlay: Option<PathBuf>,
    ) -> PyResult<Self> {
        let set = convert::overrides(overrides)?;
        let pipeline = Pipeline::load(path.as_deref(), &set).or_py()?;
        Ok(PyPipeline {
            path,
            set,
            overlay: cache_overlay,
            pipeline,
        })
    }

    /// The pipeline's name (run records and the export folder ``<name>-out``).
    #[getter]
    fn name(&self) -> &str {
        &self.pipeline.name
    }

    /// The store folder.
    #[getter]
    fn store(&self) -> PathBuf {
        self.pipeline.store_dir()
    }

    /// The export folder (maps, summary.json).
    #[getter]
    fn export_dir(&self) -> PathBuf {
        self.pipeline.export_dir()
    }

    /// The collection's shape names, in order (reads the meshes).
    #[getter]
    fn shapes(&self, py: Python<'_>) -> PyResult<Vec<String>> {
        let p = &self.pipeline;
        let c = interrupt::run_uncancellable(py, || cycomatch::collection::load_collection(p))?
            .or_py()?;
        Ok(c.shapes.iter().map(|s| s.name.clone()).collect())
    }

    /// run(progress=True) -> dict
    ///
    /// Runs the pipeline as ``cycomatch run`` does: every stage through the cache, the
    /// evaluation, the maps exported to ``export_dir``, the run recorded; returns the summary
    /// ``cycomatch run --json`` prints (``stages``: per stage ``computed``/``cached``/
    /// ``compute_seconds``; ``evaluation``; ``seconds``; ...). ``progress`` draws progress bars
    /// on stderr. The GIL is released; Ctrl-C raises ``KeyboardInterrupt`` once the stages
    /// running finish (they are stored, nothing new starts): the store stays valid and the next
    /// run resumes.
    #[pyo3(signature = (progress = true))]
    fn run<'py>(&self, py: Python<'py>, progress: bool) -> PyResult<Bound<'py, PyAny>> {
        let cancel = CancelToken::new();
        let options = self.options(progress, &cancel);
        let (path, set) = (self.path.as_deref(), &self.set);
        let (_, summary) = interrupt::run(py, &cancel.flag(), || {
            cycomatch::run::complete::run_pipeline(path, set, &options)
        })?
        .or_py()?;
        to_python(py, &summary)
    }

    /// status() -> list[dict]
    ///
    /// The dry run of ``cycomatch status --json``: one dict per stage instance (``stage``,
    /// ``target``, ``label``, ``state``: "fresh" | "stale" | "waiting", ``reasons``). Computes
    /// nothing.
    fn status<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let p = &self.pipeline;
        let overlay = cycomatch_cache::resolve_overlay_dir(self.overlay.as_deref());
        let st = interrupt::run_uncancellable(py, || -> anyhow::Result<_> {
            let collection = cycomatch::collection::load_collection(p)?;
            let edges = cycomatch::run::edges_known_so_far(p, &collection, overlay.as_deref())?;
            let store =
                cycomatch::run::store::open_for_inspection(&p.store_dir(), overlay.as_deref())?;
            Ok(cycomatch::status::status(p, &collection, &edges, &store)?)
        })?
        .or_py()?;
        to_python(py, &st)
    }

    /// eval(*, as_frame=None)
    ///
    /// The evaluation of every method (``initial``, ``pairwise``, ``refined``, ...), from the
    /// cache, as ``cycomatch eval --json``: with ``as_frame`` False (or pandas absent) the dict
    /// ``{"cqc_thresholds": [...], "methods": {method: {mean_error_diameter, ..., edges: [...],
    /// cycle_errors, cqc}}}``; with pandas (``as_frame`` None or True) a DataFrame with one row
    /// per (method, source, target) edge and its errors, the whole dict in ``df.attrs["evaluation"]``.
    #[pyo3(signature = (*, as_frame = None))]
    fn eval<'py>(&self, py: Python<'py>, as_frame: Option<bool>) -> PyResult<Bound<'py, PyAny>> {
        let mut x = self.execute(py, false)?;
        let evaluation =
            interrupt::run_uncancellable(py, || x.with_inputs(|x| Ok(x.evaluate()?)))?.or_py()?;
        let dict = to_python(py, &evaluation)?;
        let pandas = match as_frame {
            Some(false) => return Ok(dict),
            Some(true) => Some(py.import("pandas")?),
            None => py.import("pandas").ok(),
        };
        let Some(pd) = pandas else { return Ok(dict) };
        let rows = PyList::empty(py);
        for (method, m) in dict.get_item("methods")?.cast::<PyDict>()?.iter() {
            let Ok(edges) = m.get_item("edges") else {
                continue;
            };
            for e in edges.try_iter()? {
                let row = PyDict::new(py);
                row.set_item("method", &method)?;
                for (k, v) in e?.cast::<PyDict>()?.iter() {
                    row.set_item(k, v)?;
                }
                rows.append(row)?;
            }
        }
        let df = pd.getattr("DataFrame")?.call1((rows,))?;
        df.getattr("attrs")?.set_item("evaluation", dict)?;
        Ok(df)
    }

    /// maps(method="pairwise") -> dict[(str, str), numpy.ndarray]
    ///
    /// The point maps of ``method``, keyed by ``(source, target)``: ``maps[(a, b)][i]`` is the
    /// vertex of b matched to vertex i of a (SOURCE-to-TARGET, the exported
    /// ``a-to-b.map.txt``; pyFM's ``p2p_21`` with mesh1 = b, mesh2 = a). int64 copies in the
    /// meshes' own vertex order.
    #[pyo3(signature = (method = "pairwise"))]
    fn maps<'py>(&self, py: Python<'py>, method: &str) -> PyResult<Bound<'py, PyDict>> {
        let x = self.executed_with_verified(py, method, false)?;
        let m = Self::method(&x, method)?;
        let out = PyDict::new(py);
        for (e, &(i, j)) in x.edges.iter().enumerate() {
            let (s, t) = (&x.collection.shapes[i], &x.collection.shapes[j]);
            let map: Vec<i64> = s
                .map_to_input(t, m.maps[e].map())
                .into_iter()
                .map(i64::from)
                .collect();
            out.set_item(
                PyTuple::new(py, [s.name.as_str(), t.name.as_str()])?,
                map.into_pyarray(py),
            )?;
        }
        Ok(out)
    }

    /// fmaps(method="pairwise") -> dict[(str, str), numpy.ndarray]
    ///
    /// The functional maps of ``method`` (those it has; SHOT initial maps have none), keyed by
    /// ``(source, target)``: (k_source, k_target) float64, ``Phi_source @ C ~
    /// Phi_target[map]`` — pyFM's ``FM_12`` with mesh1 = target, mesh2 = source. Read-only
    /// views of the stored, memory-mapped blobs (a functional map does not depend on the
    /// vertex order).
    #[pyo3(signature = (method = "pairwise"))]
    fn fmaps<'py>(&self, py: Python<'py>, method: &str) -> PyResult<Bound<'py, PyDict>> {
        let x = self.executed_with_verified(py, method, true)?;
        let m = Self::method(&x, method)?;
        let out = PyDict::new(py);
        for (e, &(i, j)) in x.edges.iter().enumerate() {
            let (s, t) = (&x.collection.shapes[i], &x.collection.shapes[j]);
            let artifact = m.maps[e].clone();
            let Some((data, [r, c])) = artifact.fmap_mapped() else {
                continue;
            };
            let label = format!("{method} {}->{}", s.name, t.name);
            let keep: Arc<dyn std::any::Any + Send + Sync> = artifact.clone();
            let v = views::view(py, keep, &label, data, (r, c), Layout::RowMajor)?;
            out.set_item(PyTuple::new(py, [s.name.as_str(), t.name.as_str()])?, v)?;
        }
        Ok(out)
    }

    /// report(path=None) -> pathlib.Path
    ///
    /// Writes the self-contained HTML report of ``cycomatch report`` (tables, CQC plot,
    /// colour-transfer pictures, stage times) to ``path`` (default: ``export_dir/report.html``)
    /// and returns its path.
    #[pyo3(signature = (path = None))]
    fn report<'py>(&self, py: Python<'py>, path: Option<PathBuf>) -> PyResult<Bound<'py, PyAny>> {
        let out = path.unwrap_or_else(|| self.pipeline.export_dir().join("report.html"));
        let args = cycomatch::cli::report::Args {
            pipeline: self.path.clone(),
            set: self.set.clone(),
            out: Some(out.clone()),
            pictures: 3,
            azimuth: 0.0,
            elevation: 0.0,
            quiet: true,
            overlay: cycomatch::cli::OverlayArg {
                cache_overlay: self.overlay.clone(),
            },
        };
        interrupt::run_uncancellable(py, || cycomatch::cli::report::run(args))?.or_py()?;
        py.import("pathlib")?.getattr("Path")?.call1((out,))
    }

    fn __repr__(&self) -> String {
        format!(
            "<cycomatch.Pipeline {:?} ({})>",
            self.pipeline.name,
            self.path
                .as_ref()
                .map_or("built-in demo".to_string(), |p| p.display().to_string())
        )
    }
}
