//! The extension module `cycomatch._cycomatch` of the Python package `cycomatch` (built by
//! maturin: `pip install ./python`). The bindings only convert: every computation is the Rust
//! library's (`cycomatch`), run with the GIL released and interruptible by Ctrl-C
//! (`interrupt.rs`); arrays are read-only views over the store's memory-mapped blobs where the
//! order allows, copies elsewhere (`views.rs`); errors carry the command line's messages
//! (`errors.rs`).

mod convert;
mod errors;
mod evaluate;
mod interrupt;
mod matching;
mod mesh;
mod pipeline;
mod views;

use pyo3::prelude::*;

#[pymodule]
fn _cycomatch(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<mesh::PyMesh>()?;
    m.add_class::<mesh::PyEigenbasis>()?;
    m.add_class::<views::Mapping>()?;
    m.add_class::<matching::MatchResult>()?;
    m.add_class::<pipeline::PyPipeline>()?;
    m.add_function(wrap_pyfunction!(matching::match_pair, m)?)?;
    m.add_function(wrap_pyfunction!(evaluate::geodesic_error, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
