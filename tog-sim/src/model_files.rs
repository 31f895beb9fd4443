//! The files of `models/%03d/` in the GraspNet-1Billion layout:
//!
//! - `nontextured.ply`: a dense point cloud of the surface (binary little-endian float32
//!   positions and normals, ~2 mm apart). graspnetAPI reads it with open3d and
//!   voxel-samples it at 8 mm for collision checks, so it must be dense, not just the
//!   mesh's vertices;
//! - `textured.obj`: the triangle mesh (dex-net loads it);
//! - `textured.sdf`: dex-net's signed-distance grid (text: `nx ny nz`, the grid origin,
//!   the resolution, then `nx·ny·nz` values with x fastest, metres, negative inside). It
//!   stores `sdf + sdf²`: same zero set and sign, within 1 % in magnitude, but never
//!   exactly linear across a flat face — dex-net's quadratic zero-crossing search misses
//!   contacts on exactly linear fields (see reference/graspnet-layout.md).

use std::fmt::Write as _;
use std::path::Path;

use nalgebra::{Point3, Vector3};
use rayon::prelude::*;
use tog_core::geometry::{from_parry_vector, to_parry_point, to_parry_pose};
use tog_core::{Error, Result};

use crate::annotate::surface_points;
use crate::shape::ObjectShape;

/// Spacing of the points of `nontextured.ply`, metres.
pub const PLY_SPACING: f64 = 0.002;
/// Resolution of `textured.sdf`, metres.
pub const SDF_RESOLUTION: f64 = 0.0015;
/// Padding of the SDF grid around the object, metres.
pub const SDF_PADDING: f64 = 0.015;

/// Writes `nontextured.ply`, `textured.obj` and `textured.sdf` of `shape` into `dir`
/// (created if missing); `seed` fixes the point sampling. The bytes depend only on the
/// inputs. `Err` (before anything is written) when the shape fails
/// [`ObjectShape::validate`].
pub fn write_model_files(dir: &Path, shape: &ObjectShape, seed: u64) -> Result<()> {
    // both validate the shape, before anything is written
    let ply = ply_bytes(shape, seed)?;
    let sdf = sdf_text(shape)?;
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    write(&dir.join("nontextured.ply"), &ply)?;
    write(&dir.join("textured.obj"), obj_text(shape).as_bytes())?;
    write(&dir.join("textured.sdf"), sdf.as_bytes())
}

/// Writes beside the target and renames, so concurrent shards writing the same model
/// never expose a half-written file.
fn write(path: &Path, bytes: &[u8]) -> Result<()> {
    let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("model");
    let tmp = path.with_file_name(format!(".{name}.{}", std::process::id()));
    std::fs::write(&tmp, bytes).map_err(|e| Error::io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
}

/// Outward unit normal of the union's surface at (or near) `p`.
fn normal_at(shape: &parry3d_f64::shape::SharedShape, p: &Point3<f64>) -> Vector3<f64> {
    let id = to_parry_pose(&nalgebra::Isometry3::identity());
    let e = 1e-4;
    let d = |q: Point3<f64>| signed_distance_parts(shape, &id, &q);
    let g = Vector3::new(
        d(p + Vector3::x() * e) - d(p - Vector3::x() * e),
        d(p + Vector3::y() * e) - d(p - Vector3::y() * e),
        d(p + Vector3::z() * e) - d(p - Vector3::z() * e),
    );
    g.try_normalize(1e-12).unwrap_or_else(Vector3::z)
}

fn signed_distance_parts(
    shape: &parry3d_f64::shape::SharedShape,
    pose: &parry3d_f64::math::Pose,
    p: &Point3<f64>,
) -> f64 {
    let proj = shape.project_point(pose, to_parry_point(p), true);
    if !proj.is_inside {
        return (from_parry_vector(proj.point) - p.coords).norm();
    }
    let proj = shape.project_point(pose, to_parry_point(p), false);
    -(from_parry_vector(proj.point) - p.coords).norm()
}

/// The PLY point cloud (positions and normals); `Err` when the shape fails
/// [`ObjectShape::validate`].
pub fn ply_bytes(shape: &ObjectShape, seed: u64) -> Result<Vec<u8>> {
    let points = surface_points(shape, PLY_SPACING, seed)?;
    let parry = shape.parry_shape_unchecked();
    let mut out = format!(
        "ply\nformat binary_little_endian 1.0\ncomment TOG object model, surface samples {} mm apart\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nproperty float nx\nproperty float ny\nproperty float nz\nend_header\n",
        PLY_SPACING * 1000.0,
        points.len()
    )
    .into_bytes();
    let normals: Vec<Vector3<f64>> = points.par_iter().map(|p| normal_at(&parry, p)).collect();
    for (p, n) in points.iter().zip(&normals) {
        for v in [p.x, p.y, p.z, n.x, n.y, n.z] {
            out.extend_from_slice(&(v as f32).to_le_bytes());
        }
    }
    Ok(out)
}

/// The OBJ mesh.
pub fn obj_text(shape: &ObjectShape) -> String {
    let (vertices, faces) = shape.trimesh();
    let mut s = String::with_capacity(40 * (vertices.len() + faces.len()));
    s.push_str("# TOG object model\n");
    for v in &vertices {
        let _ = writeln!(s, "v {:.6} {:.6} {:.6}", v.x, v.y, v.z);
    }
    for f in &faces {
        // OBJ counts from 1; u64 so that no index (even a bad hull's) overflows
        let [a, b, c] = f.map(|i| u64::from(i) + 1);
        let _ = writeln!(s, "f {a} {b} {c}");
    }
    s
}

/// The SDF grid as dex-net's text format; `Err` when the shape fails
/// [`ObjectShape::validate`].
pub fn sdf_text(shape: &ObjectShape) -> Result<String> {
    shape.validate()?;
    let (vertices, _) = shape.trimesh();
    let (mut lo, mut hi) = (
        Vector3::repeat(f64::INFINITY),
        Vector3::repeat(f64::NEG_INFINITY),
    );
    for v in &vertices {
        lo = lo.inf(&v.coords);
        hi = hi.sup(&v.coords);
    }
    let origin = lo - Vector3::repeat(SDF_PADDING);
    let dims = (hi - lo + Vector3::repeat(2.0 * SDF_PADDING)) / SDF_RESOLUTION;
    let [nx, ny, nz] = [0, 1, 2].map(|k| dims[k].ceil() as usize + 1);
    let parts: Vec<_> = shape
        .parts_unchecked()
        .into_iter()
        .map(|(pose, s)| (to_parry_pose(&pose), s))
        .collect();
    let union = shape.parry_shape_unchecked();
    let id = to_parry_pose(&nalgebra::Isometry3::identity());
    // one z-slice per task; x fastest, then y, then z
    let slices: Vec<String> = (0..nz)
        .into_par_iter()
        .map(|k| {
            let mut s = String::with_capacity(nx * ny * 10);
            for j in 0..ny {
                for i in 0..nx {
                    let p = Point3::from(
                        origin + Vector3::new(i as f64, j as f64, k as f64) * SDF_RESOLUTION,
                    );
                    let proj = union.project_point(&id, to_parry_point(&p), true);
                    let d = if proj.is_inside {
                        // inside the union: the deepest piece that holds the point (a
                        // lower bound on the depth where pieces overlap)
                        -parts
                            .iter()
                            .filter(|(pose, s)| s.contains_point(pose, to_parry_point(&p)))
                            .map(|(pose, s)| {
                                let q = s.project_point(pose, to_parry_point(&p), false);
                                (from_parry_vector(q.point) - p.coords).norm()
                            })
                            .fold(0.0, f64::max)
                    } else {
                        (from_parry_vector(proj.point) - p.coords).norm()
                    };
                    let _ = writeln!(s, "{:.6}", d + d * d);
                }
            }
            s
        })
        .collect();
    let mut out = format!(
        "{nx} {ny} {nz}\n{:.6} {:.6} {:.6}\n{:.6}\n",
        origin.x, origin.y, origin.z, SDF_RESOLUTION
    );
    for s in slices {
        out.push_str(&s);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::Primitive;

    #[test]
    fn sdf_is_negative_inside_and_grows_outside() {
        let shape = ObjectShape::primitive(Primitive::Box {
            half_extents: [0.01, 0.01, 0.01],
        });
        let text = sdf_text(&shape).expect("valid shape");
        let mut lines = text.lines();
        let dims: Vec<usize> = lines
            .next()
            .expect("dims")
            .split_whitespace()
            .map(|x| x.parse().expect("int"))
            .collect();
        let origin: Vec<f64> = lines
            .next()
            .expect("origin")
            .split_whitespace()
            .map(|x| x.parse().expect("float"))
            .collect();
        assert!((origin[0] + 0.025).abs() < 1e-9);
        let _res = lines.next();
        let values: Vec<f64> = lines.map(|l| l.parse().expect("float")).collect();
        assert_eq!(values.len(), dims.iter().product::<usize>());
        let at = |i: usize, j: usize, k: usize| values[i + dims[0] * (j + dims[1] * k)];
        let c = dims[0] / 2;
        assert!(at(c, c, c) < -0.009, "centre {}", at(c, c, c));
        assert!(at(0, 0, 0) > 0.02, "corner {}", at(0, 0, 0));
    }

    #[test]
    fn a_bad_shape_writes_nothing_and_is_an_error() {
        let shape = ObjectShape::primitive(Primitive::Capsule {
            radius: 0.0,
            half_height: 0.03,
        });
        // refused before the directory is created: nothing touches the disk
        let root = tempfile::tempdir().expect("tempdir");
        let dir = root.path().join("model");
        let err = write_model_files(&dir, &shape, 0).expect_err("zero radius");
        assert!(err.to_string().contains("radius"), "{err}");
        assert!(!dir.exists());
        let err = sdf_text(&ObjectShape { pieces: Vec::new() }).expect_err("no pieces");
        assert!(err.to_string().contains("pieces"), "{err}");
    }
}
