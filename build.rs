//! The examples and tests of this package embed Python through tog-sim's `dart` feature.
//! A library's link arguments do not reach its dependents' binaries, so tog-sim publishes
//! the libpython dir pyo3 links (`links = "tog_sim_python"`) and this script gives our
//! binaries the rpath to it; it republishes it as `DEP_TOG_PYTHON_LIBDIR` for apps that
//! depend on `tog` (their build.rs: `println!("cargo:rustc-link-arg=-Wl,-rpath,{}",
//! std::env::var("DEP_TOG_PYTHON_LIBDIR")?)`), or set `LD_LIBRARY_PATH` instead.

fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rerun-if-env-changed=DEP_TOG_SIM_PYTHON_LIBDIR");
    if let Ok(dir) = std::env::var("DEP_TOG_SIM_PYTHON_LIBDIR") {
        println!("cargo:rustc-link-arg=-Wl,-rpath,{dir}");
        println!("cargo:libdir={dir}");
    }
}
