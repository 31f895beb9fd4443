//! Where the embedded Python finds its packages (feature `coal`; tog-sim's `dart` uses
//! the same search).
//!
//! The interpreter is the one pyo3 linked at build time (its lib dir is baked in as an
//! rpath by the build script). The packages (coal, dartpy) live in a virtual
//! environment: `TOG_PYTHON_VENV` if set, else the first of `VIRTUAL_ENV`, `./.venv` and
//! the workspace's `.venv` (baked at build time) that exists. Its `site-packages` is
//! added with `site.addsitedir`, which also runs the `.pth` files coal's cmeel layout
//! needs. `scripts/setup-python.sh` creates the workspace venv.

use std::path::{Path, PathBuf};

use pyo3::prelude::*;

/// Python version pyo3 linked against (`"3.11"`).
pub const PYTHON_VERSION: &str = env!("TOG_PYTHON_VERSION");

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

/// `venv/lib/pythonX.Y/site-packages`.
pub fn site_packages(venv: &Path) -> PathBuf {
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

/// The candidates, comma-separated, for error messages.
pub fn candidates_text() -> String {
    venv_candidates()
        .iter()
        .map(|p| p.display().to_string())
        .collect::<Vec<_>>()
        .join(", ")
}

/// The error for a package that cannot be imported: where the venv was looked for and
/// how to make it (`install`: the pip arguments, e.g. `"coal==3.0.3"`).
pub fn unavailable(package: &str, install: &str, reason: &str) -> tog_core::Error {
    tog_core::Error::Backend {
        name: package.into(),
        source: format!(
            "{reason}; looked for a venv in {} (TOG_PYTHON_VENV, VIRTUAL_ENV, ./.venv, the workspace .venv). \
             Create it with `scripts/setup-python.sh` (python3 -m venv .venv && .venv/bin/pip install \
             {install}, with the Python {PYTHON_VERSION} TOG was built against), or set TOG_PYTHON_VENV \
             to a venv that has {package}",
            candidates_text()
        )
        .into(),
    }
}

/// Adds the found venv's site-packages to the interpreter (idempotent: `site` skips a
/// directory already on the path).
pub fn add_venv_site(py: Python<'_>) -> PyResult<Option<PathBuf>> {
    match find_venv() {
        Some(venv) => {
            let dir = site_packages(&venv).display().to_string();
            let sys_path: Vec<String> = py.import("sys")?.getattr("path")?.extract()?;
            if !sys_path.contains(&dir) {
                py.import("site")?.call_method1("addsitedir", (dir,))?;
            }
            Ok(Some(venv))
        }
        None => Ok(None),
    }
}
