//! DART physics through dartpy 6.20 (PyPI), embedded with pyo3 (feature `dart`).
//!
//! The interpreter is the one pyo3 linked at build time (its lib dir is baked in as an
//! rpath by the build script). dartpy itself lives in a virtual environment:
//! `TOG_PYTHON_VENV` if set, else the first of `VIRTUAL_ENV`, `./.venv` and the
//! workspace's `.venv` (baked at build time) that exists; its `site-packages` is added with `site.addsitedir`, which also
//! runs the `.pth` files coal's cmeel layout needs. `scripts/setup-python.sh` creates the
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

use std::ffi::CString;
use std::path::{Path, PathBuf};

use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::PyModule;
use tog_core::{Error, Result};

const HELPER_SOURCE: &str = include_str!("helper.py");

/// Python version pyo3 linked against (`"3.11"`).
pub const PYTHON_VERSION: &str = env!("TOG_PYTHON_VERSION");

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

/// The venv candidates, in the order they are tried. `TOG_PYTHON_VENV`, when set, is
/// the only one.
pub fn venv_candidates() -> Vec<PathBuf> {
    if let Some(p) = std::env::var_os("TOG_PYTHON_VENV").filter(|p| !p.is_empty()) {
        return vec![PathBuf::from(p)];
    }
    let mut v = Vec::new();
    if let Some(p) = std::env::var_os("VIRTUAL_ENV").filter(|p| !p.is_empty()) {
        v.push(PathBuf::from(p));
    }
    v.push(PathBuf::from(".venv"));
    v.push(PathBuf::from(env!("TOG_DEFAULT_VENV")));
    v
}

fn site_packages(venv: &Path) -> PathBuf {
    venv.join("lib")
        .join(format!("python{PYTHON_VERSION}"))
        .join("site-packages")
}

/// The first candidate venv that has a site-packages for our Python version.
pub fn find_venv() -> Option<PathBuf> {
    venv_candidates()
        .into_iter()
        .find(|v| site_packages(v).is_dir())
}

fn unavailable(reason: String) -> Error {
    Error::Backend {
        name: "dartpy".into(),
        source: format!(
            "{reason}; looked for a venv in {} (TOG_PYTHON_VENV, VIRTUAL_ENV, ./.venv, the workspace .venv). \
             Create it with `scripts/setup-python.sh` (python3 -m venv .venv && .venv/bin/pip install \
             dartpy==6.20.0 coal==3.0.3, with the Python {PYTHON_VERSION} tog-sim was built against), \
             or set TOG_PYTHON_VENV to a venv that has dartpy 6.20",
            venv_candidates()
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        )
        .into(),
    }
}

fn helper(py: Python<'_>) -> Result<&Py<PyModule>> {
    HELPER
        .get_or_init(py, || {
            let load = || -> PyResult<Py<PyModule>> {
                if let Some(venv) = find_venv() {
                    let site = py.import("site")?;
                    site.call_method1("addsitedir", (site_packages(&venv).display().to_string(),))?;
                }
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
