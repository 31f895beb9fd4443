//! graspnet `.npy` grasp arrays: `(N, 17)` float64, as graspnetAPI's
//! `GraspGroup.save_npy` writes and `GraspGroup.from_npy` reads.

use std::path::Path;

use crate::error::{Error, Result};
use crate::grasp::{GRASP_ROW_LEN, GraspSet};
use crate::io::npz::{NpyArray, NpyData, encode_npy, parse_npy};

/// Reads one `.npy` array (formats 1.0–3.0, any dtype `io::npz` knows, Fortran order
/// returned in C order). Errors name the file and what was wrong with it.
pub fn read_npy(path: &Path) -> Result<NpyArray> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    parse_npy(&bytes).map_err(|reason| Error::format(path, reason))
}

/// Writes one `.npy` array exactly as `np.save` writes a C-contiguous array.
pub fn write_npy(path: &Path, array: &NpyArray) -> Result<()> {
    std::fs::write(path, encode_npy(array)).map_err(|e| Error::io(path, e))
}

/// Reads an `(N, 17)` array of float64 (float32 is accepted and widened; Fortran order is
/// transposed). Errors name the file and what was wrong with it.
pub fn read_grasps(path: &Path) -> Result<GraspSet> {
    let array = read_npy(path)?;
    let n = match array.shape.as_slice() {
        [n, GRASP_ROW_LEN] => *n,
        [0] => 0,
        other => {
            return Err(Error::format(
                path,
                format!("grasp arrays have shape (N, 17), got {other:?}"),
            ));
        }
    };
    let descr = array.descr();
    let values = match array.data {
        NpyData::F64(v) => v,
        NpyData::F32(v) => v.into_iter().map(f64::from).collect(),
        _ => {
            return Err(Error::format(
                path,
                format!("grasp arrays hold float64 (or float32), got dtype {descr}"),
            ));
        }
    };
    debug_assert_eq!(values.len(), n * GRASP_ROW_LEN);
    GraspSet::from_array(&values).map_err(|e| Error::format(path, e.to_string()))
}

/// Writes an `(N, 17)` little-endian float64 array in C order.
pub fn write_grasps(path: &Path, grasps: &GraspSet) -> Result<()> {
    write_npy(
        path,
        &NpyArray::f64(vec![grasps.len(), GRASP_ROW_LEN], grasps.to_array())?,
    )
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
        write_npy(
            &wrong,
            &NpyArray::f64(vec![3], vec![1.0, 2.0, 3.0]).expect("valid"),
        )
        .expect("write");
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
