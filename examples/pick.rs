//! The end-to-end demo: a person's cue → the target → TOGNet grasps → a planned motion →
//! the pick executed in DART.
//!
//! A seeded cluttered scene of library models is dropped and settled in DART; the arm
//! moves to its observation pose, where the wrist-mounted RGB-D camera looks down at the
//! table from 0.55 m (`--camera scene`: a seeded free camera instead); the cue locates
//! the target (a click on the chosen object's visible centre by default, `--click U,V`, `--say "the red box"`, or `--point`:
//! a rendered hand points at the target and MediaPipe Hands reads it); TOGNet (the
//! shipped weights) detects grasps on it; `QpPlanner` plans the pick for the UR5e +
//! 2F-85 at the table's edge; DART executes it (servoed arm, force-limited fingers) and
//! says whether the target was lifted 10 cm and held for 1 s.
//!
//! ```sh
//! cargo run --release --example pick
//! cargo run --release --example pick -- --seed 3 --say "the red box"
//! cargo run --release --example pick -- --seed 3 --target 2 --detector antipodal
//! ```
//!
//! Writes `out/pick/overlay.png` (the target and its grasps, the executed one thickest),
//! `episode.mcap` (the observation, the grasps, the robot and objects moving over the
//! pick, for Foxglove: see `tog_sim::record`) and `summary.json` (`{"seed","split","cue",
//! "camera","target_id","target","detector","n_grasps","plan","rejections":[{"grasp",
//! "class","reason"}],"outcome","target_lift_m","held","finger_force_n",
//! "finger_touch_deg":{FINGER: DEG},"ms":{…}}`; `finger_touch_deg`: how far each finger's
//! first push on the target pointed off its closing axis), and prints it; when
//! no grasp could be planned it also prints why the planner turned each one down.

mod common;

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Parser;
use tog::core::io::{OverlayStyle, draw_grasps, write_png};
use tog::core::tognet::TogNetDetector;
use tog::core::{
    AntipodalDetector, CameraIntrinsics, GraspDetector, GraspSet, GripperModel, RgbdFrame,
};
use tog::guidance::{Cue, Guidance};
use tog::planning::{
    ParryChecker, PlanOutcome, PlanRequest, Planner, PlannerConfig, PlanningScene, QpPlanner,
    RobotModel, RobotState, UR5E_2F85_URDF,
};
use tog::plugins::{
    ClickGuidance, LanguageGuidance, MediaPipeConfig, MediaPipeHands, PointingConfig,
    PointingGuidance,
};
use tog::sim::{
    ClutterParams, EpisodeRecording, ObservationView, PickParams, PointingHand, SensorModel, Split,
    ViewParams, WristCamera, execute_plan, generate_settled, record_episode, render,
    render_with_hand, robot_base_pose, sample_camera_pose, visible_center,
};

/// The UR5e's ready pose (elbow up, tool down over the table's centre).
const HOME: [f64; 7] = tog::planning::UR5E_READY;

#[derive(Parser, Debug)]
#[command(about = "Cue → target → TOGNet grasps → plan → pick in DART")]
struct Args {
    /// Scene seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Object split: seen, similar or novel.
    #[arg(long, default_value = "seen")]
    split: String,
    /// The object to pick (for the default click and for `--point`); default: the most
    /// visible one.
    #[arg(long)]
    target: Option<u16>,
    /// Click at `U,V` instead.
    #[arg(long, value_parser = parse_click, conflicts_with_all = ["say", "point"])]
    click: Option<(f64, f64)>,
    /// Say which object, e.g. "the red box".
    #[arg(long, conflicts_with = "point")]
    say: Option<String>,
    /// Point at the target with a rendered hand (read by MediaPipe Hands).
    #[arg(long)]
    point: bool,
    /// Camera: `wrist` (on the gripper, the arm at its observation pose) or `scene` (a
    /// free camera at the scene seed's pose, the arm at its ready pose).
    #[arg(long, default_value = "wrist")]
    camera: String,
    /// Grasp detector: tognet or antipodal.
    #[arg(long, default_value = "tognet")]
    detector: String,
    /// Output folder.
    #[arg(long, default_value = "out/pick")]
    out: PathBuf,
}

fn parse_click(s: &str) -> Result<(f64, f64), String> {
    let (u, v) = s.split_once(',').ok_or("expected U,V")?;
    let u = u.trim().parse::<f64>().map_err(|e| format!("U: {e}"))?;
    let v = v.trim().parse::<f64>().map_err(|e| format!("V: {e}"))?;
    Ok((u, v))
}

fn split_of(name: &str) -> Result<Split> {
    Ok(match name {
        "seen" => Split::Seen,
        "similar" => Split::Similar,
        "novel" => Split::Novel,
        other => bail!("--split must be seen, similar or novel, not {other:?}"),
    })
}

fn main() -> Result<()> {
    common::init_tracing();
    let args = Args::parse();
    let mut ms = serde_json::Map::new();
    let mut lap = {
        let mut t = Instant::now();
        move |name: &str, ms: &mut serde_json::Map<String, serde_json::Value>| {
            let now = Instant::now();
            ms.insert(
                name.into(),
                serde_json::json!(((now - t).as_secs_f64() * 1e4).round() / 10.0),
            );
            t = now;
        }
    };

    // the scene, settled in DART, seen by the camera
    let params = ClutterParams {
        split: split_of(&args.split)?,
        ..ClutterParams::default()
    };
    let (scene, _) = generate_settled(args.seed, &params)?;
    lap("settle", &mut ms);
    let robot = RobotModel::ur5e_2f85();
    let wrist = WristCamera::default();
    let (intrinsics, camera, start) = match args.camera.as_str() {
        "wrist" => {
            let q =
                wrist.observation_pose(&robot, &robot_base_pose(), &ObservationView::default())?;
            let pose = wrist.pose(&robot, &q, &robot_base_pose())?;
            (wrist.intrinsics, pose, q)
        }
        "scene" => (
            CameraIntrinsics::d435_640x480(),
            sample_camera_pose(args.seed, &ViewParams::default())?,
            HOME.to_vec(),
        ),
        other => bail!("--camera must be wrist or scene, not {other:?}"),
    };
    let world_to_base = robot_base_pose().inverse();
    let camera_to_base = world_to_base * camera;
    let clean = render(&scene, &intrinsics, &camera)?;
    let sensor = SensorModel::default();
    let pick_target = match args.target {
        Some(id) => {
            if scene.object(id).is_none() {
                bail!("scene {} has objects 0..{}", args.seed, scene.objects.len());
            }
            id
        }
        None => scene
            .objects
            .iter()
            .filter_map(|o| visible_center(&clean.labels, o.id).map(|(_, n)| (o.id, n)))
            .max_by_key(|(_, n)| *n)
            .map(|(id, _)| id)
            .context("no object is visible from this camera")?,
    };

    // the cue
    let (frame, cue_text, target) = if args.point {
        let aim = scene.object(pick_target).context("target")?.top_center()?;
        let hand = (0..16)
            .filter_map(|k| {
                PointingHand::for_view(
                    aim,
                    &camera,
                    &intrinsics,
                    &Default::default(),
                    args.seed * 16 + k,
                )
            })
            .find(|h| matches!(h.intersects_scene(&scene), Ok(false)))
            .context("no hand placement points at the target without touching the scene")?;
        let with_hand = render_with_hand(&scene, &intrinsics, &camera, Some(&hand))?;
        let frame: RgbdFrame = sensor
            .apply(&with_hand.frame, args.seed)?
            .with_camera_to_base(camera_to_base);
        let hands = MediaPipeHands::new(MediaPipeConfig::for_tabletop())?;
        let plugin = PointingGuidance::new(PointingConfig::default(), Arc::new(hands))?;
        let target = plugin.locate(&frame, &Cue::Gesture)?;
        (frame, "pointing gesture".to_string(), target)
    } else {
        let frame = sensor
            .apply(&clean.frame, args.seed)?
            .with_camera_to_base(camera_to_base);
        match &args.say {
            Some(text) => {
                let target =
                    LanguageGuidance::default().locate(&frame, &Cue::text(text.clone()))?;
                (frame, format!("say {text:?}"), target)
            }
            None => {
                let (u, v) = match args.click {
                    Some(c) => c,
                    None => {
                        let ((u, v), _) = visible_center(&clean.labels, pick_target)
                            .context("the target is not visible")?;
                        (f64::from(u), f64::from(v))
                    }
                };
                let target = ClickGuidance::default().locate(&frame, &Cue::pixel(u, v))?;
                (frame, format!("click ({u:.0}, {v:.0})"), target)
            }
        }
    };
    lap("guidance", &mut ms);
    // the object the guidance chose: the ground-truth label under most of its mask
    let chosen = {
        let mut counts = std::collections::BTreeMap::new();
        for (u, v) in target.mask.pixels() {
            if let Some(l) = clean.labels.get(u, v).filter(|l| *l > 0) {
                *counts.entry(l - 1).or_insert(0usize) += 1;
            }
        }
        counts.into_iter().max_by_key(|(_, n)| *n).map(|(id, _)| id)
    };
    let Some(target_id) = chosen else {
        bail!("the {cue_text} located no object (its mask covers only the table)");
    };
    let object = scene.object(target_id).context("target")?;

    // grasps
    let grasps: GraspSet = match args.detector.as_str() {
        "tognet" => TogNetDetector::pretrained()?.detect(&frame, &target)?,
        "antipodal" => AntipodalDetector::default().detect(&frame, &target)?,
        other => bail!("--detector must be tognet or antipodal, not {other:?}"),
    };
    lap("detect", &mut ms);

    // plan: lift 15 cm, the success line is 10 cm
    let planner = QpPlanner::new(
        robot.clone(),
        PlannerConfig {
            lift_height: 0.15,
            ..PlannerConfig::default()
        },
        Box::new(ParryChecker),
    )?;
    let planning_scene = PlanningScene::from_frame(
        &frame,
        Some(&target.mask),
        vec![scene.table_obstacle(&world_to_base)],
    )?;
    let plan = planner.plan(&PlanRequest {
        grasps: &grasps,
        camera_to_base: &camera_to_base,
        state: &RobotState::of(planner.robot(), &start),
        scene: &planning_scene,
    })?;
    lap("plan", &mut ms);

    // execute
    let report = if grasps.is_empty() {
        None
    } else {
        Some(execute_plan(
            &scene,
            target_id,
            &plan,
            planner.robot(),
            UR5E_2F85_URDF,
            &robot_base_pose(),
            &PickParams {
                record: true,
                ..PickParams::default()
            },
        )?)
    };
    lap("execute", &mut ms);
    let outcome = match (&report, plan.outcome) {
        (None, _) => "no_grasp".to_string(),
        (Some(r), _) => r.outcome.class().to_string(),
    };

    std::fs::create_dir_all(&args.out)?;
    let executed = match plan.outcome {
        PlanOutcome::Planned { grasp_index } => Some(grasp_index),
        _ => None,
    };
    let chosen_grasp: GraspSet = executed
        .and_then(|i| grasps.as_slice().get(i))
        .into_iter()
        .copied()
        .collect();
    let overlay = draw_grasps(
        frame.rgb(),
        &intrinsics,
        &grasps,
        Some(&target.mask),
        &OverlayStyle::default(),
    );
    let overlay = draw_grasps(
        &overlay,
        &intrinsics,
        &chosen_grasp,
        None,
        &OverlayStyle {
            thickness: 3,
            ..OverlayStyle::default()
        },
    );
    write_png(&args.out.join("overlay.png"), &overlay)?;
    record_episode(
        args.out.join("episode.mcap"),
        &EpisodeRecording {
            scene: &scene,
            frame: &frame,
            target_mask: Some(&target.mask),
            grasps: &grasps,
            executed,
            gripper: GripperModel::robotiq_2f85(),
            robot: &robot,
            base: robot_base_pose(),
            wrist_camera: (args.camera == "wrist").then_some(&wrist),
            start: &start,
            report: report.as_ref(),
            metadata: [
                ("seed".to_owned(), args.seed.to_string()),
                ("cue".to_owned(), cue_text.clone()),
                ("detector".to_owned(), args.detector.clone()),
                ("camera".to_owned(), args.camera.clone()),
            ]
            .into(),
        },
    )?;
    lap("record", &mut ms);
    let summary = serde_json::json!({
        "seed": args.seed,
        "split": args.split,
        "cue": cue_text,
        "camera": args.camera,
        "target_id": target_id,
        "target": format!("{} {}", object.color_name, object.category),
        "intended_id": pick_target,
        "detector": args.detector,
        "n_grasps": grasps.len(),
        "plan": format!("{:?}", plan.outcome),
        "rejections": plan
            .rejections
            .iter()
            .map(|r| serde_json::json!({
                "grasp": r.grasp_index,
                "class": r.reason.class(),
                "reason": format!("{:?}", r.reason),
            }))
            .collect::<Vec<_>>(),
        "outcome": outcome,
        "target_lift_m": report.as_ref().map(|r| (r.target_lift * 1e4).round() / 1e4),
        "held": report.as_ref().map(|r| r.held.clone()),
        "finger_force_n": report.as_ref().map(|r| r.finger_force),
        // how far each finger's first push on the target pointed off its closing axis
        "finger_touch_deg": report.as_ref().map(|r| {
            r.finger_touches
                .iter()
                .map(|(link, t)| (link.clone(), (t.angle_deg * 10.0).round() / 10.0))
                .collect::<std::collections::BTreeMap<_, _>>()
        }),
        "ms": ms,
    });
    std::fs::write(
        args.out.join("summary.json"),
        serde_json::to_string_pretty(&summary)?,
    )?;
    println!(
        "scene {} ({}, {} objects): {} → object {target_id} ({} {}); {} {} grasps; {:?}; {}",
        args.seed,
        args.split,
        scene.objects.len(),
        cue_text,
        object.color_name,
        object.category,
        args.detector,
        grasps.len(),
        plan.outcome,
        match &report {
            Some(r) => format!(
                "in DART: {} (target rose {:.1} cm, held by the fingers: {})",
                r.outcome.class(),
                r.target_lift * 100.0,
                r.held.contains(&target_id)
            ),
            None => "nothing to execute".into(),
        }
    );
    // why the planner turned each grasp down, when none was planned
    if executed.is_none() {
        for r in &plan.rejections {
            println!("  grasp {} rejected: {:?}", r.grasp_index, r.reason);
        }
    }
    println!(
        "wrote {}/{{overlay.png, episode.mcap, summary.json}}",
        args.out.display()
    );
    println!("{summary}");
    Ok(())
}
