//! Plan a grasp: click on an object in a rendered scene, detect grasps on it, and plan
//! the UR5e + 2F-85's motion to pick it (QP IK on clarabel, parry collision checks).
//!
//! The robot stands at the table's edge (`tog_sim::robot_base_pose`); the camera's pose
//! in the robot base frame comes from the scene's camera pose. The planner tries the
//! grasps best first and plans the first feasible one: transit to the pre-grasp,
//! straight approach, close, lift 10 cm, retreat. The trajectory's joint positions over
//! time are plotted.
//!
//! ```sh
//! cargo run --release --example plan_grasp -- --seed 7
//! cargo run --release --example plan_grasp -- --seed 7 --target 2 --json
//! ```
//!
//! Writes `out/plan_grasp/trajectory.png` (joints and gripper over time, phases shaded)
//! and `trajectory.csv` (`time,phase,<joint>…,gripper_width`). With `--json` the last
//! line is `{"seed","target_id","n_grasps","outcome","grasp_index","rejections",
//! "duration_s","waypoints","ms_plan"}`.

mod common;

use std::collections::BTreeMap;
use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use clap::Parser;
use image::{Rgb, RgbImage};
use tog::core::{AntipodalDetector, CameraIntrinsics, GraspDetector};
use tog::guidance::{Cue, Guidance};
use tog::planning::{
    JointTrajectory, Phase, PlanOutcome, PlanRequest, Planner, PlanningScene, QpPlanner,
    RejectReason, RobotState,
};
use tog::plugins::ClickGuidance;
use tog::sim::{
    SceneParams, TabletopScene, ViewParams, first_visible, render, robot_base_pose,
    sample_camera_pose, visible_center,
};

/// The UR5e's ready pose (elbow up, tool down over the table's centre).
const HOME: [f64; 7] = tog::planning::UR5E_READY;

#[derive(Parser, Debug)]
#[command(about = "Click an object, detect grasps, plan the pick")]
struct Args {
    /// Scene seed.
    #[arg(long, default_value_t = 7)]
    seed: u64,
    /// Object id to click (at its visible centre); default: the first well visible one.
    #[arg(long)]
    target: Option<u16>,
    /// Print a JSON summary as the last line.
    #[arg(long)]
    json: bool,
    /// Output folder.
    #[arg(long, default_value = "out/plan_grasp")]
    out: PathBuf,
}

/// The phase's name as the CSV and the legend write it (`to-pre-grasp`).
fn phase_name(p: Phase) -> String {
    p.as_str().replace('_', "-")
}

fn reason_name(r: &RejectReason) -> String {
    match r {
        RejectReason::IkFailed { stage, .. } => format!("ik-failed at {stage:?}"),
        RejectReason::Collision { stage, with } => format!(
            "collision at {stage:?} ({})",
            with.split(" near").next().unwrap_or(with)
        ),
        RejectReason::JointLimit { stage, joint } => format!("joint limit at {stage:?} ({joint})"),
        RejectReason::TooWide { .. } => "too wide".into(),
        RejectReason::OutOfReach { .. } => "out of reach".into(),
        _ => "other".into(),
    }
}

/// Joint positions (left axis, rad) and the gripper opening (right axis, mm) over time.
fn plot(traj: &JointTrajectory, path: &std::path::Path) -> Result<()> {
    let (w, h) = (1000u32, 520u32);
    let (l, r, t, b) = (70i64, 930i64, 40i64, 440i64);
    let mut img = RgbImage::from_pixel(w, h, Rgb([255, 255, 255]));
    let end = traj.points.last().map_or(1.0, |p| p.time).max(1e-6);
    let x = |time: f64| l + ((time / end) * (r - l) as f64) as i64;
    // ±3.5 rad, widened to whole radians where an arm joint goes beyond
    let arm = traj.joint_names.len().min(6);
    let (lo, hi) = traj
        .points
        .iter()
        .flat_map(|p| p.positions.iter().take(arm))
        .fold((-3.5f64, 3.5f64), |(lo, hi), &v| {
            (lo.min((v - 0.2).floor()), hi.max((v + 0.2).ceil()))
        });
    let y = |v: f64| b - (((v - lo) / (hi - lo)).clamp(0.0, 1.0) * (b - t) as f64) as i64;
    let yw = |mm: f64| b - ((mm / 90.0).clamp(0.0, 1.0) * (b - t) as f64) as i64;
    // phase bands
    let shades = [
        [235, 242, 250],
        [250, 240, 230],
        [240, 250, 235],
        [250, 235, 245],
        [242, 242, 242],
    ];
    let phases = [
        Phase::ToPreGrasp,
        Phase::Approach,
        Phase::Close,
        Phase::Lift,
        Phase::Retreat,
    ];
    for w2 in traj.points.windows(2) {
        let k = phases.iter().position(|p| *p == w2[1].phase).unwrap_or(4);
        for xx in x(w2[0].time)..=x(w2[1].time) {
            for yy in t..=b {
                img.put_pixel(xx as u32, yy as u32, Rgb(shades[k]));
            }
        }
    }
    let put = |img: &mut RgbImage, px: i64, py: i64, c: [u8; 3]| {
        if px >= 0 && py >= 0 && (px as u32) < w && (py as u32) < h {
            img.put_pixel(px as u32, py as u32, Rgb(c));
        }
    };
    let line = |img: &mut RgbImage, a: (i64, i64), bb: (i64, i64), c: [u8; 3]| {
        let n = (bb.0 - a.0).abs().max((bb.1 - a.1).abs()).max(1);
        for s in 0..=n {
            let px = a.0 + (bb.0 - a.0) * s / n;
            let py = a.1 + (bb.1 - a.1) * s / n;
            put(img, px, py, c);
            put(img, px, py + 1, c);
        }
    };
    // axes and grid
    for v in (lo.ceil() as i64..=hi.floor() as i64).map(|v| v as f64) {
        line(&mut img, (l, y(v)), (r, y(v)), [215, 215, 215]);
        common::draw_text(&mut img, 20, y(v) - 4, &format!("{v:+.0}"), [0, 0, 0], 1);
    }
    for mm in [0.0, 45.0, 85.0] {
        common::draw_text(
            &mut img,
            r + 8,
            yw(mm) - 4,
            &format!("{mm:.0}"),
            [120, 60, 0],
            1,
        );
    }
    line(&mut img, (l, t), (l, b), [0, 0, 0]);
    line(&mut img, (l, b), (r, b), [0, 0, 0]);
    let step = if end > 10.0 { 2.0 } else { 1.0 };
    let mut s = 0.0;
    while s <= end + 1e-9 {
        common::draw_text(&mut img, x(s) - 4, b + 8, &format!("{s:.0}"), [0, 0, 0], 1);
        s += step;
    }
    common::draw_text(
        &mut img,
        l,
        12,
        "JOINT POSITIONS RAD / GRIPPER MM OVER TIME S",
        [0, 0, 0],
        2,
    );
    let colours = [
        [31, 119, 180],
        [255, 127, 14],
        [44, 160, 44],
        [214, 39, 40],
        [148, 103, 189],
        [23, 190, 207],
    ];
    for (j, colour) in colours.iter().enumerate().take(arm) {
        for w2 in traj.points.windows(2) {
            line(
                &mut img,
                (x(w2[0].time), y(w2[0].positions[j])),
                (x(w2[1].time), y(w2[1].positions[j])),
                *colour,
            );
        }
    }
    for w2 in traj.points.windows(2) {
        line(
            &mut img,
            (x(w2[0].time), yw(w2[0].gripper_width * 1e3)),
            (x(w2[1].time), yw(w2[1].gripper_width * 1e3)),
            [120, 60, 0],
        );
    }
    // legend
    let mut lx = l;
    for (j, colour) in colours.iter().enumerate().take(arm) {
        let name = traj.joint_names[j]
            .trim_end_matches("_joint")
            .to_uppercase();
        line(&mut img, (lx, 478), (lx + 20, 478), *colour);
        common::draw_text(&mut img, lx + 24, 474, &name, [0, 0, 0], 1);
        lx += 24 + 6 * name.len() as i64 + 16;
    }
    line(&mut img, (lx, 478), (lx + 20, 478), [120, 60, 0]);
    common::draw_text(&mut img, lx + 24, 474, "GRIPPER MM", [0, 0, 0], 1);
    let mut px = l;
    for (k, p) in phases.iter().enumerate() {
        for xx in px..px + 14 {
            for yy in 496..506 {
                put(&mut img, xx, yy, shades[k]);
            }
        }
        let name = phase_name(*p).to_uppercase();
        common::draw_text(&mut img, px + 18, 498, &name, [0, 0, 0], 1);
        px += 18 + 6 * name.len() as i64 + 20;
    }
    common::save_png(&img, path)
}

fn main() -> Result<()> {
    common::init_tracing();
    let args = Args::parse();
    let scene = TabletopScene::generate(args.seed, &SceneParams::default())?;
    let camera_pose = sample_camera_pose(args.seed, &ViewParams::default())?;
    let intrinsics = CameraIntrinsics::d435_640x480();
    let rendered = render(&scene, &intrinsics, &camera_pose)?;
    let base_to_world = robot_base_pose().inverse();
    let camera_to_base = base_to_world * camera_pose;
    let frame = rendered.frame.clone().with_camera_to_base(camera_to_base);

    let (id, (u, v)) = match args.target {
        Some(id) => (
            id,
            visible_center(&rendered.labels, id)
                .with_context(|| format!("object {id} is not visible from this camera"))?
                .0,
        ),
        None => first_visible(&scene, &rendered.labels, 400)
            .context("no object shows enough pixels to click on")?,
    };
    let target =
        ClickGuidance::default().locate(&frame, &Cue::pixel(f64::from(u), f64::from(v)))?;
    let grasps = AntipodalDetector::default().detect(&frame, &target)?;

    let planning_scene = PlanningScene::from_frame(
        &frame,
        Some(&target.mask),
        vec![scene.table_obstacle(&base_to_world)],
    )?;
    let planner = QpPlanner::ur5e_2f85();
    let state = RobotState::of(planner.robot(), &HOME);
    let t0 = Instant::now();
    let plan = planner.plan(&PlanRequest {
        grasps: &grasps,
        camera_to_base: &camera_to_base,
        state: &state,
        scene: &planning_scene,
    })?;
    let ms_plan = t0.elapsed().as_secs_f64() * 1e3;

    let object = scene.object(id);
    println!(
        "scene {}: clicked ({u}, {v}) on object {id} ({}); {} grasps; the scene cloud has {} points ({} on the target)",
        args.seed,
        object.map_or("?".into(), |o| format!("{} {}", o.color_name, o.category)),
        grasps.len(),
        planning_scene.points.len(),
        planning_scene.target_points.len()
    );
    let mut reasons: BTreeMap<String, usize> = BTreeMap::new();
    for r in &plan.rejections {
        *reasons.entry(reason_name(&r.reason)).or_default() += 1;
    }
    println!(
        "{:?} in {ms_plan:.1} ms; {} rejected: {reasons:?}",
        plan.outcome,
        plan.rejections.len()
    );
    for r in plan.rejections.iter().take(10) {
        println!("  grasp {}: {:?}", r.grasp_index, r.reason);
    }
    let mut duration = 0.0;
    let mut waypoints = 0;
    if let Some(traj) = &plan.trajectory {
        duration = traj.points.last().map_or(0.0, |p| p.time);
        waypoints = traj.points.len();
        let mut by_phase: BTreeMap<String, (f64, f64)> = BTreeMap::new();
        for w in traj.points.windows(2) {
            let e = by_phase
                .entry(phase_name(w[1].phase))
                .or_insert((f64::INFINITY, 0.0));
            e.0 = e.0.min(w[0].time);
            e.1 = e.1.max(w[1].time);
        }
        let spans: Vec<String> = by_phase
            .iter()
            .map(|(k, (a, b))| format!("{k} {:.2} s", b - a))
            .collect();
        println!(
            "trajectory: {waypoints} waypoints over {duration:.2} s ({})",
            spans.join(", ")
        );
        if let (Some(g), Some(goal)) = (&plan.grasp, &plan.tcp_goal) {
            let world = robot_base_pose() * goal;
            println!(
                "grasp: width {:.1} mm, tcp at ({:.3}, {:.3}, {:.3}) m in the world (table) frame",
                g.width * 1e3,
                world.translation.x,
                world.translation.y,
                world.translation.z
            );
        }
        std::fs::create_dir_all(&args.out)?;
        let png = args.out.join("trajectory.png");
        plot(traj, &png)?;
        let mut csv = std::fs::File::create(args.out.join("trajectory.csv"))?;
        writeln!(
            csv,
            "time,phase,{},gripper_width",
            traj.joint_names.join(",")
        )?;
        for p in &traj.points {
            let q: Vec<String> = p.positions.iter().map(|v| format!("{v:.6}")).collect();
            writeln!(
                csv,
                "{:.4},{},{},{:.5}",
                p.time,
                phase_name(p.phase),
                q.join(","),
                p.gripper_width
            )?;
        }
        println!(
            "wrote {}/{{trajectory.png, trajectory.csv}}",
            args.out.display()
        );
    }
    if args.json {
        let grasp_index = match plan.outcome {
            PlanOutcome::Planned { grasp_index } => Some(grasp_index),
            _ => None,
        };
        println!(
            "{}",
            serde_json::json!({
                "seed": args.seed,
                "target_id": id,
                "n_grasps": grasps.len(),
                "outcome": format!("{:?}", plan.outcome),
                "grasp_index": grasp_index,
                "rejections": reasons,
                "duration_s": duration,
                "waypoints": waypoints,
                "ms_plan": (ms_plan * 10.0).round() / 10.0,
            })
        );
    }
    Ok(())
}
