//! `cycomatch.Mesh`: a triangle mesh and its per-shape stages through the store.

use crate::convert::{self, Order};
use crate::errors::OrPy;
use crate::interrupt;
use crate::views::{self, Layout};
use cycomatch::engine::ShapeInput;
use cycomatch::run::shape::ShapeStages;
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;
use std::sync::Arc;

/// A triangle mesh, and its eigenbasis, geodesic distances and SHOT descriptors computed
/// through the cycomatch store (content-addressed: a mesh with the same vertices and faces,
/// in any order, hits the same entries as `cycomatch match` and `cycomatch run`).
///
/// Build one with ``Mesh.load(path)`` (OFF, OBJ, PLY) or ``Mesh(vertices, faces)``.
///
/// Vertex order. Every stage computes in a *canonical* numbering of the vertices (sorted by
/// position), so that results do not depend on how a file orders them. Arrays are returned in
/// the mesh's own (*input*) order by default: ``order="input"``, a copy permuted from the
/// store's bytes (or a view when the input order is already canonical). ``order="canonical"``
/// returns read-only views over the store's memory-mapped blobs, with no copy; then
/// ``mesh.canonical_index[i]`` is the row of input vertex ``i``. ``mesh.canonical()`` is the
/// same mesh renumbered canonically, for which every array is a view.
///
/// The store is ``cache`` (default: ``.cycomatch-cache`` in the working directory; the
/// environment variable ``CYCOMATCH_CACHE`` overrides both), as for ``cycomatch match``.
/// Stages run with the GIL released; Ctrl-C raises ``KeyboardInterrupt`` once the stage running
/// is done and stored (a stage is never torn in half).
#[pyclass(frozen, name = "Mesh", module = "cycomatch")]
pub struct PyMesh {
    pub shape: ShapeInput,
    pub cache: Option<PathBuf>,
    pub overlay: Option<PathBuf>,
    pub path: Option<PathBuf>,
}

impl PyMesh {
    fn stages(&self, overrides: Option<&Bound<'_, PyDict>>) -> PyResult<ShapeStages> {
        let set = convert::overrides(overrides)?;
        ShapeStages::open(self.cache.as_deref(), self.overlay.as_deref(), &set).or_py()
    }

    /// Whether the input numbering is the canonical one.
    fn is_canonical(&self) -> bool {
        (0..self.shape.mesh.n_vertices() as u32).all(|v| self.shape.to_canonical(v) == v)
    }

    /// Canonical index of every input vertex.
    pub fn to_canonical(&self) -> Vec<usize> {
        (0..self.shape.mesh.n_vertices() as u32)
            .map(|v| self.shape.to_canonical(v) as usize)
            .collect()
    }

    /// Views unless input order was asked for and differs from the canonical one.
    fn wants_views(&self, order: Order) -> bool {
        order == Order::Canonical || self.is_canonical()
    }
}

#[pymethods]
impl PyMesh {
    /// Mesh(vertices, faces, *, name="shape", cache=None, cache_overlay=None)
    ///
    /// A mesh from arrays: ``vertices`` (n, 3) floats, ``faces`` (m, 3) 0-based vertex indices.
    /// Both are copied. Raises ``cycomatch.MeshError`` (a ``ValueError``) for an invalid mesh.
    #[new]
    #[pyo3(signature = (vertices, faces, *, name = "shape", cache = None, cache_overlay = None))]
    fn new(
        vertices: &Bound<'_, PyAny>,
        faces: &Bound<'_, PyAny>,
        name: &str,
        cache: Option<PathBuf>,
        cache_overlay: Option<PathBuf>,
    ) -> PyResult<Self> {
        let mesh = mesh_from_arrays(vertices, faces)?;
        Ok(PyMesh {
            shape: ShapeInput::new(name, mesh),
            cache,
            overlay: cache_overlay,
            path: None,
        })
    }

    /// Mesh.load(path, *, name=None, cache=None, cache_overlay=None)
    ///
    /// Reads an OFF, OBJ or PLY file, keeping its vertex order. ``name`` defaults to the file
    /// stem (as ``cycomatch match`` names shapes). Raises ``cycomatch.MissingFileError`` (a
    /// ``FileNotFoundError``), ``cycomatch.FormatError`` (a ``ValueError`` naming the file and
    /// line or byte) or ``cycomatch.MeshError``, with the command line's messages.
    #[staticmethod]
    #[pyo3(signature = (path, *, name = None, cache = None, cache_overlay = None))]
    fn load(
        py: Python<'_>,
        path: PathBuf,
        name: Option<String>,
        cache: Option<PathBuf>,
        cache_overlay: Option<PathBuf>,
    ) -> PyResult<Self> {
        let shape = interrupt::run_uncancellable(py, || {
            cycomatch::run::shape::load_shape(&path, name.as_deref())
        })?
        .or_py()?;
        Ok(PyMesh {
            shape,
            cache,
            overlay: cache_overlay,
            path: Some(path),
        })
    }

    /// The shape's name (the file stem for a loaded mesh): it names cache labels.
    #[getter]
    fn name(&self) -> &str {
        &self.shape.name
    }

    /// The file it was loaded from, or None.
    #[getter]
    fn path(&self) -> Option<PathBuf> {
        self.path.clone()
    }

    /// (n, 3) float64 vertex positions in input order (a copy).
    #[getter]
    fn vertices<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let v = self.shape.input.vertices();
        Array2::from_shape_fn((v.len(), 3), |(i, c)| v[i][c]).into_pyarray(py)
    }

    /// (m, 3) int64 triangles, 0-based input vertex indices (a copy).
    #[getter]
    fn faces<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<i64>> {
        let f = self.shape.input.faces();
        Array2::from_shape_fn((f.len(), 3), |(i, c)| f[i][c] as i64).into_pyarray(py)
    }

    #[getter]
    fn n_vertices(&self) -> usize {
        self.shape.mesh.n_vertices()
    }

    #[getter]
    fn n_faces(&self) -> usize {
        self.shape.mesh.n_faces()
    }

    /// Total surface area (of the canonical mesh, as the evaluation's sqrt-area normalisation
    /// uses it).
    #[getter]
    fn area(&self) -> f64 {
        self.shape.mesh.total_area()
    }

    /// The blake3 digest (hex) of the canonical mesh: what enters every cache key.
    #[getter]
    fn digest(&self) -> String {
        self.shape.digest.to_hex()
    }

    /// (n,) int64: ``canonical_index[i]`` is the canonical (store) index of input vertex ``i``.
    /// An array in canonical order ``X`` is ``X[canonical_index]`` in input order.
    #[getter]
    fn canonical_index<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<i64>> {
        self.to_canonical()
            .into_iter()
            .map(|c| c as i64)
            .collect::<Vec<_>>()
            .into_pyarray(py)
    }

    /// The same mesh with its vertices (and faces) renumbered canonically: its digest and cache
    /// entries are this mesh's, and its arrays are views in either order.
    fn canonical(&self) -> PyMesh {
        PyMesh {
            shape: ShapeInput::new(self.shape.name.clone(), (*self.shape.mesh).clone()),
            cache: self.cache.clone(),
            overlay: self.overlay.clone(),
            path: None,
        }
    }

    /// eigenbasis(k=None, *, overrides=None, order="input") -> Eigenbasis
    ///
    /// The first ``k`` eigenpairs of the cotangent Laplace-Beltrami operator (generalised with
    /// the lumped mass matrix: ``vectors.T @ diag(mass) @ vectors = I``), default
    /// ``[eigenbasis] k`` (500). ``overrides`` are ``[eigenbasis]`` keys as ``cycomatch match
    /// --set`` takes them, e.g. ``{"eigenbasis.shift": -0.01}``.
    ///
    /// With ``order="canonical"`` (or a canonical mesh) ``values``, ``vectors`` (n, k; Fortran
    /// order) and ``mass`` are read-only views of the stored blobs; with ``order="input"`` the
    /// vectors and mass are copies with rows in input order (values are always a view).
    #[pyo3(signature = (k = None, *, overrides = None, order = "input"))]
    fn eigenbasis(
        &self,
        py: Python<'_>,
        k: Option<usize>,
        overrides: Option<&Bound<'_, PyDict>>,
        order: &str,
    ) -> PyResult<PyEigenbasis> {
        let order = convert::order(order)?;
        let stages = self.stages(overrides)?;
        let shape = &self.shape;
        let e = interrupt::run_uncancellable(py, || stages.eigenbasis(shape, k))?.or_py()?;
        let e = Arc::new(e);
        let (n, kk) = (e.vertices(), e.spectrum().values.len());
        let label = format!("eigenbasis/{}", shape.name);
        let values = views::view(
            py,
            e.clone(),
            &label,
            e.spectrum().values,
            kk,
            Layout::RowMajor,
        )?;
        let (vectors, mass) = if self.wants_views(order) {
            (
                views::view(
                    py,
                    e.clone(),
                    &label,
                    e.vectors_mapped(),
                    (n, kk),
                    Layout::ColumnMajor,
                )?
                .into_any(),
                views::view(
                    py,
                    e.clone(),
                    &label,
                    e.spectrum().mass,
                    n,
                    Layout::RowMajor,
                )?
                .into_any(),
            )
        } else {
            let c = self.to_canonical();
            let data = e.vectors_mapped();
            let vectors = py.detach(|| Array2::from_shape_fn((n, kk), |(i, j)| data[j * n + c[i]]));
            let m = e.spectrum().mass;
            let mass: Vec<f64> = c.iter().map(|&ci| m[ci]).collect();
            (
                vectors.into_pyarray(py).into_any(),
                mass.into_pyarray(py).into_any(),
            )
        };
        Ok(PyEigenbasis {
            values: values.into_any().unbind(),
            vectors: vectors.unbind(),
            mass: mass.unbind(),
            order: match order {
                Order::Input => "input",
                Order::Canonical => "canonical",
            },
        })
    }

    /// geodesics(*, overrides=None, order="input") -> numpy.ndarray
    ///
    /// The (n, n) float32 matrix of all-pairs geodesic distances (fast marching, symmetrised;
    /// ``[geodesics]`` keys in ``overrides``), as Algorithm 1 and the evaluation use it.
    ///
    /// With ``order="canonical"`` (or a canonical mesh) it is a read-only view of the stored,
    /// memory-mapped blob: no copy, however large; its ``.base`` keeps the mapping alive. With
    /// ``order="input"`` on a mesh whose order differs it is a permuted copy.
    #[pyo3(signature = (*, overrides = None, order = "input"))]
    fn geodesics<'py>(
        &self,
        py: Python<'py>,
        overrides: Option<&Bound<'py, PyDict>>,
        order: &str,
    ) -> PyResult<Bound<'py, PyAny>> {
        let order = convert::order(order)?;
        let stages = self.stages(overrides)?;
        let shape = &self.shape;
        let g = interrupt::run_uncancellable(py, || stages.geodesics(shape))?.or_py()?;
        let n = g.vertices();
        if self.wants_views(order) {
            let g = Arc::new(g);
            let label = format!("geodesics/{}", shape.name);
            return Ok(views::view(
                py,
                g.clone(),
                &label,
                g.distances(),
                (n, n),
                Layout::RowMajor,
            )?
            .into_any());
        }
        let c = self.to_canonical();
        let d = g.distances();
        let copy = py.detach(|| Array2::from_shape_fn((n, n), |(i, j)| d[c[i] * n + c[j]]));
        Ok(copy.into_pyarray(py).into_any())
    }

    /// geodesic_diameter(*, overrides=None) -> float
    ///
    /// The largest finite geodesic distance, as stored with the matrix: the evaluation's
    /// normalisation (``mean_error_diameter``).
    #[pyo3(signature = (*, overrides = None))]
    fn geodesic_diameter(
        &self,
        py: Python<'_>,
        overrides: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<f64> {
        let stages = self.stages(overrides)?;
        let shape = &self.shape;
        let g = interrupt::run_uncancellable(py, || stages.geodesics(shape))?.or_py()?;
        Ok(g.diameter)
    }

    /// shot(*, overrides=None, order="input") -> numpy.ndarray
    ///
    /// (n, 352) float32 SHOT descriptors (``[shot]`` keys in ``overrides``). A read-only view
    /// of the stored blob with ``order="canonical"`` (or a canonical mesh), else a copy with
    /// rows in input order.
    #[pyo3(signature = (*, overrides = None, order = "input"))]
    fn shot<'py>(
        &self,
        py: Python<'py>,
        overrides: Option<&Bound<'py, PyDict>>,
        order: &str,
    ) -> PyResult<Bound<'py, PyAny>> {
        let order = convert::order(order)?;
        let stages = self.stages(overrides)?;
        let shape = &self.shape;
        let s = interrupt::run_uncancellable(py, || stages.shot(shape))?.or_py()?;
        let s = Arc::new(s);
        let (data, [n, dim]) = s.descriptors();
        if self.wants_views(order) {
            let label = format!("shot/{}", shape.name);
            return Ok(
                views::view(py, s.clone(), &label, data, (n, dim), Layout::RowMajor)?.into_any(),
            );
        }
        let c = self.to_canonical();
        let copy = py.detach(|| Array2::from_shape_fn((n, dim), |(i, j)| data[c[i] * dim + j]));
        Ok(copy.into_pyarray(py).into_any())
    }

    fn __repr__(&self) -> String {
        format!(
            "<cycomatch.Mesh {:?}: {} vertices, {} faces>",
            self.shape.name,
            self.shape.mesh.n_vertices(),
            self.shape.mesh.n_faces()
        )
    }
}

/// An eigenbasis: ``values`` (k,), ``vectors`` (n, k), ``mass`` (n,), float64. See
/// ``Mesh.eigenbasis`` for which are views and which copies.
#[pyclass(frozen, name = "Eigenbasis", module = "cycomatch")]
pub struct PyEigenbasis {
    /// (k,) eigenvalues, ascending (a read-only view of the store).
    #[pyo3(get)]
    values: Py<PyAny>,
    /// (n, k) eigenvectors, mass-orthonormal, one column per eigenvalue.
    #[pyo3(get)]
    vectors: Py<PyAny>,
    /// (n,) lumped (Voronoi-mixed) vertex areas: the mass matrix's diagonal.
    #[pyo3(get)]
    mass: Py<PyAny>,
    /// Row order of ``vectors`` and ``mass``: "input" or "canonical".
    #[pyo3(get)]
    order: &'static str,
}

#[pymethods]
impl PyEigenbasis {
    fn __repr__(&self, py: Python<'_>) -> PyResult<String> {
        let shape = self.vectors.bind(py).getattr("shape")?;
        Ok(format!(
            "<cycomatch.Eigenbasis vectors {shape} ({} order)>",
            self.order
        ))
    }

    /// ``values, vectors, mass = mesh.eigenbasis(k)`` unpacks.
    fn __iter__<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let t = pyo3::types::PyTuple::new(
            py,
            [
                self.values.clone_ref(py),
                self.vectors.clone_ref(py),
                self.mass.clone_ref(py),
            ],
        )?;
        t.try_iter().map(|i| i.into_any())
    }
}

/// A mesh from numpy-like arrays (copied), checked as files are.
pub fn mesh_from_arrays(
    vertices: &Bound<'_, PyAny>,
    faces: &Bound<'_, PyAny>,
) -> PyResult<cycomatch::stages::Mesh> {
    let v = views::contiguous(vertices, "float64")?;
    let v: PyReadonlyArray2<f64> = v.extract().map_err(|_| {
        pyo3::exceptions::PyValueError::new_err("vertices: expected an (n, 3) array of floats")
    })?;
    let f = views::contiguous(faces, "int64")?;
    let f: PyReadonlyArray2<i64> = f.extract().map_err(|_| {
        pyo3::exceptions::PyValueError::new_err(
            "faces: expected an (m, 3) array of 0-based vertex indices",
        )
    })?;
    let (v, f) = (v.as_array(), f.as_array());
    if v.ncols() != 3 {
        return Err(pyo3::exceptions::PyValueError::new_err(format!(
            "vertices: expected shape (n, 3), got {:?}",
            v.shape()
        )));
    }
    if f.ncols() != 3 {
        return Err(pyo3::exceptions::PyValueError::new_err(format!(
            "faces: expected shape (m, 3) (triangles), got {:?}",
            f.shape()
        )));
    }
    let verts: Vec<[f64; 3]> = v.rows().into_iter().map(|r| [r[0], r[1], r[2]]).collect();
    let mut tris = Vec::with_capacity(f.nrows());
    for (i, r) in f.rows().into_iter().enumerate() {
        let mut t = [0u32; 3];
        for c in 0..3 {
            t[c] = u32::try_from(r[c]).map_err(|_| {
                pyo3::exceptions::PyValueError::new_err(format!(
                    "faces[{i}]: vertex index {} is not a valid 0-based index",
                    r[c]
                ))
            })?;
        }
        tris.push(t);
    }
    cycomatch::stages::Mesh::new(verts, tris).or_py()
}
