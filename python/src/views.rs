//! numpy arrays: read-only views over the store's memory-mapped blobs, and copies.
//!
//! A view's base object is a [`Mapping`] that owns the artifact (and with it the read-only
//! memory map), so the bytes stay mapped as long as any array over them lives, whatever happens
//! to the `Mesh` or result object it came from, and even if `cache gc` unlinks the file. Views
//! are not writeable, and cannot be made so (`setflags(write=True)` raises: the base exposes no
//! writeable buffer), which matters since the pages are mapped read-only.

use numpy::ndarray::{ArrayView, Dimension, IntoDimension, ShapeBuilder};
use numpy::{Element, PyArray};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::any::Any;
use std::sync::Arc;

/// The owner of mapped bytes that numpy arrays view (their `.base`).
#[pyclass(frozen, module = "cycomatch._cycomatch")]
pub struct Mapping {
    _artifact: Arc<dyn Any + Send + Sync>,
    what: String,
}

#[pymethods]
impl Mapping {
    fn __repr__(&self) -> String {
        format!("<cycomatch mapped blob: {}>", self.what)
    }
}

/// Memory layout of a view.
pub enum Layout {
    /// C order (row-major).
    RowMajor,
    /// Fortran order (column-major).
    ColumnMajor,
}

/// A read-only numpy view of `data` (which `artifact` owns) with `shape`.
pub fn view<'py, T, D>(
    py: Python<'py>,
    artifact: Arc<dyn Any + Send + Sync>,
    what: &str,
    data: &[T],
    shape: D,
    layout: Layout,
) -> PyResult<Bound<'py, PyArray<T, D::Dim>>>
where
    T: Element,
    D: IntoDimension,
{
    let dim = shape.into_dimension();
    let view = match layout {
        Layout::RowMajor => ArrayView::from_shape(dim, data),
        Layout::ColumnMajor => ArrayView::from_shape(dim.f(), data),
    }
    .map_err(|e| pyo3::exceptions::PyRuntimeError::new_err(format!("{what}: {e}")))?;
    let owner = Bound::new(
        py,
        Mapping {
            _artifact: artifact,
            what: what.to_string(),
        },
    )?;
    // SAFETY: the data lies in a memory map owned (through the Arc) by `owner`, which becomes
    // the array's base: it is neither moved nor unmapped while the array lives.
    let array = unsafe { PyArray::borrow_from_array(&view, owner.into_any()) };
    read_only(&array)?;
    Ok(array)
}

/// Clears an array's WRITEABLE flag.
pub fn read_only<T: Element, D: Dimension>(array: &Bound<'_, PyArray<T, D>>) -> PyResult<()> {
    let kwargs = PyDict::new(array.py());
    kwargs.set_item("write", false)?;
    array.call_method("setflags", (), Some(&kwargs))?;
    Ok(())
}

/// `obj` as a C-contiguous numpy array of dtype `dtype` (converting if needed, as
/// `numpy.ascontiguousarray` does).
pub fn contiguous<'py>(obj: &Bound<'py, PyAny>, dtype: &str) -> PyResult<Bound<'py, PyAny>> {
    let np = obj.py().import("numpy")?;
    let kwargs = PyDict::new(obj.py());
    kwargs.set_item("dtype", dtype)?;
    np.call_method("ascontiguousarray", (obj,), Some(&kwargs))
}
