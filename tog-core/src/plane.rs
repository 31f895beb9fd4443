//! Dominant plane fitting (the table, a shelf, a bin floor) by RANSAC with a least-squares
//! refinement on the inliers.

use nalgebra::{Matrix3, Point3, SymmetricEigen, Unit, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::{Error, Result};

/// A plane `n · p = d` with unit normal `n`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Plane {
    /// Unit normal, oriented towards the camera (origin) side.
    pub normal: Unit<Vector3<f64>>,
    /// Offset: `n · p = offset` on the plane.
    pub offset: f64,
}

impl Plane {
    /// Signed distance of `p` (positive on the camera side).
    pub fn signed_distance(&self, p: &Point3<f64>) -> f64 {
        self.normal.dot(&p.coords) - self.offset
    }
}

/// RANSAC parameters.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlaneParams {
    /// Inlier distance, metres.
    pub threshold: f64,
    /// RANSAC hypotheses.
    pub iterations: usize,
    /// Points used to score hypotheses (a deterministic subsample).
    pub sample_size: usize,
    /// A plane must hold at least this fraction of the points.
    pub min_inlier_fraction: f64,
    /// Seed of the sampling.
    pub seed: u64,
}

impl Default for PlaneParams {
    fn default() -> Self {
        Self {
            threshold: 0.005,
            iterations: 200,
            sample_size: 3000,
            min_inlier_fraction: 0.2,
            seed: 0,
        }
    }
}

impl PlaneParams {
    /// Checks the parameters: a finite inlier distance > 0, at least one hypothesis, a
    /// sample of at least 3 points and an inlier fraction in `[0, 1]`.
    pub fn validate(&self) -> Result<()> {
        let reason = if !(self.threshold.is_finite() && self.threshold > 0.0) {
            format!(
                "threshold (the inlier distance) must be finite and > 0 m, got {}",
                self.threshold
            )
        } else if self.iterations == 0 {
            "iterations must be >= 1".to_string()
        } else if self.sample_size < 3 {
            format!("sample_size must be >= 3 points, got {}", self.sample_size)
        } else if !(0.0..=1.0).contains(&self.min_inlier_fraction) {
            format!(
                "min_inlier_fraction must be in [0, 1], got {}",
                self.min_inlier_fraction
            )
        } else {
            return Ok(());
        };
        Err(Error::invalid_argument("plane params", reason))
    }
}

/// The plane holding the most points, if it holds at least `min_inlier_fraction` of
/// them; deterministic for a given seed.
pub fn fit_dominant_plane(points: &[Point3<f64>], params: &PlaneParams) -> Option<Plane> {
    if points.len() < 3 {
        return None;
    }
    let stride = (points.len() / params.sample_size.max(1)).max(1);
    let sample: Vec<Point3<f64>> = points.iter().step_by(stride).copied().collect();
    let mut rng = ChaCha8Rng::seed_from_u64(params.seed);
    let mut best: Option<(usize, Plane)> = None;
    for _ in 0..params.iterations {
        let a = sample[rng.random_range(0..sample.len())];
        let b = sample[rng.random_range(0..sample.len())];
        let c = sample[rng.random_range(0..sample.len())];
        let Some(n) = (b - a).cross(&(c - a)).try_normalize(1e-12) else {
            continue;
        };
        let plane = oriented(n, n.dot(&a.coords));
        let count = sample
            .iter()
            .filter(|p| plane.signed_distance(p).abs() < params.threshold)
            .count();
        if best.is_none_or(|(bc, _)| count > bc) {
            best = Some((count, plane));
        }
    }
    let (_, plane) = best?;
    // least-squares refinement on the inliers of the whole cloud
    let inliers: Vec<&Point3<f64>> = points
        .iter()
        .filter(|p| plane.signed_distance(p).abs() < params.threshold)
        .collect();
    if (inliers.len() as f64) < params.min_inlier_fraction * points.len() as f64
        || inliers.len() < 3
    {
        return None;
    }
    let mean = inliers.iter().fold(Vector3::zeros(), |s, p| s + p.coords) / inliers.len() as f64;
    let mut cov = Matrix3::zeros();
    for p in &inliers {
        let d = p.coords - mean;
        cov += d * d.transpose();
    }
    let eig = SymmetricEigen::new(cov);
    let imin = eig.eigenvalues.imin();
    let n: Vector3<f64> = eig.eigenvectors.column(imin).into_owned();
    let n = n.try_normalize(1e-12)?;
    Some(oriented(n, n.dot(&mean)))
}

fn oriented(n: Vector3<f64>, offset: f64) -> Plane {
    // the camera (origin) must be on the positive side: n · 0 − offset > 0
    if offset > 0.0 {
        Plane {
            normal: Unit::new_unchecked(-n),
            offset: -offset,
        }
    } else {
        Plane {
            normal: Unit::new_unchecked(n),
            offset,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_params_are_named() {
        assert!(PlaneParams::default().validate().is_ok());
        let bad = [
            PlaneParams {
                threshold: f64::NAN,
                ..PlaneParams::default()
            },
            PlaneParams {
                threshold: 0.0,
                ..PlaneParams::default()
            },
            PlaneParams {
                iterations: 0,
                ..PlaneParams::default()
            },
            PlaneParams {
                sample_size: 2,
                ..PlaneParams::default()
            },
            PlaneParams {
                min_inlier_fraction: 1.5,
                ..PlaneParams::default()
            },
        ];
        for (p, name) in bad.iter().zip([
            "threshold",
            "threshold",
            "iterations",
            "sample_size",
            "min_inlier_fraction",
        ]) {
            let err = p.validate().expect_err("invalid");
            assert!(err.to_string().contains(name), "{err}");
        }
    }

    #[test]
    fn finds_a_tilted_table_under_clutter() {
        let n = Vector3::new(0.0, -0.5, 0.8).normalize();
        let mut pts = Vec::new();
        // a plane 0.6 m away, tilted towards the camera, plus a blob of "objects"
        for i in -50..50 {
            for j in -50..50 {
                let x = f64::from(i) * 0.004;
                let y = f64::from(j) * 0.004;
                let z = (0.6 + 0.5 * y) / 0.8;
                pts.push(Point3::new(x, y, z));
            }
        }
        for i in 0..2000 {
            let t = f64::from(i);
            pts.push(Point3::new(
                0.03 * t.sin(),
                0.03 * (t * 0.7).cos(),
                0.6 + 0.02 * (t * 0.3).sin(),
            ));
        }
        let p = fit_dominant_plane(&pts, &PlaneParams::default()).expect("plane");
        assert!(p.normal.dot(&(-n)).abs() > 0.999, "{p:?}");
        assert!(p.signed_distance(&Point3::origin()) > 0.0);
        assert!(p.signed_distance(&pts[5050]).abs() < 1e-6);
        assert!(fit_dominant_plane(&pts[..2], &PlaneParams::default()).is_none());
    }
}
