//! The coal 3.0.3 backend (feature `coal`): [`CoalChecker`] sends a whole batch of
//! queries to coal's Python bindings (PyPI `coal`, embedded with pyo3) in one call and
//! reads back signed distances, witness points and normals (coal's GJK/EPA with
//! `enable_signed_distance`). The venv is found as [`crate::python`] says.
//!
//! If coal cannot be imported, [`CoalChecker::new`] returns [`Error::Backend`] naming
//! where it looked and how to create the venv.

use std::ffi::CString;

use nalgebra::{Point3, Vector3};
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::PyModule;
use tog_core::{Error, Result};

use crate::collision::{CollisionChecker, Proximity, ShapeQuery, mesh_unsupported};
use crate::robot::Geometry;

const HELPER_SOURCE: &str = include_str!("coal_helper.py");

static HELPER: PyOnceLock<std::result::Result<Py<PyModule>, String>> = PyOnceLock::new();

fn unavailable(reason: String) -> Error {
    crate::python::unavailable("coal", "coal==3.0.3", &reason)
}

fn helper(py: Python<'_>) -> Result<&Py<PyModule>> {
    HELPER
        .get_or_init(py, || {
            let load = || -> PyResult<Py<PyModule>> {
                crate::python::add_venv_site(py)?;
                py.import("coal")?;
                let code = CString::new(HELPER_SOURCE).expect("coal_helper.py has no NUL byte");
                let module = PyModule::from_code(
                    py,
                    &code,
                    c"tog_planning_coal_helper.py",
                    c"tog_planning_coal_helper",
                )?;
                Ok(module.unbind())
            };
            load().map_err(|e| e.to_string())
        })
        .as_ref()
        .map_err(|e| unavailable(format!("coal is not importable ({e})")))
}

/// coal through Python (see the [module docs](self)).
#[derive(Clone, Debug)]
pub struct CoalChecker {
    version: String,
}

impl CoalChecker {
    /// Imports coal (once per process).
    pub fn new() -> Result<Self> {
        Python::attach(|py| {
            let module = helper(py)?.bind(py);
            let version: String = module
                .call_method0("version")
                .and_then(|v| v.extract())
                .map_err(|e| unavailable(e.to_string()))?;
            Ok(Self { version })
        })
    }

    /// `coal.__version__`.
    pub fn version(&self) -> &str {
        &self.version
    }
}

fn encode(g: &Geometry, pose: &nalgebra::Isometry3<f64>, out: &mut Vec<f64>) -> Result<()> {
    let (kind, a, b, c) = match g {
        Geometry::Box { half_extents } => (0.0, half_extents.x, half_extents.y, half_extents.z),
        Geometry::Cylinder { radius, length } => (1.0, *radius, *length, 0.0),
        Geometry::Capsule { radius, length } => (2.0, *radius, *length, 0.0),
        Geometry::Sphere { radius } => (3.0, *radius, 0.0, 0.0),
        Geometry::Mesh { filename, .. } => return Err(mesh_unsupported(filename)),
    };
    let t = pose.translation.vector;
    let q = pose.rotation.quaternion();
    out.extend_from_slice(&[kind, a, b, c, t.x, t.y, t.z, q.w, q.i, q.j, q.k]);
    Ok(())
}

impl CollisionChecker for CoalChecker {
    fn name(&self) -> &str {
        "coal"
    }

    fn proximities(&self, queries: &[ShapeQuery<'_>]) -> Result<Vec<Proximity>> {
        if queries.is_empty() {
            return Ok(Vec::new());
        }
        let mut flat = Vec::with_capacity(queries.len() * 22);
        for q in queries {
            encode(q.a, &q.pose_a, &mut flat)?;
            encode(q.b, &q.pose_b, &mut flat)?;
        }
        let out: Vec<f64> = Python::attach(|py| {
            let module = helper(py)?.bind(py);
            module
                .call_method1("proximities", (flat,))
                .and_then(|r| r.extract())
                .map_err(|e| Error::Backend {
                    name: "coal".into(),
                    source: format!("coal distance failed in Python: {e}").into(),
                })
        })?;
        if out.len() != queries.len() * 10 {
            return Err(Error::Backend {
                name: "coal".into(),
                source: format!("expected {} values, got {}", queries.len() * 10, out.len()).into(),
            });
        }
        Ok(out
            .chunks_exact(10)
            .map(|r| Proximity {
                distance: r[0],
                point_a: Point3::new(r[1], r[2], r[3]),
                point_b: Point3::new(r[4], r[5], r[6]),
                normal: Vector3::new(r[7], r[8], r[9]),
            })
            .collect())
    }
}
