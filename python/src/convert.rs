//! Python values to the library's arguments.

use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyString};

/// `{"refine.alpha": 0.4, "pairwise.init": "shot"}` as `--set` arguments
/// (`refine.alpha=0.4`, `pairwise.init="shot"`): strings are quoted, so `"true"` stays a string;
/// lists and nested values are written as JSON, which TOML reads alike for numbers, strings,
/// booleans and arrays of them.
pub fn overrides(d: Option<&Bound<'_, PyDict>>) -> PyResult<Vec<String>> {
    let Some(d) = d else { return Ok(Vec::new()) };
    let json = d.py().import("json")?;
    let mut out = Vec::with_capacity(d.len());
    for (k, v) in d.iter() {
        let key: String = k.extract().map_err(|_| {
            pyo3::exceptions::PyTypeError::new_err(format!(
                "overrides: keys are dotted names such as \"refine.alpha\", not {}",
                k.repr().map(|r| r.to_string()).unwrap_or_default()
            ))
        })?;
        let value = if v.is_instance_of::<PyBool>() {
            if v.is_truthy()? { "true" } else { "false" }.to_string()
        } else if v.is_instance_of::<PyInt>() || v.is_instance_of::<PyFloat>() {
            v.repr()?.to_string()
        } else if v.is_instance_of::<PyString>() {
            json.call_method1("dumps", (&v,))?.extract()?
        } else {
            json.call_method1("dumps", (&v,))
                .map_err(|e| {
                    pyo3::exceptions::PyTypeError::new_err(format!(
                        "overrides[{key:?}]: a number, string, boolean or list of them ({e})"
                    ))
                })?
                .extract()?
        };
        out.push(format!("{key}={value}"));
    }
    Ok(out)
}

/// Which vertex numbering an array uses.
#[derive(Clone, Copy, PartialEq)]
pub enum Order {
    /// The mesh as given (the file's order).
    Input,
    /// The canonical numbering every stage computes in (vertices sorted by position).
    Canonical,
}

pub fn order(s: &str) -> PyResult<Order> {
    match s {
        "input" => Ok(Order::Input),
        "canonical" => Ok(Order::Canonical),
        other => Err(pyo3::exceptions::PyValueError::new_err(format!(
            "order={other:?}: \"input\" (the mesh's own vertex order) or \"canonical\" \
             (the store's order, as read-only views)"
        ))),
    }
}
