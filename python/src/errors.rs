//! Errors as Python exceptions: what the library says, with its causes, in the words the CLI
//! prints after `error:` (anyhow's `{:#}`), so a message searched for in the docs is found.

use pyo3::PyErr;

pyo3::create_exception!(
    evovis,
    EvovisError,
    pyo3::exceptions::PyException,
    "What evovis could not do (a file, a detector, a spec, the database), in the CLI's words."
);

/// Any library error as an [`EvovisError`].
pub fn error(e: impl Into<anyhow::Error>) -> PyErr {
    EvovisError::new_err(format!("{:#}", e.into()))
}
