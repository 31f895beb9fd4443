//! dex-net's force-closure test as graspnetAPI's evaluation runs it, step for step: the
//! jaws close on the model's SDF (`ParallelJawPtGrasp3D.close_fingers`), each contact is
//! the quadratic zero crossing of the SDF along its line of action (`find_contact`,
//! `Sdf3D.find_zero_crossing_quadratic`), its normal the plane fitted to SDF surface
//! samples around it (`Sdf3D.surface_normal`), and the grasp is in force closure at μ
//! when the line between the contacts lies inside both friction cones
//! (`PointGraspMetrics3D.force_closure`).
//!
//! Arithmetic follows the Python where it can move a decision: points pass through
//! float32 on their way into and out of grid coordinates (`astype(np.float32)` in
//! `transform_pt_obj_to_grid` / `transform_pt_grid_to_obj`), the trilinear interpolation
//! snaps and weights corners like `Sdf3D._signed_distance`, and the roots of the fitted
//! quadratic are taken in `np.roots`' order (larger magnitude first, the last root in
//! `[0, 10]` wins). One departure: outside the grid dex-net estimates the distance from
//! 1000 surface voxels drawn with numpy's global RNG; here it is the distance to the
//! nearest of all surface voxels. Such points lie at least the grid's padding (1.5 cm)
//! from the surface, so neither value is ever "on the surface" and no contact depends on
//! which is used.

use nalgebra::{Matrix3, Vector3};
use tog_core::io::model::SdfGrid;

/// The friction coefficients graspnetAPI tests, from the largest down
/// (`fc_list` in `eval_grasp`).
pub const FC_LIST: [f64; 6] = [1.2, 1.0, 0.8, 0.6, 0.4, 0.2];

/// A contact found by closing a jaw: its point and (unoriented) surface normal, object
/// frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DexContact {
    /// Contact point, metres.
    pub point: Vector3<f64>,
    /// Surface normal, unit length in grid units (its sign is not meaningful).
    pub normal: Vector3<f64>,
}

/// An SDF grid with dex-net's lookups.
#[derive(Clone, Debug)]
pub struct DexSdf {
    grid: SdfGrid,
    inv_res: f64,
    neg_origin_scaled: Vector3<f64>,
    surface_thresh: f64,
    surface: Vec<[usize; 3]>,
}

fn f32_round(v: &Vector3<f64>) -> Vector3<f64> {
    v.map(|x| f64::from(x as f32))
}

impl DexSdf {
    /// Wraps a grid read from `textured.sdf`.
    pub fn new(grid: SdfGrid) -> Self {
        let inv_res = 1.0 / grid.resolution;
        let surface_thresh = grid.resolution * std::f64::consts::SQRT_2 / 2.0;
        let [nx, ny, nz] = grid.dims;
        let mut surface = Vec::new();
        for i in 0..nx {
            for j in 0..ny {
                for k in 0..nz {
                    if grid.at(i, j, k).abs() < surface_thresh {
                        surface.push([i, j, k]);
                    }
                }
            }
        }
        Self {
            neg_origin_scaled: -inv_res * grid.origin,
            inv_res,
            surface_thresh,
            surface,
            grid,
        }
    }

    /// The grid.
    pub fn grid(&self) -> &SdfGrid {
        &self.grid
    }

    /// Object frame (metres) → grid coordinates, through float32 as dex-net does.
    pub fn obj_to_grid(&self, x: &Vector3<f64>) -> Vector3<f64> {
        self.inv_res * f32_round(x) + self.neg_origin_scaled
    }

    /// Grid coordinates → object frame (metres), through float32 as dex-net does.
    pub fn grid_to_obj(&self, g: &Vector3<f64>) -> Vector3<f64> {
        self.grid.resolution * f32_round(g) + self.grid.origin
    }

    fn out_of_bounds(&self, c: &Vector3<f64>) -> bool {
        (0..3).any(|a| c[a] < 0.0 || c[a] >= self.grid.dims[a] as f64)
    }

    /// The interpolated signed distance at grid coordinates `c` (`Sdf3D.__getitem__`).
    pub fn value(&self, c: &Vector3<f64>) -> f64 {
        if self.out_of_bounds(c) {
            let obj = self.grid_to_obj(c);
            return self
                .surface
                .iter()
                .map(|s| {
                    let sv = Vector3::new(s[0] as f64, s[1] as f64, s[2] as f64);
                    (self.grid_to_obj(&sv) - obj).norm() + self.grid.at(s[0], s[1], s[2])
                })
                .min_by(f64::total_cmp)
                .unwrap_or(f64::INFINITY);
        }
        let dims = self.grid.dims;
        let buf: [f64; 3] = std::array::from_fn(|a| c[a].clamp(0.0, (dims[a] - 1) as f64));
        let lo: [f64; 3] = buf.map(f64::floor);
        // corner order of dex-net's points_buf_ (min/max per axis)
        const CORNERS: [[bool; 3]; 8] = [
            [false, false, false],
            [true, false, false],
            [false, true, false],
            [false, false, true],
            [true, true, false],
            [false, true, true],
            [true, false, true],
            [true, true, true],
        ];
        let mut sd = 0.0;
        for corner in CORNERS {
            let p: [f64; 3] = std::array::from_fn(|a| lo[a] + if corner[a] { 1.0 } else { 0.0 });
            let outside = (0..3).any(|a| p[a] < 0.0 || p[a] >= dims[a] as f64);
            let v = if outside {
                0.0
            } else {
                self.grid.at(p[0] as usize, p[1] as usize, p[2] as usize)
            };
            let w = (1.0 - (p[0] - buf[0]).abs())
                * (1.0 - (p[1] - buf[1]).abs())
                * (1.0 - (p[2] - buf[2]).abs());
            sd += w * v;
        }
        sd
    }

    /// `(|sdf| < res·√2/2, sdf)` at grid coordinates `c`.
    pub fn on_surface(&self, c: &Vector3<f64>) -> (bool, f64) {
        let v = self.value(c);
        (v.abs() < self.surface_thresh, v)
    }

    /// `Sdf3D.surface_normal` (delta 1.5 grid cells): the normal of the plane through
    /// the surface samples on a 3×3×3 stencil of radius 1.5 around `c`; `None` off the
    /// surface.
    pub fn surface_normal(&self, c: &Vector3<f64>) -> Option<Vector3<f64>> {
        const DELTA: f64 = 1.5;
        if !self.on_surface(c).0 {
            return None;
        }
        let mut pts: Vec<Vector3<f64>> = Vec::with_capacity(27);
        for dx in [-DELTA, 0.0, DELTA] {
            for dy in [-DELTA, 0.0, DELTA] {
                for dz in [-DELTA, 0.0, DELTA] {
                    let mut d = Vector3::new(dx, dy, dz);
                    if dx != 0.0 || dy != 0.0 || dz != 0.0 {
                        d = DELTA * d / d.norm();
                    }
                    let q = c + d;
                    if self.on_surface(&q).0 {
                        pts.push(q);
                    }
                }
            }
        }
        let mean = pts.iter().sum::<Vector3<f64>>() / pts.len() as f64;
        let mut scatter = Matrix3::zeros();
        for p in &pts {
            let a = p - mean;
            scatter += a * a.transpose();
        }
        // U[:, 2] of svd(Aᵀ) = the eigenvector of AᵀA with the smallest eigenvalue
        let eig = scatter.symmetric_eigen();
        let i = eig.eigenvalues.imin();
        Some(eig.eigenvectors.column(i).into_owned())
    }

    /// `find_contact` on a line of action given in grid coordinates.
    fn find_contact(&self, line: &[Vector3<f64>]) -> Option<DexContact> {
        let n = line.len();
        let mut found = false;
        let mut pt_zc = None;
        let (mut sdf_here, mut sdf_before) = (0.0, 0.0);
        let mut pt_before: Option<usize> = None;
        let mut pt: Option<usize> = None;
        let mut i = 0;
        while i < n && !found {
            let pt_before_before = pt_before;
            pt_before = pt;
            let sdf_before_before = sdf_before;
            sdf_before = sdf_here;
            pt = Some(i);
            let (on, v) = self.on_surface(&line[i]);
            sdf_here = v;
            if on {
                found = true;
                if i == 0 {
                    let sdf_after = self.value(&line[1]);
                    let sdf_after_after = self.value(&line[2]);
                    pt_zc = zero_crossing_quadratic(
                        &line[0],
                        sdf_here,
                        &line[1],
                        sdf_after,
                        &line[2],
                        sdf_after_after,
                    );
                    if pt_zc.is_none() || sdf_after.abs() < sdf_here.abs() {
                        found = false;
                    }
                } else if i == n - 1 {
                    let (Some(bb), Some(b)) = (pt_before_before, pt_before) else {
                        return None;
                    };
                    pt_zc = zero_crossing_quadratic(
                        &line[bb],
                        sdf_before_before,
                        &line[b],
                        sdf_before,
                        &line[i],
                        sdf_here,
                    );
                    if pt_zc.is_none() {
                        found = false;
                    }
                } else {
                    let b = pt_before?;
                    let sdf_after = self.value(&line[i + 1]);
                    pt_zc = zero_crossing_quadratic(
                        &line[b],
                        sdf_before,
                        &line[i],
                        sdf_here,
                        &line[i + 1],
                        sdf_after,
                    );
                    if pt_zc.is_none() || sdf_after.abs() < sdf_here.abs() {
                        found = false;
                    }
                }
            }
            i += 1;
        }
        if !found {
            return None;
        }
        let point = self.grid_to_obj(&pt_zc?);
        // Contact3D._compute_normal: back to the grid, must be on the surface there
        let normal = self.surface_normal(&self.obj_to_grid(&point))?;
        Some(DexContact { point, normal })
    }

    /// `ParallelJawPtGrasp3D.close_fingers` (no approach check, closing width 0): both
    /// jaws start `width / 2` from `center` along ±`axis` (object frame) and close
    /// towards it; `None` unless both find a contact.
    pub fn close_fingers(
        &self,
        center: &Vector3<f64>,
        axis: &Vector3<f64>,
        width: f64,
    ) -> Option<(DexContact, DexContact)> {
        let axis = axis / axis.norm();
        // (a zero width is always "empty" in the collision check before this)
        if width.is_nan() || width <= 0.0 || !axis.iter().all(|v| v.is_finite()) {
            return None;
        }
        let width_grid = self.inv_res * width;
        let num = (((2.0 * width_grid) / 2.0) as usize).max(3);
        let half = width / 2.0;
        let stop = width / 2.0 - 0.0 / 2.0;
        let step = stop / (num - 1) as f64;
        let line = |g: Vector3<f64>, dir: Vector3<f64>| -> Vec<Vector3<f64>> {
            (0..num)
                .map(|i| {
                    let t = if i == num - 1 { stop } else { i as f64 * step };
                    self.obj_to_grid(&(g + t * dir))
                })
                .collect()
        };
        let g1 = center - half * axis;
        let g2 = center + half * axis;
        let c1 = self.find_contact(&line(g1, axis))?;
        let c2 = self.find_contact(&line(g2, -axis))?;
        Some((c1, c2))
    }
}

/// `Sdf3D.find_zero_crossing_quadratic` (eps 1): fits `a t² + b t + c` through three
/// samples along a line (t in grid units from `x1`) and returns the zero crossing, or
/// `None` when the fit is (nearly) linear or the crossing is farther than one unit.
pub fn zero_crossing_quadratic(
    x1: &Vector3<f64>,
    y1: f64,
    x2: &Vector3<f64>,
    y2: f64,
    x3: &Vector3<f64>,
    y3: f64,
) -> Option<Vector3<f64>> {
    let d = x2 - x1;
    let v = d / d.norm();
    let k = (0..3).find(|&a| v[a] != 0.0)?;
    let t2 = d[k] / v[k];
    let t3 = (x3 - x1)[k] / v[k];
    let det = t2 * t2 * t3 - t2 * t3 * t3;
    if det == 0.0 || !det.is_finite() {
        return None;
    }
    let c = y1;
    let (r2, r3) = (y2 - c, y3 - c);
    let a = (r2 * t3 - r3 * t2) / det;
    let b = (t2 * t2 * r3 - t3 * t3 * r2) / det;
    // real roots in np.roots' order: larger magnitude first; the last one in [0, 10] wins
    let mut t_zc = None;
    if a != 0.0 {
        let disc = b * b - 4.0 * a * c;
        if disc >= 0.0 {
            let q = -0.5 * (b + b.signum() * disc.sqrt());
            let (r1, r2) = if q == 0.0 { (0.0, 0.0) } else { (q / a, c / q) };
            let (big, small) = if r1.abs() >= r2.abs() {
                (r1, r2)
            } else {
                (r2, r1)
            };
            for r in [big, small] {
                if (0.0..=10.0).contains(&r) {
                    t_zc = Some(r);
                }
            }
        }
    }
    if a.abs() < 1e-10 {
        return None;
    }
    let t = t_zc.unwrap_or(-b / (2.0 * a));
    if !(-1.0..=1.0).contains(&t) {
        return None;
    }
    Some(x1 + t * v)
}

/// `PointGraspMetrics3D.force_closure` with `use_abs_value`: both contacts see the other
/// inside their friction cone of half-angle `atan μ`.
pub fn force_closure(c1: &DexContact, c2: &DexContact, mu: f64) -> bool {
    if c1.point == c2.point {
        return false;
    }
    for (n, p, other) in [
        (-c1.normal, c1.point, c2.point),
        (-c2.normal, c2.point, c1.point),
    ] {
        let diff = other - p;
        let proj = n.dot(&diff).abs() / n.norm();
        let alpha = (proj / diff.norm()).acos();
        // NaN (proj a hair above |diff|) passes, as in numpy
        if alpha > mu.atan() {
            return false;
        }
    }
    true
}

/// `get_grasp_score`: the smallest μ of [`FC_LIST`] at which the contacts are in force
/// closure (walking down from 1.2 and stopping at the first failure), or −1 when there
/// are no contacts or no closure at μ = 1.2.
pub fn grasp_quality(contacts: Option<&(DexContact, DexContact)>) -> f64 {
    let Some((c1, c2)) = contacts else {
        return -1.0;
    };
    let mut quality = -1.0;
    let mut prev = false;
    for (i, &mu) in FC_LIST.iter().enumerate() {
        let fc = force_closure(c1, c2, mu);
        if prev && !fc {
            return FC_LIST[i - 1];
        }
        if fc && i == FC_LIST.len() - 1 {
            return mu;
        }
        if i == 0 && !fc {
            return quality;
        }
        prev = fc;
        quality = -1.0;
    }
    quality
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A sphere of radius `r` centred in a grid of `n³` points, `sdf + sdf²` as the
    /// dataset writes it.
    fn sphere(r: f64, res: f64, n: usize) -> DexSdf {
        let origin = Vector3::repeat(-(n as f64 - 1.0) * res / 2.0);
        let mut data = Vec::with_capacity(n * n * n);
        for k in 0..n {
            for j in 0..n {
                for i in 0..n {
                    let p = origin + res * Vector3::new(i as f64, j as f64, k as f64);
                    let d = p.norm() - r;
                    data.push(((d + d * d) * 1e6).round() / 1e6);
                }
            }
        }
        DexSdf::new(SdfGrid {
            dims: [n, n, n],
            origin,
            resolution: res,
            data,
        })
    }

    #[test]
    fn grid_round_trip_and_interpolation() {
        let s = sphere(0.02, 0.0015, 41);
        let p = Vector3::new(0.003, -0.004, 0.005);
        let back = s.grid_to_obj(&s.obj_to_grid(&p));
        assert!((back - p).norm() < 1e-8);
        // at a grid point the value is the stored one
        let g = Vector3::new(20.0, 20.0, 20.0);
        assert_eq!(s.value(&g), s.grid().at(20, 20, 20));
        // the centre is 2 cm inside
        assert!((s.value(&g) + 0.02 - 0.0004).abs() < 1e-5);
    }

    #[test]
    fn closing_on_a_sphere_finds_antipodal_contacts() {
        let s = sphere(0.02, 0.0015, 41);
        let (c1, c2) = s
            .close_fingers(&Vector3::zeros(), &Vector3::x(), 0.056)
            .expect("contacts");
        assert!((c1.point.norm() - 0.02).abs() < 5e-4, "{:?}", c1.point);
        assert!((c2.point.norm() - 0.02).abs() < 5e-4, "{:?}", c2.point);
        assert!(c1.point.x < 0.0 && c2.point.x > 0.0);
        // normals radial: closure at the smallest μ
        assert!(c1.normal.normalize().x.abs() > 0.99);
        assert_eq!(grasp_quality(Some(&(c1, c2))), 0.2);
    }

    #[test]
    fn an_off_centre_chord_needs_more_friction() {
        let s = sphere(0.02, 0.0015, 41);
        // a chord 1.4 cm off the centre: contact normals ~44° off the closing line
        let contacts = s.close_fingers(&Vector3::new(0.0, 0.014, 0.0), &Vector3::x(), 0.056);
        let q = grasp_quality(contacts.as_ref());
        assert!((0.8..=1.2).contains(&q), "quality {q}");
        // missing the sphere: no contact, invalid
        let miss = s.close_fingers(&Vector3::new(0.0, 0.025, 0.0), &Vector3::x(), 0.056);
        assert!(miss.is_none());
        assert_eq!(grasp_quality(None), -1.0);
    }

    #[test]
    fn zero_crossing_of_a_quadratic() {
        let x1 = Vector3::new(0.0, 0.0, 0.0);
        let x2 = Vector3::new(0.5, 0.0, 0.0);
        let x3 = Vector3::new(1.0, 0.0, 0.0);
        // y = t² + t − 0.5 crosses at t = 0.366
        let y = |t: f64| t * t + t - 0.5;
        let z = zero_crossing_quadratic(&x1, y(0.0), &x2, y(0.5), &x3, y(1.0)).expect("root");
        assert!((z.x - 0.366_025_403_8).abs() < 1e-9);
        // exactly linear: dex-net refuses (|a| < 1e-10)
        let lin = |t: f64| t - 0.5;
        assert!(zero_crossing_quadratic(&x1, lin(0.0), &x2, lin(0.5), &x3, lin(1.0)).is_none());
    }
}
