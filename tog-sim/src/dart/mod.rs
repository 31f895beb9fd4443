//! DART physics through dartpy 6.20 (PyPI), embedded with pyo3 (feature `dart`).
//!
//! The interpreter is the one pyo3 linked at build time (its lib dir is baked in as an
//! rpath by the build script). dartpy itself lives in a virtual environment, found as
//! [`tog_planning::python`] says (`TOG_PYTHON_VENV`, else `VIRTUAL_ENV`, `./.venv`, the
//! workspace `.venv`; the same search coal's backend uses). `scripts/setup-python.sh` creates the
//! workspace venv with the pinned `dartpy==6.20.0` and `coal==3.0.3`.
//!
//! Traffic is coarse: a whole scene goes to Python as JSON and comes back as JSON after
//! thousands of steps ([`helper.py`](https://docs.rs/tog-sim) is embedded in the crate), so
//! the ~8 µs cost of one Python round trip never multiplies by bodies × steps.
//!
//! If dartpy cannot be imported every entry point returns [`tog_core::Error::Backend`]
//! naming the venv it looked in and how to create it. Tests call [`dart_or_skip`]: it
//! skips (with a message) when DART is missing, and fails instead when
//! `TOG_REQUIRE_DART=1`, so CI cannot pass by skipping.

pub mod robot;

use std::ffi::CString;
use std::path::PathBuf;

use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::PyModule;
use tog_core::{Error, Result};

const HELPER_SOURCE: &str = include_str!("helper.py");

static HELPER: PyOnceLock<std::result::Result<Py<PyModule>, String>> = PyOnceLock::new();

/// What the DART runtime found.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct DartInfo {
    /// `dartpy.__version__`.
    pub dartpy_version: String,
    /// The venv whose site-packages was added, if any.
    pub venv: Option<PathBuf>,
    /// The embedded interpreter's `sys.version`.
    pub python: String,
}

pub use tog_planning::python::{PYTHON_VERSION, find_venv, venv_candidates};

fn unavailable(reason: String) -> Error {
    tog_planning::python::unavailable("dartpy", "dartpy==6.20.0 coal==3.0.3", &reason)
}

fn helper(py: Python<'_>) -> Result<&Py<PyModule>> {
    HELPER
        .get_or_init(py, || {
            let load = || -> PyResult<Py<PyModule>> {
                tog_planning::python::add_venv_site(py)?;
                py.import("dartpy")?;
                let code = CString::new(HELPER_SOURCE).expect("helper.py has no NUL byte");
                let module = PyModule::from_code(
                    py,
                    &code,
                    c"tog_sim_dart_helper.py",
                    c"tog_sim_dart_helper",
                )?;
                Ok(module.unbind())
            };
            load().map_err(|e| e.to_string())
        })
        .as_ref()
        .map_err(|e| unavailable(format!("dartpy is not importable ({e})")))
}

/// Imports dartpy (once per process) and reports what was found.
pub fn dart_info() -> Result<DartInfo> {
    Python::attach(|py| {
        helper(py)?;
        let read = || -> PyResult<(String, String)> {
            let version: String = py.import("dartpy")?.getattr("__version__")?.extract()?;
            let python: String = py.import("sys")?.getattr("version")?.extract()?;
            Ok((version, python))
        };
        let (dartpy_version, python) = read().map_err(|e| unavailable(e.to_string()))?;
        Ok(DartInfo {
            dartpy_version,
            venv: find_venv(),
            python,
        })
    })
}

/// Calls `helper.<func>(arg)` with a JSON string and returns its JSON string.
pub(crate) fn call_json(func: &str, arg: &str) -> Result<String> {
    Python::attach(|py| {
        let module = helper(py)?.bind(py);
        let out = module
            .call_method1(func, (arg,))
            .and_then(|r| r.extract::<String>())
            .map_err(|e| Error::Backend {
                name: "dartpy".into(),
                source: format!("{func} failed in Python: {e}").into(),
            })?;
        Ok(out)
    })
}

/// For tests that need DART: `true` when dartpy is importable; otherwise prints why the
/// test is skipped and returns `false` — unless `TOG_REQUIRE_DART=1`, where it panics, so
/// a CI run cannot pass by skipping.
pub fn dart_or_skip(test: &str) -> bool {
    match dart_info() {
        Ok(_) => true,
        Err(e) => {
            if std::env::var("TOG_REQUIRE_DART").is_ok_and(|v| v == "1") {
                panic!("{test}: TOG_REQUIRE_DART=1 but DART is unavailable: {e}");
            }
            eprintln!("skipped {test}: DART is unavailable: {e}");
            false
        }
    }
}
