//! Region-centre sampling: farthest-point sampling over a target's 3D points, so the K
//! centres TOGNet crops around spread over the whole visible target.

use nalgebra::Point3;

/// Farthest-point sampling: up to `k` distinct indices into `points`, the first being
/// `start`, each next one the point farthest from those already chosen (ties: lowest
/// index). Empty when `points` is empty or `k == 0`.
pub fn farthest_point_indices(points: &[Point3<f64>], k: usize, start: usize) -> Vec<usize> {
    if points.is_empty() || k == 0 {
        return Vec::new();
    }
    let start = start.min(points.len() - 1);
    let mut chosen = vec![start];
    let mut dist: Vec<f64> = points
        .iter()
        .map(|p| (p - points[start]).norm_squared())
        .collect();
    while chosen.len() < k.min(points.len()) {
        let (next, &d) = dist
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1).then(b.0.cmp(&a.0)))
            .expect("points is not empty");
        if d <= 0.0 {
            break; // only duplicates left
        }
        chosen.push(next);
        for (i, p) in points.iter().enumerate() {
            dist[i] = dist[i].min((p - points[next]).norm_squared());
        }
    }
    chosen
}

/// `k` region centres over `points` by farthest-point sampling, starting from the point
/// nearest `anchor` (a click, a ray hit) or, without one, nearest the points' centroid,
/// so the first centre is the most central or most intended one.
pub fn sample_region_centres(
    points: &[Point3<f64>],
    k: usize,
    anchor: Option<&Point3<f64>>,
) -> Vec<Point3<f64>> {
    if points.is_empty() {
        return Vec::new();
    }
    let centroid = Point3::from(
        points
            .iter()
            .fold(nalgebra::Vector3::zeros(), |a, p| a + p.coords)
            / points.len() as f64,
    );
    let anchor = anchor.copied().unwrap_or(centroid);
    let start = points
        .iter()
        .enumerate()
        .min_by(|a, b| {
            (a.1 - anchor)
                .norm_squared()
                .total_cmp(&(b.1 - anchor).norm_squared())
        })
        .map(|(i, _)| i)
        .expect("points is not empty");
    farthest_point_indices(points, k, start)
        .into_iter()
        .map(|i| points[i])
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn fps_picks_distinct_points_and_spreads_them(
            pts in proptest::collection::vec(proptest::array::uniform3(-0.1f64..0.1), 1..80),
            k in 1usize..20,
        ) {
            let pts: Vec<Point3<f64>> = pts.into_iter().map(Point3::from).collect();
            let idx = farthest_point_indices(&pts, k, 0);
            prop_assert_eq!(idx[0], 0);
            prop_assert!(idx.len() <= k.min(pts.len()));
            let mut sorted = idx.clone();
            sorted.sort_unstable();
            sorted.dedup();
            prop_assert_eq!(sorted.len(), idx.len());
            // the covering radius never grows as centres are added
            let radius = |m: usize| pts.iter().map(|p| idx[..m].iter().map(|&i| (p - pts[i]).norm()).fold(f64::INFINITY, f64::min)).fold(0.0, f64::max);
            for m in 1..idx.len() {
                prop_assert!(radius(m + 1) <= radius(m) + 1e-12);
            }
            // each new centre is at least as far from its predecessors as any point is
            // from the final set (the greedy 2-approximation certificate)
            if idx.len() >= 2 {
                let last = pts[idx[idx.len() - 1]];
                let sep = idx[..idx.len() - 1].iter().map(|&i| (last - pts[i]).norm()).fold(f64::INFINITY, f64::min);
                prop_assert!(radius(idx.len()) <= sep + 1e-12);
            }
        }
    }

    #[test]
    fn region_centres_start_at_the_anchor() {
        let pts: Vec<Point3<f64>> = (0..10)
            .map(|i| Point3::new(i as f64 * 0.01, 0.0, 0.5))
            .collect();
        let c = sample_region_centres(&pts, 3, Some(&Point3::new(0.031, 0.0, 0.5)));
        assert_eq!(c[0], pts[3]);
        assert_eq!(c[1], pts[9]);
        assert_eq!(c[2], pts[0]);
        assert!(sample_region_centres(&[], 3, None).is_empty());
        // duplicates: only one centre for one distinct point
        assert_eq!(
            farthest_point_indices(&[Point3::origin(); 4], 3, 0),
            vec![0]
        );
    }
}
