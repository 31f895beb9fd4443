//! With the `coal` feature: give this package's binaries (tests, examples) an rpath to
//! the libpython pyo3 links, and bake the Python version and the workspace venv the
//! runtime looks in for coal (see `src/python.rs`).

use std::path::PathBuf;

fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rerun-if-env-changed=PYO3_PYTHON");
    if std::env::var_os("CARGO_FEATURE_COAL").is_none() {
        return;
    }
    let cfg = pyo3_build_config::get();
    if let Some(dir) = cfg.lib_dir() {
        println!("cargo:rustc-link-arg=-Wl,-rpath,{dir}");
    }
    println!(
        "cargo:rustc-env=TOG_PYTHON_VERSION={}.{}",
        cfg.version().major,
        cfg.version().minor
    );
    let manifest =
        PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").expect("cargo sets CARGO_MANIFEST_DIR"));
    let workspace = manifest.parent().unwrap_or(&manifest);
    println!(
        "cargo:rustc-env=TOG_DEFAULT_VENV={}",
        workspace.join(".venv").display()
    );
}
