//! Reads one view of a scene in the GraspNet-1Billion layout with `tog::core`'s reader
//! and dumps what it found, for comparison with graspnetAPI
//! (`scripts/graspnet/check.py`, run by `scripts/check-graspnet.sh`).
//!
//! ```sh
//! cargo run --release --example graspnet_dump -- --root out/dataset --scene 100 --ann 0 --out /tmp/s100a0
//! ```
//!
//! Writes `PREFIX_grasps.npy`: the grasps of `loadGrasp(sceneId, annId, format='6d',
//! fric_coef_thresh)` as a graspnet `(N, 17)` float64 array in loadGrasp's order, and
//! `PREFIX.json`: object ids, poses from the xml and the meta file, intrinsics from
//! `camK.npy` and the meta file, `factor_depth`, `cls_indexes`, the camera pose,
//! `cam0_wrt_table`, raw depth and RGB sums, label pixel counts and grasps per object.

use std::collections::BTreeMap;
use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Parser;
use tog::core::io::graspnet::GraspNetDataset;
use tog::core::nalgebra::Matrix4;

#[derive(Parser, Debug)]
#[command(about = "Dump one GraspNet-layout view as tog reads it")]
struct Args {
    /// Dataset root.
    #[arg(long)]
    root: PathBuf,
    /// Scene id.
    #[arg(long)]
    scene: u32,
    /// View (annotation) id.
    #[arg(long)]
    ann: usize,
    /// Camera folder.
    #[arg(long, default_value = "realsense")]
    camera: String,
    /// loadGrasp's `fric_coef_thresh`.
    #[arg(long, default_value_t = 0.4)]
    fric: f64,
    /// Output prefix.
    #[arg(long)]
    out: PathBuf,
}

fn rows(m: &Matrix4<f64>) -> Vec<Vec<f64>> {
    (0..4)
        .map(|r| (0..4).map(|c| m[(r, c)]).collect())
        .collect()
}

fn main() -> Result<()> {
    let args = Args::parse();
    let dataset = GraspNetDataset::open(&args.root)?;
    let scene = dataset.scene(args.scene, &args.camera)?;
    let objects = scene.annotation(args.ann)?;
    let meta = scene.meta(args.ann)?;
    let mut labels = BTreeMap::new();
    for &id in &scene.object_ids {
        labels.insert(id, dataset.grasp_labels(id)?);
    }
    let collisions = dataset.collision_labels(args.scene)?;
    let grasps = scene.grasps(args.ann, &labels, &collisions, args.fric)?;
    let grasps_path = PathBuf::from(format!("{}_grasps.npy", args.out.display()));
    grasps
        .write_npy(&grasps_path)
        .with_context(|| format!("writing {}", grasps_path.display()))?;

    let depth_path = args
        .root
        .join("scenes")
        .join(format!("scene_{:04}", args.scene))
        .join(&args.camera)
        .join("depth")
        .join(format!("{:04}.png", args.ann));
    let raw = image::open(&depth_path)
        .with_context(|| format!("reading {}", depth_path.display()))?
        .into_luma16();
    let depth_sum: u64 = raw.as_raw().iter().map(|&d| u64::from(d)).sum();
    let depth_nonzero = raw.as_raw().iter().filter(|&&d| d > 0).count();
    let rgb = scene.rgb(args.ann)?;
    let mut rgb_sum = [0u64; 3];
    for px in rgb.as_bytes().chunks_exact(3) {
        for c in 0..3 {
            rgb_sum[c] += u64::from(px[c]);
        }
    }
    let label = scene.label(args.ann)?;
    let mut label_counts: BTreeMap<String, usize> = BTreeMap::new();
    for &l in label.as_slice() {
        *label_counts.entry(l.to_string()).or_default() += 1;
    }
    let per_object: Vec<usize> = objects
        .iter()
        .map(|o| {
            grasps
                .iter()
                .filter(|g| g.object_id == o.obj_id as i32)
                .count()
        })
        .collect();
    let k = scene.camera_k;
    let mk = meta.intrinsic_matrix;
    let json = serde_json::json!({
        "obj_ids": scene.object_ids,
        "poses": objects.iter().map(|o| rows(&o.pose.to_homogeneous())).collect::<Vec<_>>(),
        "meta_poses": meta.poses.iter().map(rows).collect::<Vec<_>>(),
        "intrinsics": (0..3).map(|r| (0..3).map(|c| k[(r, c)]).collect::<Vec<_>>()).collect::<Vec<_>>(),
        "meta_intrinsics": (0..3).map(|r| (0..3).map(|c| mk[(r, c)]).collect::<Vec<_>>()).collect::<Vec<_>>(),
        "factor_depth": meta.factor_depth,
        "cls_indexes": meta.cls_indexes,
        "camera_pose": rows(&scene.camera_poses[args.ann]),
        "cam0_wrt_table": rows(&scene.cam0_wrt_table),
        "depth_sum": depth_sum,
        "depth_nonzero": depth_nonzero,
        "rgb_sum": rgb_sum,
        "label_counts": label_counts,
        "grasps_per_object": per_object,
        "num_grasps": grasps.len(),
    });
    let json_path = PathBuf::from(format!("{}.json", args.out.display()));
    std::fs::write(&json_path, serde_json::to_string(&json)?)
        .with_context(|| format!("writing {}", json_path.display()))?;
    println!(
        "scene {} ann {}: {} grasps",
        args.scene,
        args.ann,
        grasps.len()
    );
    Ok(())
}
