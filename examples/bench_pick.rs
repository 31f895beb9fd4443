//! The pick benchmark (the paper's Table 3): fixed-seed cluttered scenes, every object the
//! target once from the same settled scene, detect → plan → execute in DART.
//!
//! Scene `k` of the run is seed `--seed + k`, split seen / similar / novel in turn, 4–8
//! library objects dropped and settled in DART; the camera pose is seeded by the scene.
//! Guidance is the ground-truth mask (`--guidance mask`, as the paper) or a click on the
//! target's visible centre (`--guidance click`, the click plugin). Objects showing fewer
//! than `--min-pixels` are not targets (nothing could be asked of them). A failure of DART
//! or Python in one episode is recorded as that episode's `error` and the run goes on.
//!
//! ```sh
//! cargo run --release --example bench_pick -- --scenes 50 --seed 0 --detector tognet --guidance mask
//! cargo run --release --example bench_pick -- --scenes 50 --seed 0 --detector target-antipodal --guidance click --json
//! cargo run --release --example bench_pick -- --scenes 50 --seed 0 --detector tognet --shard 0/2
//! ```
//!
//! Detectors: `tognet` (shipped weights), `target-antipodal`, `scene-antipodal` (+ mask),
//! `contact-graspnet` (+ mask; needs `scripts/setup-cgn.sh`). Prints successes / episodes
//! and the failure classes, writes a bar chart (`--png`), and with `--json` ends with
//! `{"detector","guidance","episodes","successes","success_rate","failures":{CLASS: N},
//! "s_per_episode"}`.

mod common;

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Result, bail};
use clap::Parser;
use image::{Rgb, RgbImage};
use tog::core::tognet::TogNetDetector;
use tog::core::{
    AntipodalConfig, AntipodalDetector, CameraIntrinsics, GraspDetector, GraspSet, Target,
};
use tog::guidance::{Cue, Guidance, MaskGuidance};
use tog::planning::{
    ParryChecker, PlanRequest, Planner, PlannerConfig, PlanningScene, QpPlanner, RobotModel,
    RobotState, UR5E_2F85_URDF,
};
use tog::plugins::ClickGuidance;
use tog::sim::{
    ClutterParams, PickParams, SceneMasked, SensorModel, Split, TabletopScene, ViewParams,
    execute_plan, generate_settled, render, robot_base_pose, sample_camera_pose, visible_center,
};

const HOME: [f64; 7] = tog::planning::UR5E_READY;
const SPLITS: [Split; 3] = [Split::Seen, Split::Similar, Split::Novel];

#[derive(Parser, Debug)]
#[command(about = "Pick success in DART per detector (the paper's Table 3)")]
struct Args {
    /// Number of scenes.
    #[arg(long, default_value_t = 50)]
    scenes: usize,
    /// Seed of the first scene.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// tognet, target-antipodal, scene-antipodal or contact-graspnet.
    #[arg(long, default_value = "tognet")]
    detector: String,
    /// mask (ground truth) or click.
    #[arg(long, default_value = "mask")]
    guidance: String,
    /// Objects with fewer visible pixels are not targets.
    #[arg(long, default_value_t = 200)]
    min_pixels: usize,
    /// Run scene k only when k % n == i (`i/n`).
    #[arg(long, value_parser = common::parse_shard, default_value = "0/1")]
    shard: (u32, u32),
    /// Bar chart of the outcome classes.
    #[arg(long, default_value = "out/bench_pick.png")]
    png: PathBuf,
    /// One JSON line last.
    #[arg(long)]
    json: bool,
}

fn detector(name: &str) -> Result<Box<dyn GraspDetector>> {
    Ok(match name {
        "tognet" => Box::new(TogNetDetector::pretrained()?),
        "target-antipodal" => Box::new(AntipodalDetector::new(AntipodalConfig::default())?),
        "scene-antipodal" => Box::new(SceneMasked::new(AntipodalDetector::new(AntipodalConfig {
            num_samples: 3000,
            max_grasps: 300,
            ..AntipodalConfig::default()
        })?)),
        "contact-graspnet" => Box::new(SceneMasked::new(
            tog::sim::eval::cgn::ContactGraspNet::start()?,
        )),
        other => bail!(
            "--detector must be tognet, target-antipodal, scene-antipodal or contact-graspnet, not {other:?}"
        ),
    })
}

/// One episode: the outcome class (or `error`), and how long it took.
fn episode(
    scene: &TabletopScene,
    frame: &tog::core::RgbdFrame,
    target: &Target,
    id: u16,
    det: &dyn GraspDetector,
    planner: &QpPlanner,
) -> Result<String> {
    let world_to_base = robot_base_pose().inverse();
    let camera_to_base = *frame
        .camera_to_base()
        .ok_or_else(|| anyhow::anyhow!("frame without extrinsics"))?;
    let grasps: GraspSet = det.detect(frame, target)?;
    if grasps.is_empty() {
        return Ok("no_grasp".into());
    }
    let planning_scene = PlanningScene::from_frame(
        frame,
        Some(&target.mask),
        vec![scene.table_obstacle(&world_to_base)],
    )?;
    let plan = planner.plan(&PlanRequest {
        grasps: &grasps,
        camera_to_base: &camera_to_base,
        state: &RobotState::of(planner.robot(), &HOME),
        scene: &planning_scene,
    })?;
    let report = execute_plan(
        scene,
        id,
        &plan,
        planner.robot(),
        UR5E_2F85_URDF,
        &robot_base_pose(),
        &PickParams::default(),
    )?;
    Ok(report.outcome.class().to_string())
}

fn chart(
    classes: &BTreeMap<String, usize>,
    episodes: usize,
    title: &str,
    path: &std::path::Path,
) -> Result<()> {
    let order = [
        "success",
        "no_grasp",
        "no_feasible_plan",
        "collision_during_approach",
        "missed",
        "slipped",
        "wrong_object",
        "error",
    ];
    let (w, h) = (900u32, 340u32);
    let mut img = RgbImage::from_pixel(w, h, Rgb([255, 255, 255]));
    common::draw_text(&mut img, 10, 10, &title.to_uppercase(), [0, 0, 0], 2);
    let base = h as i64 - 60;
    for (i, c) in order.iter().enumerate() {
        let n = classes.get(*c).copied().unwrap_or(0);
        let frac = n as f64 / episodes.max(1) as f64;
        let bh = (frac * 220.0) as i64;
        let x = 20 + i as i64 * 108;
        let colour = if *c == "success" {
            [46, 139, 87]
        } else {
            [200, 90, 70]
        };
        for yy in base - bh..base {
            for xx in x..x + 70 {
                img.put_pixel(xx as u32, yy as u32, Rgb(colour));
            }
        }
        common::draw_text(&mut img, x, base - bh - 14, &format!("{n}"), [0, 0, 0], 1);
        let label = c.replace('_', " ").to_uppercase();
        for (k, part) in label.split(' ').enumerate() {
            common::draw_text(&mut img, x, base + 8 + 10 * k as i64, part, [0, 0, 0], 1);
        }
    }
    common::save_png(&img, path)
}

fn main() -> Result<()> {
    common::init_tracing();
    let args = Args::parse();
    if !matches!(args.guidance.as_str(), "mask" | "click") {
        bail!("--guidance must be mask or click, not {:?}", args.guidance);
    }
    let det = detector(&args.detector)?;
    let planner = QpPlanner::new(
        RobotModel::ur5e_2f85(),
        PlannerConfig {
            // the success line is 10 cm; a held object settles a little in the fingers
            lift_height: 0.15,
            ..PlannerConfig::default()
        },
        Box::new(ParryChecker),
    )?;
    let intrinsics = CameraIntrinsics::d435_640x480();
    let sensor = SensorModel::default();
    let world_to_base = robot_base_pose().inverse();
    let scenes: Vec<usize> = (0..args.scenes)
        .filter(|k| *k as u32 % args.shard.1 == args.shard.0)
        .collect();
    let bar = common::progress(scenes.len() as u64, "scenes")?;
    let mut classes: BTreeMap<String, usize> = BTreeMap::new();
    let mut episodes = 0usize;
    let t0 = Instant::now();
    for k in scenes {
        let seed = args.seed + k as u64;
        let split = SPLITS[k % 3];
        let settled = generate_settled(
            seed,
            &ClutterParams {
                split,
                ..ClutterParams::default()
            },
        );
        let scene = match settled {
            Ok((s, _)) => s,
            Err(e) => {
                tracing::warn!(seed, "scene failed to settle: {e}");
                *classes.entry("error".into()).or_default() += 1;
                bar.inc(1);
                continue;
            }
        };
        let camera = sample_camera_pose(seed, &ViewParams::default());
        let out = render(&scene, &intrinsics, &camera)?;
        let frame = sensor
            .apply(&out.frame, seed)?
            .with_camera_to_base(world_to_base * camera);
        for o in &scene.objects {
            let Some(((u, v), n)) = visible_center(&out.labels, o.id) else {
                continue;
            };
            if n < args.min_pixels {
                continue;
            }
            episodes += 1;
            let target = match args.guidance.as_str() {
                "mask" => {
                    MaskGuidance::default().locate(&frame, &Cue::Mask(out.labels.mask_of(o.id)))
                }
                _ => {
                    ClickGuidance::default().locate(&frame, &Cue::pixel(f64::from(u), f64::from(v)))
                }
            };
            let class = match target {
                // guidance that finds nothing leaves nothing to grasp
                Err(e) => {
                    tracing::debug!(seed, id = o.id, "guidance failed: {e}");
                    "no_grasp".to_string()
                }
                Ok(target) => {
                    match episode(&scene, &frame, &target, o.id, det.as_ref(), &planner) {
                        Ok(c) => c,
                        Err(e) => {
                            tracing::warn!(seed, id = o.id, "episode failed: {e}");
                            "error".to_string()
                        }
                    }
                }
            };
            tracing::info!(seed, ?split, id = o.id, class, "episode");
            *classes.entry(class).or_default() += 1;
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    let secs = t0.elapsed().as_secs_f64();
    let successes = classes.get("success").copied().unwrap_or(0);
    let rate = successes as f64 / episodes.max(1) as f64;
    let failures: BTreeMap<&String, &usize> =
        classes.iter().filter(|(k, _)| *k != "success").collect();
    println!(
        "{} + {} guidance: {successes} / {episodes} picks ({:.1} %), {:.1} s per episode; failures {failures:?}",
        args.detector,
        args.guidance,
        100.0 * rate,
        secs / episodes.max(1) as f64
    );
    chart(
        &classes,
        episodes,
        &format!("{} {} {successes}/{episodes}", args.detector, args.guidance),
        &args.png,
    )?;
    if args.json {
        println!(
            "{}",
            serde_json::json!({
                "detector": args.detector,
                "guidance": args.guidance,
                "episodes": episodes,
                "successes": successes,
                "success_rate": rate,
                "failures": failures,
                "s_per_episode": secs / episodes.max(1) as f64,
            })
        );
    }
    Ok(())
}
