//! Object model files of the GraspNet-1Billion layout, read the way graspnetAPI's
//! evaluation reads them: the vertices of `nontextured.ply` (Open3D's
//! `read_point_cloud`) and dex-net's text SDF `textured.sdf` (`SdfFile._read_3d`).

use std::path::Path;

use nalgebra::{Point3, Vector3};

use crate::error::{Error, Result};

/// The vertices of a PLY file (`format ascii` or `binary_little_endian`, vertex
/// properties `x`, `y`, `z` of type float or double; other scalar vertex properties are
/// skipped). Elements after the vertices (faces) are ignored.
pub fn read_ply_points(path: &Path) -> Result<Vec<Point3<f64>>> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let bad = |reason: String| Error::format(path, reason);
    let end = find_subslice(&bytes, b"end_header")
        .ok_or_else(|| bad("no `end_header` line: not a PLY file".into()))?;
    let header =
        std::str::from_utf8(&bytes[..end]).map_err(|_| bad("the PLY header is not text".into()))?;
    let mut body_start = end + "end_header".len();
    // the header ends with "\n" or "\r\n"
    if bytes.get(body_start) == Some(&b'\r') {
        body_start += 1;
    }
    if bytes.get(body_start) != Some(&b'\n') {
        return Err(bad("`end_header` is not followed by a newline".into()));
    }
    body_start += 1;

    let mut lines = header.lines();
    if lines.next().map(str::trim) != Some("ply") {
        return Err(bad("the file does not start with `ply`".into()));
    }
    let mut format = None;
    // (name, count, [(type, property name)])
    let mut elements: Vec<PlyElement> = Vec::new();
    for line in lines {
        let words: Vec<&str> = line.split_whitespace().collect();
        match words.as_slice() {
            ["format", f, _version] => format = Some(f.to_string()),
            ["element", name, count] => {
                let count = count
                    .parse()
                    .map_err(|_| bad(format!("bad element count in {line:?}")))?;
                elements.push((name.to_string(), count, Vec::new()));
            }
            ["property", "list", ..] => {
                let e = elements
                    .last_mut()
                    .ok_or_else(|| bad(format!("property before any element: {line:?}")))?;
                e.2.push(("list".into(), String::new()));
            }
            ["property", ty, name] => {
                let e = elements
                    .last_mut()
                    .ok_or_else(|| bad(format!("property before any element: {line:?}")))?;
                e.2.push((ty.to_string(), name.to_string()));
            }
            ["comment", ..] | ["obj_info", ..] | [] => {}
            _ => return Err(bad(format!("unexpected PLY header line {line:?}"))),
        }
    }
    let format = format.ok_or_else(|| bad("no `format` line".into()))?;
    let Some(pos) = elements.iter().position(|e| e.0 == "vertex") else {
        return Err(bad("no `element vertex`".into()));
    };
    if elements[..pos].iter().any(|e| e.1 > 0) {
        return Err(bad(
            "elements before `vertex` are not supported; write the vertices first".into(),
        ));
    }
    let (_, count, props) = &elements[pos];
    let size_of = |ty: &str| -> Option<usize> {
        Some(match ty {
            "char" | "uchar" | "int8" | "uint8" => 1,
            "short" | "ushort" | "int16" | "uint16" => 2,
            "int" | "uint" | "float" | "int32" | "uint32" | "float32" => 4,
            "double" | "float64" => 8,
            _ => return None,
        })
    };
    let mut offsets = [None; 3];
    let mut stride = 0;
    for (ty, name) in props {
        let size = size_of(ty).ok_or_else(|| {
            bad(format!(
                "vertex property {name:?} has type {ty:?}; only scalar properties are supported"
            ))
        })?;
        if let Some(axis) = ["x", "y", "z"].iter().position(|a| a == name) {
            if !matches!(ty.as_str(), "float" | "float32" | "double" | "float64") {
                return Err(bad(format!(
                    "vertex {name} must be float or double, got {ty}"
                )));
            }
            offsets[axis] = Some((stride, size));
        }
        stride += size;
    }
    let [Some(ox), Some(oy), Some(oz)] = offsets else {
        return Err(bad("vertex lacks one of the properties x, y, z".into()));
    };
    let body = &bytes[body_start..];
    match format.as_str() {
        "binary_little_endian" => {
            let need = count
                .checked_mul(stride)
                .ok_or_else(|| bad("vertex count overflows".into()))?;
            if body.len() < need {
                return Err(bad(format!(
                    "{count} vertices of {stride} bytes need {need} bytes, the file has {}",
                    body.len()
                )));
            }
            let read = |rec: &[u8], (off, size): (usize, usize)| -> f64 {
                if size == 4 {
                    let mut b = [0u8; 4];
                    b.copy_from_slice(&rec[off..off + 4]);
                    f64::from(f32::from_le_bytes(b))
                } else {
                    let mut b = [0u8; 8];
                    b.copy_from_slice(&rec[off..off + 8]);
                    f64::from_le_bytes(b)
                }
            };
            let points: Vec<Point3<f64>> = body[..need]
                .chunks_exact(stride)
                .map(|rec| Point3::new(read(rec, ox), read(rec, oy), read(rec, oz)))
                .collect();
            check_finite(path, points)
        }
        "ascii" => {
            let text =
                std::str::from_utf8(body).map_err(|_| bad("ASCII body is not text".into()))?;
            let index = |name: &str| props.iter().position(|p| p.1 == name).unwrap_or(0);
            let (ix, iy, iz) = (index("x"), index("y"), index("z"));
            // a vertex line holds at least "0 0 0\n": a corrupt count reserves no more
            let mut points = Vec::with_capacity((*count).min(text.len() / 6));
            for (n, line) in text.lines().take(*count).enumerate() {
                let v: Vec<&str> = line.split_whitespace().collect();
                let get = |i: usize| -> Result<f64> {
                    v.get(i)
                        .and_then(|s| s.parse().ok())
                        .ok_or_else(|| bad(format!("vertex {n}: cannot read {line:?}")))
                };
                points.push(Point3::new(get(ix)?, get(iy)?, get(iz)?));
            }
            if points.len() < *count {
                return Err(bad(format!(
                    "the header promises {count} vertices, the body has {}",
                    points.len()
                )));
            }
            check_finite(path, points)
        }
        other => Err(bad(format!(
            "PLY format {other:?} is not supported (ascii or binary_little_endian)"
        ))),
    }
}

/// A PLY header element: name, count, `(type, name)` of its properties.
type PlyElement = (String, usize, Vec<(String, String)>);

fn check_finite(path: &Path, points: Vec<Point3<f64>>) -> Result<Vec<Point3<f64>>> {
    match points
        .iter()
        .position(|p| !p.coords.iter().all(|v| v.is_finite()))
    {
        Some(i) => Err(Error::format(path, format!("vertex {i} is not finite"))),
        None => Ok(points),
    }
}

fn find_subslice(haystack: &[u8], needle: &[u8]) -> Option<usize> {
    haystack.windows(needle.len()).position(|w| w == needle)
}

/// A signed-distance grid in dex-net's text format: grid point `(i, j, k)` lies at
/// `origin + resolution · (i, j, k)` (object frame, metres), values are signed distances in
/// metres, negative inside.
#[derive(Clone, Debug, PartialEq)]
pub struct SdfGrid {
    /// Grid points along x, y, z.
    pub dims: [usize; 3],
    /// Position of grid point (0, 0, 0), metres.
    pub origin: Vector3<f64>,
    /// Spacing, metres.
    pub resolution: f64,
    /// Values, x fastest, then y, then z (the file's order).
    pub data: Vec<f64>,
}

impl SdfGrid {
    /// Reads `textured.sdf`: line 1 `nx ny nz`, line 2 the origin, line 3 the resolution,
    /// then `nx·ny·nz` values, one per line.
    pub fn read(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let bad = |reason: String| Error::format(path, reason);
        let mut lines = text.lines();
        let mut header = |what: &str, n: usize| -> Result<Vec<f64>> {
            let line = lines
                .next()
                .ok_or_else(|| bad(format!("the file ends before the {what} line")))?;
            let v: Vec<f64> = line
                .split_whitespace()
                .map(str::parse)
                .collect::<std::result::Result<_, _>>()
                .map_err(|_| bad(format!("cannot read the {what} line {line:?}")))?;
            if v.len() != n {
                return Err(bad(format!("the {what} line {line:?} needs {n} numbers")));
            }
            Ok(v)
        };
        let d = header("dimensions", 3)?;
        let o = header("origin", 3)?;
        let r = header("resolution", 1)?[0];
        if d.iter().any(|&x| x < 2.0 || x.fract() != 0.0) {
            return Err(bad(format!("dimensions {d:?} must be integers >= 2")));
        }
        if !(r.is_finite() && r > 0.0 && o.iter().all(|v| v.is_finite())) {
            return Err(bad(format!("resolution {r} or origin {o:?} is invalid")));
        }
        let dims = [d[0] as usize, d[1] as usize, d[2] as usize];
        let n = dims[0]
            .checked_mul(dims[1])
            .and_then(|n| n.checked_mul(dims[2]))
            .ok_or_else(|| bad(format!("dimensions {d:?} overflow the number of values")))?;
        // a value line holds at least "0\n": a corrupt header reserves no more
        let mut data = Vec::with_capacity(n.min(text.len() / 2));
        for (i, line) in lines.enumerate().take(n) {
            let v: f64 = line
                .trim()
                .parse()
                .map_err(|_| bad(format!("value {i} ({line:?}) is not a number")))?;
            if !v.is_finite() {
                return Err(bad(format!("value {i} is not finite")));
            }
            data.push(v);
        }
        if data.len() != n {
            return Err(bad(format!(
                "{dims:?} needs {n} values, the file has {}",
                data.len()
            )));
        }
        Ok(Self {
            dims,
            origin: Vector3::new(o[0], o[1], o[2]),
            resolution: r,
            data,
        })
    }

    /// The value at grid point `(i, j, k)` (no bounds check beyond the slice's).
    pub fn at(&self, i: usize, j: usize, k: usize) -> f64 {
        self.data[i + self.dims[0] * (j + self.dims[1] * k)]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::test_util::assert_format_error;

    #[test]
    fn ply_binary_and_ascii_agree() {
        let dir = tempfile::tempdir().expect("tempdir");
        let pts = [[0.5f32, -1.0, 2.0], [0.25, 0.125, -3.5]];
        let mut bin = b"ply\nformat binary_little_endian 1.0\ncomment x\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nelement face 0\nproperty list uchar int vertex_indices\nend_header\n".to_vec();
        for p in pts {
            for v in p {
                bin.extend_from_slice(&v.to_le_bytes());
            }
            bin.push(7);
        }
        let b = dir.path().join("b.ply");
        std::fs::write(&b, &bin).expect("write");
        let a = dir.path().join("a.ply");
        std::fs::write(
            &a,
            "ply\nformat ascii 1.0\nelement vertex 2\nproperty double x\nproperty double y\nproperty double z\nend_header\n0.5 -1 2\n0.25 0.125 -3.5\n",
        )
        .expect("write");
        let pb = read_ply_points(&b).expect("binary");
        let pa = read_ply_points(&a).expect("ascii");
        assert_eq!(pb, pa);
        assert_eq!(pb[1], Point3::new(0.25, 0.125, -3.5));
    }

    #[test]
    fn broken_ply_is_a_format_error() {
        let dir = tempfile::tempdir().expect("tempdir");
        let p = dir.path().join("t.ply");
        std::fs::write(&p, "ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nend_header\n\0\0\0\0").expect("write");
        assert_format_error(read_ply_points(&p), "t.ply", "need 36 bytes");
        std::fs::write(&p, "not a ply").expect("write");
        assert_format_error(read_ply_points(&p), "t.ply", "end_header");
        // an ASCII count no body can hold is an error, not a capacity overflow
        for count in ["18446744073709551615", "1000000000000"] {
            std::fs::write(&p, format!("ply\nformat ascii 1.0\nelement vertex {count}\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 0\n")).expect("write");
            assert_format_error(read_ply_points(&p), "t.ply", "the body has 1");
        }
    }

    #[test]
    fn sdf_reads_x_fastest_and_rejects_short_files() {
        let dir = tempfile::tempdir().expect("tempdir");
        let p = dir.path().join("m.sdf");
        let mut text = String::from("2 3 2\n-0.1 -0.2 -0.3\n0.01\n");
        for n in 0..12 {
            text.push_str(&format!("{}\n", f64::from(n) * 0.001));
        }
        std::fs::write(&p, &text).expect("write");
        let g = SdfGrid::read(&p).expect("sdf");
        assert_eq!(g.dims, [2, 3, 2]);
        assert_eq!(g.at(1, 2, 1), 0.011);
        assert_eq!(g.at(1, 0, 0), 0.001);
        assert_eq!(g.at(0, 1, 0), 0.002);
        let short: String = text.lines().take(10).map(|l| format!("{l}\n")).collect();
        std::fs::write(&p, short).expect("write");
        assert_format_error(SdfGrid::read(&p), "m.sdf", "needs 12 values");
        // corrupt headers that promise more than memory holds are format errors
        std::fs::write(&p, "1e20 2 2\n0 0 0\n0.01\n0\n").expect("write");
        assert_format_error(SdfGrid::read(&p), "m.sdf", "overflow");
        std::fs::write(&p, "100000 100000 100000\n0 0 0\n0.01\n0\n").expect("write");
        assert_format_error(SdfGrid::read(&p), "m.sdf", "needs 1000000000000000 values");
    }
}
