//! Voxel downsampling and a uniform-grid spatial hash for radius queries.

use std::collections::{HashMap, HashSet};
use std::hash::{BuildHasherDefault, Hasher};
use std::ops::ControlFlow;

use nalgebra::Point3;

/// FxHash (rustc's hasher, with rustc-hash 2's final rotation): one multiply per word.
/// The voxel maps' keys are small integer tuples computed from points, so SipHash's
/// resistance to chosen keys buys nothing here and was the largest part of each lookup
/// (the collision filter makes thousands per grasp).
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct CellHasher(u64);

impl CellHasher {
    const SEED: u64 = 0xf135_7aea_2e62_a9c5;

    fn add(&mut self, word: u64) {
        self.0 = self.0.wrapping_add(word).wrapping_mul(Self::SEED);
    }
}

impl Hasher for CellHasher {
    fn write(&mut self, bytes: &[u8]) {
        for chunk in bytes.chunks(8) {
            let mut word = [0u8; 8];
            word[..chunk.len()].copy_from_slice(chunk);
            self.add(u64::from_le_bytes(word));
        }
    }

    fn write_u64(&mut self, i: u64) {
        self.add(i);
    }

    fn write_i64(&mut self, i: i64) {
        self.add(i as u64);
    }

    fn write_usize(&mut self, i: usize) {
        self.add(i as u64);
    }

    fn finish(&self) -> u64 {
        self.0.rotate_left(26)
    }
}

/// A hash map keyed by voxel (or height-map cell) indices, hashed with [`CellHasher`].
pub(crate) type CellMap<K, V> = HashMap<K, V, BuildHasherDefault<CellHasher>>;
/// The set version of [`CellMap`].
pub(crate) type CellSet<K> = HashSet<K, BuildHasherDefault<CellHasher>>;

/// Whether `p` lies in the axis-aligned box `[lo, hi]`, boundary included: the test
/// [`SpatialHash::for_each_in_box`] applies.
pub fn in_box(p: &Point3<f64>, lo: &Point3<f64>, hi: &Point3<f64>) -> bool {
    (0..3).all(|i| p[i] >= lo[i] && p[i] <= hi[i])
}

/// `x.floor() as i64`, without the call to libm's `floor` that x86-64's baseline
/// instruction set (no SSE4.1 rounding) compiles `f64::floor` to: truncate, then step
/// down where truncation went up. The same value for every `x`, NaN (0) and the
/// infinities (saturated) included; the voxel keys are computed millions of times.
#[inline]
pub fn floor_i64(x: f64) -> i64 {
    let t = x as i64;
    if (t as f64) > x {
        t.saturating_sub(1)
    } else {
        t
    }
}

/// Index of the voxel of edge `size` metres holding `p` (floor of each coordinate / size).
pub fn cell_of(p: &Point3<f64>, size: f64) -> (i64, i64, i64) {
    (
        floor_i64(p.x / size),
        floor_i64(p.y / size),
        floor_i64(p.z / size),
    )
}

/// Replaces the points of every occupied voxel of edge `size` metres by their centroid,
/// on a grid aligned with the origin ([`cell_of`]). The output is ordered by voxel
/// index, so it does not depend on the input order. For Open3D's exact grid see
/// [`voxel_downsample_open3d`].
pub fn voxel_downsample(points: &[Point3<f64>], size: f64) -> Vec<Point3<f64>> {
    downsample_with(points, |p| cell_of(p, size))
}

/// Open3D's `PointCloud.voxel_down_sample` cell for cell: the grid starts half a voxel
/// below the cloud's minimum bound (`floor((p − (min − size/2)) / size)`), each occupied
/// voxel becomes the mean of its points. graspnetAPI's evaluation samples its models
/// this way. The output is ordered by voxel index (Open3D's order is its hash map's).
pub fn voxel_downsample_open3d(points: &[Point3<f64>], size: f64) -> Vec<Point3<f64>> {
    let Some(first) = points.first() else {
        return Vec::new();
    };
    let min = points.iter().fold(first.coords, |m, p| m.inf(&p.coords));
    let origin = min - nalgebra::Vector3::repeat(size * 0.5);
    downsample_with(points, |p| {
        let r = (p.coords - origin) / size;
        (floor_i64(r.x), floor_i64(r.y), floor_i64(r.z))
    })
}

fn downsample_with(
    points: &[Point3<f64>],
    cell: impl Fn(&Point3<f64>) -> (i64, i64, i64),
) -> Vec<Point3<f64>> {
    let mut cells: CellMap<(i64, i64, i64), (nalgebra::Vector3<f64>, usize)> = CellMap::default();
    for p in points {
        let e = cells
            .entry(cell(p))
            .or_insert((nalgebra::Vector3::zeros(), 0));
        e.0 += p.coords;
        e.1 += 1;
    }
    let mut out: Vec<((i64, i64, i64), Point3<f64>)> = cells
        .into_iter()
        .map(|(k, (sum, n))| (k, Point3::from(sum / n as f64)))
        .collect();
    out.sort_by_key(|(k, _)| *k);
    out.into_iter().map(|(_, p)| p).collect()
}

/// Indices of one representative point per voxel (the first in input order), in input
/// order. Keeps per-point attributes (normals, pixels) attached, unlike
/// [`voxel_downsample`].
pub fn voxel_representatives(points: &[Point3<f64>], size: f64) -> Vec<usize> {
    let mut seen = CellSet::default();
    (0..points.len())
        .filter(|&i| seen.insert(cell_of(&points[i], size)))
        .collect()
}

/// A uniform grid over a point set for "which points lie within r of q" queries.
#[derive(Clone, Debug)]
pub struct SpatialHash {
    cell: f64,
    points: Vec<Point3<f64>>,
    cells: CellMap<(i64, i64, i64), Vec<u32>>,
}

impl SpatialHash {
    /// Indexes `points` with cells of edge `cell` metres (pick about the query radius).
    pub fn new(points: Vec<Point3<f64>>, cell: f64) -> Self {
        let mut cells: CellMap<(i64, i64, i64), Vec<u32>> = CellMap::default();
        for (i, p) in points.iter().enumerate() {
            cells.entry(cell_of(p, cell)).or_default().push(i as u32);
        }
        Self {
            cell,
            points,
            cells,
        }
    }

    /// The indexed points.
    pub fn points(&self) -> &[Point3<f64>] {
        &self.points
    }

    /// Calls `f(index, point)` for every point within `radius` of `q`.
    pub fn for_each_within(
        &self,
        q: &Point3<f64>,
        radius: f64,
        mut f: impl FnMut(usize, &Point3<f64>),
    ) {
        let lo = cell_of(&(q - nalgebra::Vector3::repeat(radius)), self.cell);
        let hi = cell_of(&(q + nalgebra::Vector3::repeat(radius)), self.cell);
        let r2 = radius * radius;
        for x in lo.0..=hi.0 {
            for y in lo.1..=hi.1 {
                for z in lo.2..=hi.2 {
                    if let Some(ids) = self.cells.get(&(x, y, z)) {
                        for &i in ids {
                            let p = &self.points[i as usize];
                            if (p - q).norm_squared() <= r2 {
                                f(i as usize, p);
                            }
                        }
                    }
                }
            }
        }
    }

    /// Calls `f(index, point)` for every point inside the axis-aligned box `[lo, hi]`
    /// (boundary included), until `f` breaks; returns what `f` broke with.
    pub fn try_for_each_in_box<B>(
        &self,
        lo: &Point3<f64>,
        hi: &Point3<f64>,
        f: impl FnMut(usize, &Point3<f64>) -> ControlFlow<B>,
    ) -> ControlFlow<B> {
        self.try_for_each_in_box_cells(lo, hi, |_, _| true, f)
    }

    /// [`Self::try_for_each_in_box`] over only the cells for which `keep(cell_min,
    /// cell_max)` holds (a cell is the cube `[cell_min, cell_max)`): for a caller that
    /// wants the points inside a smaller shape within the box (an oriented box, say) and
    /// can tell a cell that holds none of them. `keep` must not drop a cell that holds a
    /// point `f` would use; then the result is that of [`Self::try_for_each_in_box`]
    /// with fewer points visited.
    pub fn try_for_each_in_box_cells<B>(
        &self,
        lo: &Point3<f64>,
        hi: &Point3<f64>,
        keep: impl Fn(&Point3<f64>, &Point3<f64>) -> bool,
        mut f: impl FnMut(usize, &Point3<f64>) -> ControlFlow<B>,
    ) -> ControlFlow<B> {
        let (c0, c1) = (cell_of(lo, self.cell), cell_of(hi, self.cell));
        let corner = |x: i64, y: i64, z: i64| Point3::new(x as f64, y as f64, z as f64) * self.cell;
        for x in c0.0..=c1.0 {
            for y in c0.1..=c1.1 {
                for z in c0.2..=c1.2 {
                    let Some(ids) = self.cells.get(&(x, y, z)) else {
                        continue;
                    };
                    if !keep(&corner(x, y, z), &corner(x + 1, y + 1, z + 1)) {
                        continue;
                    }
                    for &i in ids {
                        let p = &self.points[i as usize];
                        if in_box(p, lo, hi) {
                            f(i as usize, p)?;
                        }
                    }
                }
            }
        }
        ControlFlow::Continue(())
    }

    /// Calls `f(index, point)` for every point inside the axis-aligned box `[lo, hi]`
    /// (boundary included).
    pub fn for_each_in_box(
        &self,
        lo: &Point3<f64>,
        hi: &Point3<f64>,
        mut f: impl FnMut(usize, &Point3<f64>),
    ) {
        let _ = self.try_for_each_in_box::<()>(lo, hi, |i, p| {
            f(i, p);
            ControlFlow::Continue(())
        });
    }

    /// Indices of the points within `radius` of `q`, ascending.
    pub fn within(&self, q: &Point3<f64>, radius: f64) -> Vec<usize> {
        let mut out = Vec::new();
        self.for_each_within(q, radius, |i, _| out.push(i));
        out.sort_unstable();
        out
    }

    /// Distance from `q` to the nearest indexed point within `max_radius`, if any.
    pub fn nearest_distance(&self, q: &Point3<f64>, max_radius: f64) -> Option<f64> {
        let mut best = f64::INFINITY;
        self.for_each_within(q, max_radius, |_, p| best = best.min((p - q).norm()));
        best.is_finite().then_some(best)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn floor_i64_is_floor_as_i64() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let edges = [
            0.0,
            -0.0,
            0.5,
            -0.5,
            1.0,
            -1.0,
            -1.0 + 1e-16,
            1.0 - 1e-16,
            2.5e-300,
            -2.5e-300,
            4.5e15,
            -4.5e15,
            9.3e18,
            -9.3e18,
            1e300,
            -1e300,
            f64::MAX,
            f64::MIN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
            f64::EPSILON,
            -f64::EPSILON,
        ];
        let random = (0..100_000).map(|i| {
            let scale = [1e-3, 1.0, 1e3, 1e9][i % 4];
            rng.random_range(-1.0..1.0) * scale
        });
        for x in edges.into_iter().chain(random) {
            assert_eq!(floor_i64(x), x.floor() as i64, "{x:e}");
        }
    }

    #[test]
    fn downsample_averages_per_voxel() {
        let pts = vec![
            Point3::new(0.001, 0.001, 0.001),
            Point3::new(0.003, 0.003, 0.003),
            Point3::new(0.011, 0.0, 0.0),
        ];
        let d = voxel_downsample(&pts, 0.01);
        assert_eq!(d.len(), 2);
        assert!((d[0] - Point3::new(0.002, 0.002, 0.002)).norm() < 1e-12);
        assert_eq!(voxel_representatives(&pts, 0.01), vec![0, 2]);
    }

    #[test]
    fn open3d_grid_starts_half_a_voxel_below_the_minimum() {
        // min x = 0.001: cells start at -0.004, so 0.0059 and 0.0061 fall on either
        // side of the boundary at 0.006 (on the origin-aligned grid both share [0, 0.01))
        let pts = vec![
            Point3::new(0.001, 0.0, 0.0),
            Point3::new(0.0059, 0.0, 0.0),
            Point3::new(0.0061, 0.0, 0.0),
        ];
        let d = voxel_downsample_open3d(&pts, 0.01);
        assert_eq!(d.len(), 2);
        assert!((d[0].x - 0.00345).abs() < 1e-12, "{d:?}");
        assert!((d[1].x - 0.0061).abs() < 1e-12, "{d:?}");
        assert_eq!(voxel_downsample(&pts, 0.01).len(), 1);
        assert!(voxel_downsample_open3d(&[], 0.01).is_empty());
    }

    #[test]
    fn radius_queries_match_brute_force() {
        let pts: Vec<Point3<f64>> = (0..500)
            .map(|i| {
                let t = i as f64 * 0.37;
                Point3::new(t.sin() * 0.1, (t * 1.3).cos() * 0.1, (t * 0.7).sin() * 0.1)
            })
            .collect();
        let h = SpatialHash::new(pts.clone(), 0.02);
        let q = Point3::new(0.01, -0.02, 0.03);
        let brute: Vec<usize> = (0..pts.len())
            .filter(|&i| (pts[i] - q).norm() <= 0.05)
            .collect();
        assert_eq!(h.within(&q, 0.05), brute);
        assert!(
            h.nearest_distance(&Point3::new(5.0, 5.0, 5.0), 0.1)
                .is_none()
        );
    }

    #[test]
    fn box_queries_match_brute_force_and_stop_when_told() {
        let pts: Vec<Point3<f64>> = (0..800)
            .map(|i| {
                let t = i as f64 * 0.23;
                Point3::new(t.sin() * 0.1, (t * 1.7).cos() * 0.1, (t * 0.3).sin() * 0.1)
            })
            .collect();
        let h = SpatialHash::new(pts.clone(), 0.03);
        // boxes smaller and larger than a cell, one straddling the origin's cell edges
        for (lo, hi) in [
            (
                Point3::new(-0.02, -0.05, -0.01),
                Point3::new(0.04, 0.01, 0.06),
            ),
            (
                Point3::new(0.001, 0.001, 0.001),
                Point3::new(0.009, 0.2, 0.2),
            ),
            (Point3::new(-1.0, -1.0, -1.0), Point3::new(1.0, 1.0, 1.0)),
        ] {
            let mut got = Vec::new();
            h.for_each_in_box(&lo, &hi, |i, _| got.push(i));
            got.sort_unstable();
            let brute: Vec<usize> = (0..pts.len())
                .filter(|&i| in_box(&pts[i], &lo, &hi))
                .collect();
            assert!(!brute.is_empty());
            assert_eq!(got, brute);
            let mut seen = 0;
            let r = h.try_for_each_in_box(&lo, &hi, |i, _| {
                seen += 1;
                if seen == 3 {
                    ControlFlow::Break(i)
                } else {
                    ControlFlow::Continue(())
                }
            });
            if brute.len() >= 3 {
                assert!(matches!(r, ControlFlow::Break(i) if brute.contains(&i)));
                assert_eq!(seen, 3);
            } else {
                assert_eq!(r, ControlFlow::Continue(()));
                assert_eq!(seen, brute.len());
            }
        }
    }
}
