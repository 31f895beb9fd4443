//! With the `dart` feature: make binaries of this package find the libpython pyo3 links
//! (an rpath to the interpreter's lib dir, so a system libpython of another patch
//! version is not picked up at run time). The venv search (and its baked default)
//! lives in tog-planning's `python` module.

fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rerun-if-env-changed=PYO3_PYTHON");
    if std::env::var_os("CARGO_FEATURE_DART").is_none() {
        return;
    }
    let cfg = pyo3_build_config::get();
    if let Some(dir) = cfg.lib_dir() {
        println!("cargo:rustc-link-arg=-Wl,-rpath,{dir}");
        // for dependents' build scripts: DEP_TOG_SIM_PYTHON_LIBDIR
        println!("cargo:libdir={dir}");
    }
}
