//! graspnet `.npy` grasp arrays: `(N, 17)` float64, as graspnetAPI's
//! `GraspGroup.save_npy` writes and `GraspGroup.from_npy` reads.

use std::fs::File;
use std::io::{BufReader, BufWriter};
use std::path::Path;

use npyz::WriterBuilder;

use crate::error::{Error, Result};
use crate::grasp::{GRASP_ROW_LEN, GraspSet};

/// Reads an `(N, 17)` array of float64 (float32 is accepted and widened; Fortran order is
/// transposed). Errors name the file and what was wrong with it.
pub fn read_grasps(path: &Path) -> Result<GraspSet> {
    let file = File::open(path).map_err(|e| Error::io(path, e))?;
    let npy = npyz::NpyFile::new(BufReader::new(file))
        .map_err(|e| Error::format(path, format!("not a .npy file: {e}")))?;
    let shape = npy.shape().to_vec();
    let fortran = matches!(npy.order(), npyz::Order::Fortran);
    let (n, cols) = match shape.as_slice() {
        [n, c] => (*n as usize, *c as usize),
        [0] => (0, GRASP_ROW_LEN),
        other => {
            return Err(Error::format(
                path,
                format!("grasp arrays have shape (N, 17), got {other:?}"),
            ));
        }
    };
    if cols != GRASP_ROW_LEN {
        return Err(Error::format(
            path,
            format!("grasp arrays have shape (N, 17), got ({n}, {cols})"),
        ));
    }
    let dtype = format!("{:?}", npy.dtype());
    let mut values: Vec<f64> = match npy.try_data::<f64>() {
        Ok(reader) => reader
            .collect::<std::io::Result<_>>()
            .map_err(|e| Error::format(path, format!("truncated or corrupt data: {e}")))?,
        Err(npy) => match npy.try_data::<f32>() {
            Ok(reader) => reader
                .map(|r| r.map(f64::from))
                .collect::<std::io::Result<_>>()
                .map_err(|e| Error::format(path, format!("truncated or corrupt data: {e}")))?,
            Err(_) => {
                return Err(Error::format(
                    path,
                    format!("grasp arrays hold float64 (or float32), got dtype {dtype}"),
                ));
            }
        },
    };
    if values.len() != n * cols {
        return Err(Error::format(
            path,
            format!("expected {} values, found {}", n * cols, values.len()),
        ));
    }
    if fortran {
        let mut c_order = vec![0.0; values.len()];
        for r in 0..n {
            for c in 0..cols {
                c_order[r * cols + c] = values[c * n + r];
            }
        }
        values = c_order;
    }
    GraspSet::from_array(&values).map_err(|e| Error::format(path, e.to_string()))
}

/// Writes an `(N, 17)` little-endian float64 array in C order.
pub fn write_grasps(path: &Path, grasps: &GraspSet) -> Result<()> {
    let file = File::create(path).map_err(|e| Error::io(path, e))?;
    let mut writer = npyz::WriteOptions::<f64>::new()
        .default_dtype()
        .shape(&[grasps.len() as u64, GRASP_ROW_LEN as u64])
        .writer(BufWriter::new(file))
        .begin_nd()
        .map_err(|e| Error::io(path, e))?;
    writer
        .extend(grasps.to_array())
        .map_err(|e| Error::io(path, e))?;
    writer.finish().map_err(|e| Error::io(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grasp::tests::arb_grasp;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(16))]
        #[test]
        fn npy_round_trip_is_lossless(gs in proptest::collection::vec(arb_grasp(), 0..10)) {
            let dir = tempfile::tempdir().expect("tempdir");
            let path = dir.path().join("g.npy");
            let set = GraspSet::from(gs);
            write_grasps(&path, &set).expect("write");
            let back = read_grasps(&path).expect("read");
            prop_assert_eq!(back, set);
        }
    }

    #[test]
    fn corrupt_files_are_format_errors() {
        let dir = tempfile::tempdir().expect("tempdir");
        let missing = dir.path().join("missing.npy");
        assert!(matches!(read_grasps(&missing), Err(Error::Io { .. })));
        let junk = dir.path().join("junk.npy");
        std::fs::write(&junk, b"definitely not numpy").expect("write");
        let err = read_grasps(&junk).expect_err("junk");
        assert!(matches!(err, Error::Format { .. }), "{err}");
        assert!(err.to_string().contains("junk.npy"));
        // right header, wrong shape
        let wrong = dir.path().join("wrong.npy");
        npyz::to_file_1d(&wrong, vec![1.0f64, 2.0, 3.0]).expect("write");
        let err = read_grasps(&wrong).expect_err("wrong shape");
        assert!(err.to_string().contains("(N, 17)"), "{err}");
        // truncated data
        let good = dir.path().join("good.npy");
        let set = GraspSet::from(vec![
            crate::grasp::Grasp::from_axes(
                &nalgebra::Point3::new(0.0, 0.0, 0.5),
                &nalgebra::Vector3::z(),
                &nalgebra::Vector3::x(),
                0.05,
                0.02,
                1.0,
            )
            .expect("valid");
            3
        ]);
        write_grasps(&good, &set).expect("write");
        let bytes = std::fs::read(&good).expect("read");
        let cut = dir.path().join("cut.npy");
        std::fs::write(&cut, &bytes[..bytes.len() - 40]).expect("write");
        assert!(matches!(read_grasps(&cut), Err(Error::Format { .. })));
    }
}
