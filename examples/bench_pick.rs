//! The pick benchmark (the paper's Table 3): fixed-seed cluttered scenes, every object the
//! target once from the same settled scene, detect → plan → execute in DART.
//!
//! Scene `k` of the run is seed `--seed + k`, split seen / similar / novel in turn, 4–8
//! library objects dropped and settled in DART. The frame comes from the wrist-mounted
//! camera with the arm at its observation pose (0.55 m above the table, 30° tilt), and the
//! plan starts there (`--camera scene`: a free camera at the scene seed's pose, the arm at
//! its ready pose).
//! Guidance is the ground-truth mask (`--guidance mask`, as the paper) or a click on the
//! target's visible centre (`--guidance click`, the click plugin). Objects showing fewer
//! than `--min-pixels` are not targets (nothing could be asked of them). A failure of DART
//! or Python in one episode is recorded as that episode's `error` and the run goes on.
//!
//! ```sh
//! cargo run --release --example bench_pick -- --scenes 50 --seed 0 --detector tognet --guidance mask
//! cargo run --release --example bench_pick -- --scenes 50 --seed 0 --detector target-antipodal --guidance click --json
//! cargo run --release --example bench_pick -- --scenes 50 --seed 0 --detector tognet --shard 0/2 --json > a.jsonl
//! cargo run --release --example bench_pick -- --merge a.jsonl b.jsonl --png docs/bench_pick.png
//! ```
//!
//! Detectors: `tognet` (shipped weights, or `--weights FILE`; `--tognet-config '{"fit_width": null}'` changes
//! fields of its `TogNetDetectorConfig`), `target-antipodal`, `scene-antipodal` (+ mask),
//! `contact-graspnet` (+ mask; needs `scripts/setup-cgn.sh`). `--planner-config
//! '{"voxel": 0.005}'` changes fields of the planner's `PlannerConfig` (the benchmark's
//! base: the defaults with a 15 cm lift), `--pick-config '{"torsion_patch_radius": 0.005}'`
//! fields of the execution's `PickParams`. With
//! `RUST_LOG=bench_pick=debug` every episode also logs its executed grasp (score, width,
//! tilt, the target's points between the jaws), how the fingers ended and how far their
//! first pushes on the target pointed off the closing axis (`touch_deg`), how the target
//! turned and shifted in the hand after the lift began (`motion_in_hand`), and every grasp
//! the planner rejected and why. Prints successes / episodes
//! and the failure classes, writes a bar chart (`--png`), and with `--json` ends with
//! `{"detector","guidance","episodes","successes","success_rate","failures":{CLASS: N},
//! "s_per_episode","camera","shard","grasps_per_episode","rejections","touches",
//! "ms_per_episode","tognet_config","planner_config","pick_config","weights"}`
//! (`rejections`: every rejection of the episodes that ended without a plan, by kind@stage;
//! `touches`: the executed episodes by the larger of the fingers' first-touch angles off
//! the closing axis (`PickReport::finger_touches`), `{"00-10": [PICKED, EXECUTED], …,
//! "45+": […], "none": […]}`, also printed;
//! `ms_per_episode`: wall-clock time per stage, the scene's settling and render shared out
//! over its episodes). `--merge FILE...` sums such lines (the shards of a run,
//! and any number of detector × guidance runs) per (detector, guidance, camera), prints a
//! table and one JSON line per group, and draws them all in one chart (`--png`), and the
//! pick rate by first-touch angle in another (`--touch-png`).
//! `--guidance-only` scores only the guidance: each target's mask against the object's
//! visible pixels (mean precision and IoU, and how many masks are more than 10 % other
//! pixels), without detecting, planning or executing:
//!
//! ```sh
//! cargo run --release --example bench_pick -- --scenes 50 --seed 0 --guidance click --guidance-only
//! ```

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Result, bail};
use clap::Parser;
use image::{Rgb, RgbImage};
use tog::core::nalgebra::{Isometry3, Point3, Vector3};
use tog::core::tognet::{FIT_SLICE, MAX_FIT_PUSH, TogNetDetector, TogNetDetectorConfig};
use tog::core::{
    AntipodalConfig, AntipodalDetector, CameraIntrinsics, Grasp, GraspDetector, GraspSet,
    GripperModel, PointCloud, Target,
};
use tog::guidance::{Cue, Guidance, MaskGuidance};
use tog::planning::{
    ParryChecker, PlanOutcome, PlanRequest, Planner, PlannerConfig, PlanningScene, QpPlanner,
    RobotModel, RobotState, UR5E_2F85_URDF,
};
use tog::plugins::ClickGuidance;
use tog::sim::{
    ClutterParams, ObservationView, PickParams, PickReport, SceneMasked, SensorModel, Split,
    TabletopScene, ViewParams, WristCamera, execute_plan, generate_settled, motion_in_hand, render,
    robot_base_pose, sample_camera_pose, visible_center,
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
    /// wrist (the wrist camera at the observation pose) or scene (a seeded free camera).
    #[arg(long, default_value = "wrist")]
    camera: String,
    /// Objects with fewer visible pixels are not targets.
    #[arg(long, default_value_t = 200)]
    min_pixels: usize,
    /// Run scene k only when k % n == i (`i/n`).
    #[arg(long, value_parser = common::parse_shard, default_value = "0/1")]
    shard: (u32, u32),
    /// Bar chart of the outcome classes.
    #[arg(long, default_value = "out/bench_pick.png")]
    png: PathBuf,
    /// With `--merge`: the pick rate by first-touch angle per run, as a chart (written
    /// when the lines carry `touches`).
    #[arg(long, default_value = "out/bench_pick_touch.png")]
    touch_png: PathBuf,
    /// One JSON line last.
    #[arg(long)]
    json: bool,
    /// TOGNet's detector settings as JSON, the fields of `TogNetDetectorConfig` to
    /// change, e.g. `'{"per_region": 30, "fit_width": null}'`.
    #[arg(long, default_value = "{}")]
    tognet_config: String,
    /// TOGNet weights (safetensors, e.g. from `train_tognet`); without it, the weights
    /// shipped with tog-core.
    #[arg(long)]
    weights: Option<PathBuf>,
    /// The planner's settings as JSON, the fields of `PlannerConfig` to change from the
    /// benchmark's (the defaults with a 15 cm lift), e.g. `'{"voxel": 0.005}'`.
    #[arg(long, default_value = "{}")]
    planner_config: String,
    /// The execution's settings as JSON, the fields of `PickParams` to change, e.g.
    /// `'{"torsion_patch_radius": 0.005}'`.
    #[arg(long, default_value = "{}")]
    pick_config: String,
    /// Score only the guidance: each target's mask against the object's visible pixels
    /// (precision, IoU, how many take in more than 10 % of other pixels), no picks and
    /// no detector (`--detector` is not built).
    #[arg(long)]
    guidance_only: bool,
    /// Sum the JSON lines in these files instead of running (see the module docs).
    #[arg(long, num_args = 1..)]
    merge: Vec<PathBuf>,
}

/// `--guidance-only`'s sums over the targets.
#[derive(Default)]
struct GuidanceTally {
    episodes: usize,
    precision: f64,
    iou: f64,
    impure: usize,
    failed: usize,
}

impl GuidanceTally {
    /// Scores `target` (`None`: the guidance failed) against object `id`'s pixels.
    fn add(&mut self, target: Option<&Target>, labels: &tog::core::LabelImage, id: u16) {
        self.episodes += 1;
        let Some(target) = target else {
            self.failed += 1;
            return;
        };
        if target.mask.count() == 0 {
            self.failed += 1;
            return;
        }
        let score = common::MaskScore::of(&target.mask, labels, id);
        let precision = score.precision;
        tracing::debug!(id, precision, iou = score.iou, "guidance scored");
        self.precision += precision;
        self.iou += score.iou;
        self.impure += usize::from(precision < 0.9);
    }
}

const ORDER: [&str; 8] = [
    "success",
    "no_grasp",
    "no_feasible_plan",
    "collision_during_approach",
    "missed",
    "slipped",
    "wrong_object",
    "error",
];
const CLASS_COLOURS: [[u8; 3]; 8] = [
    [46, 139, 87],
    [150, 150, 150],
    [200, 90, 70],
    [230, 150, 40],
    [90, 120, 200],
    [160, 100, 190],
    [220, 60, 140],
    [40, 40, 40],
];

/// One detector × guidance × camera run, summed over its shards.
#[derive(Default)]
struct Run {
    episodes: usize,
    successes: usize,
    classes: BTreeMap<String, usize>,
    seconds: f64,
    shards: Vec<String>,
    grasps: f64,
    rejections: BTreeMap<String, usize>,
    /// first-touch bucket → [picked, executed]
    touches: BTreeMap<String, [usize; 2]>,
    /// stage → summed milliseconds (per-episode means × episodes)
    ms: BTreeMap<String, f64>,
    /// The detector and planner settings of the lines summed (lines older than the
    /// fields have none).
    configs: std::collections::BTreeSet<(String, String, String, String)>,
}

fn merge(files: &[PathBuf], png: &Path, touch_png: &Path) -> Result<()> {
    let mut runs: BTreeMap<(String, String, String), Run> = BTreeMap::new();
    for file in files {
        let text = std::fs::read_to_string(file)
            .map_err(|e| anyhow::anyhow!("{}: {e}", file.display()))?;
        for line in text.lines().filter(|l| l.trim_start().starts_with('{')) {
            let v: serde_json::Value = serde_json::from_str(line)
                .map_err(|e| anyhow::anyhow!("{}: {e} in {line:?}", file.display()))?;
            let field = |k: &str| v.get(k).and_then(|x| x.as_str()).map(str::to_owned);
            let (Some(det), Some(guid)) = (field("detector"), field("guidance")) else {
                bail!(
                    "{}: a result line without detector/guidance: {line}",
                    file.display()
                );
            };
            let cam = field("camera").unwrap_or_else(|| "scene".into());
            let run = runs
                .entry((det.clone(), guid.clone(), cam.clone()))
                .or_default();
            let config = (
                field("tognet_config").unwrap_or_else(|| "{}".into()),
                field("planner_config").unwrap_or_else(|| "{}".into()),
                field("pick_config").unwrap_or_else(|| "{}".into()),
                field("weights").unwrap_or_else(|| "shipped".into()),
            );
            if run.configs.insert(config) && run.configs.len() > 1 {
                tracing::warn!(
                    detector = det,
                    guidance = guid,
                    camera = cam,
                    configs = ?run.configs,
                    "summing lines run with different --tognet-config / --planner-config / --pick-config / --weights"
                );
            }
            let n = v["episodes"].as_u64().unwrap_or(0) as usize;
            run.episodes += n;
            run.successes += v["successes"].as_u64().unwrap_or(0) as usize;
            run.seconds += v["s_per_episode"].as_f64().unwrap_or(0.0) * n as f64;
            run.grasps += v["grasps_per_episode"].as_f64().unwrap_or(0.0) * n as f64;
            *run.classes.entry("success".into()).or_default() +=
                v["successes"].as_u64().unwrap_or(0) as usize;
            if let Some(f) = v["failures"].as_object() {
                for (k, c) in f {
                    *run.classes.entry(k.clone()).or_default() += c.as_u64().unwrap_or(0) as usize;
                }
            }
            if let Some(f) = v["rejections"].as_object() {
                for (k, c) in f {
                    *run.rejections.entry(k.clone()).or_default() +=
                        c.as_u64().unwrap_or(0) as usize;
                }
            }
            if let Some(f) = v["touches"].as_object() {
                for (k, c) in f {
                    let e = run.touches.entry(k.clone()).or_insert([0, 0]);
                    for (i, x) in e.iter_mut().enumerate() {
                        *x += c.get(i).and_then(serde_json::Value::as_u64).unwrap_or(0) as usize;
                    }
                }
            }
            if let Some(f) = v["ms_per_episode"].as_object() {
                for (k, ms) in f {
                    *run.ms.entry(k.clone()).or_default() += ms.as_f64().unwrap_or(0.0) * n as f64;
                }
            }
            run.shards
                .push(field("shard").unwrap_or_else(|| "0/1".into()));
        }
    }
    if runs.is_empty() {
        bail!("no result lines in {files:?}");
    }
    println!("| detector + guidance (camera) | success | episodes | failures | s / episode |");
    println!("|---|---|---|---|---|");
    for ((det, guid, cam), run) in &runs {
        let failures: BTreeMap<&String, &usize> = run
            .classes
            .iter()
            .filter(|(k, n)| *k != "success" && **n > 0)
            .collect();
        println!(
            "| {det} + {guid} ({cam}) | {} ({:.1} %) | {} | {failures:?} | {:.2} |",
            run.successes,
            100.0 * run.successes as f64 / run.episodes.max(1) as f64,
            run.episodes,
            run.seconds / run.episodes.max(1) as f64
        );
    }
    // lines older than the touch buckets have none
    let touched = runs.values().any(|r| !r.touches.is_empty());
    if touched {
        println!();
        println!(
            "| detector + guidance (camera) | executed grasps by first touch off the closing axis, picked / executed |"
        );
        println!("|---|---|");
        for ((det, guid, cam), run) in &runs {
            println!("| {det} + {guid} ({cam}) | {} |", touch_line(&run.touches));
        }
    }
    for ((det, guid, cam), run) in &runs {
        let failures: BTreeMap<&String, &usize> = run
            .classes
            .iter()
            .filter(|(k, _)| *k != "success")
            .collect();
        println!(
            "{}",
            serde_json::json!({
                "detector": det, "guidance": guid, "camera": cam,
                "episodes": run.episodes, "successes": run.successes,
                "success_rate": run.successes as f64 / run.episodes.max(1) as f64,
                "failures": failures,
                "s_per_episode": run.seconds / run.episodes.max(1) as f64,
                "shards": run.shards,
                "grasps_per_episode": run.grasps / run.episodes.max(1) as f64,
                "rejections": run.rejections,
                "touches": run.touches,
                "ms_per_episode": run.ms.iter()
                    .map(|(k, ms)| (k.clone(), ms / run.episodes.max(1) as f64))
                    .collect::<BTreeMap<_, _>>(),
            })
        );
    }
    if touched {
        touch_chart(&runs, touch_png)?;
    }
    table_chart(&runs, png)
}

/// A white `w` × `h` image with `title` in large type at its top left.
fn titled_canvas(w: u32, h: u32, title: &str) -> RgbImage {
    let mut img = RgbImage::from_pixel(w, h, Rgb([255, 255, 255]));
    common::draw_text(&mut img, 10, 10, title, [0, 0, 0], 2);
    img
}

/// One stacked bar per run: the share of each outcome class, success first.
fn table_chart(runs: &BTreeMap<(String, String, String), Run>, path: &Path) -> Result<()> {
    let (label_w, bar_w, row_h) = (330i64, 600i64, 34i64);
    let (w, h) = (
        (label_w + bar_w + 30) as u32,
        (70 + row_h * runs.len() as i64 + 70) as u32,
    );
    let mut img = titled_canvas(w, h, "PICK SUCCESS IN DART PER DETECTOR + GUIDANCE");
    for (r, ((det, guid, cam), run)) in runs.iter().enumerate() {
        let y = 50 + r as i64 * row_h;
        let label = format!("{det} + {guid} ({cam})").to_uppercase();
        common::draw_text(&mut img, 10, y + 8, &label, [0, 0, 0], 1);
        let mut x = label_w;
        for (c, colour) in ORDER.iter().zip(CLASS_COLOURS) {
            let n = run.classes.get(*c).copied().unwrap_or(0);
            let bw = (n as f64 / run.episodes.max(1) as f64 * bar_w as f64).round() as i64;
            for yy in y..y + row_h - 8 {
                for xx in x..(x + bw).min(label_w + bar_w) {
                    img.put_pixel(xx as u32, yy as u32, Rgb(colour));
                }
            }
            x += bw;
        }
        let rate = format!(
            "{:.1}% OF {}",
            100.0 * run.successes as f64 / run.episodes.max(1) as f64,
            run.episodes
        );
        common::draw_text(&mut img, label_w + 4, y + 8, &rate, [255, 255, 255], 1);
    }
    // legend
    let ly = 60 + row_h * runs.len() as i64;
    for (i, (c, colour)) in ORDER.iter().zip(CLASS_COLOURS).enumerate() {
        let x = 10 + (i as i64 % 4) * 230;
        let y = ly + (i as i64 / 4) * 22;
        for yy in y..y + 12 {
            for xx in x..x + 12 {
                img.put_pixel(xx as u32, yy as u32, Rgb(colour));
            }
        }
        common::draw_text(
            &mut img,
            x + 18,
            y + 2,
            &c.replace('_', " ").to_uppercase(),
            [0, 0, 0],
            1,
        );
    }
    common::save_png(&img, path)
}

/// One row per run: for each first-touch bucket, a bar of the pick rate of the executed
/// grasps in it, with picked / executed under it.
fn touch_chart(runs: &BTreeMap<(String, String, String), Run>, path: &Path) -> Result<()> {
    let buckets: std::collections::BTreeSet<&String> =
        runs.values().flat_map(|r| r.touches.keys()).collect();
    let (label_w, cell_w, row_h) = (330i64, 110i64, 70i64);
    let (w, h) = (
        (label_w + cell_w * buckets.len() as i64 + 20) as u32,
        (80 + row_h * runs.len() as i64 + 10) as u32,
    );
    let mut img = titled_canvas(w, h, "PICK RATE BY FIRST TOUCH OFF THE CLOSING AXIS");
    for (i, b) in buckets.iter().enumerate() {
        // the font has no plus sign
        let label = match b.as_str() {
            "none" => "NO TOUCH".to_string(),
            b => match b.strip_suffix('+') {
                Some(lo) => format!("{lo} DEG UP"),
                None => format!("{b} DEG"),
            },
        };
        common::draw_text(
            &mut img,
            label_w + i as i64 * cell_w,
            50,
            &label,
            [0, 0, 0],
            1,
        );
    }
    for (r, ((det, guid, cam), run)) in runs.iter().enumerate() {
        let y = 70 + r as i64 * row_h;
        let label = format!("{det} + {guid} ({cam})").to_uppercase();
        common::draw_text(&mut img, 10, y + 20, &label, [0, 0, 0], 1);
        for (i, b) in buckets.iter().enumerate() {
            let [picked, executed] = run.touches.get(*b).copied().unwrap_or([0, 0]);
            let x = label_w + i as i64 * cell_w;
            let full = row_h - 24;
            let bh = (picked as f64 / executed.max(1) as f64 * full as f64).round() as i64;
            for yy in y + full - bh..y + full {
                for xx in x..x + cell_w - 30 {
                    img.put_pixel(xx as u32, yy as u32, Rgb([46, 139, 87]));
                }
            }
            common::draw_text(
                &mut img,
                x,
                y + full + 4,
                &format!("{picked}/{executed}"),
                [0, 0, 0],
                1,
            );
        }
    }
    common::save_png(&img, path)
}

fn detector(
    name: &str,
    tognet_config: &str,
    weights: Option<&Path>,
) -> Result<Box<dyn GraspDetector>> {
    Ok(match name {
        "tognet" => {
            let config = common::with_changes(
                &TogNetDetectorConfig::default(),
                tognet_config,
                "--tognet-config",
            )?;
            Box::new(TogNetDetector::new(
                common::tognet_weights(weights)?,
                config,
            )?)
        }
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

/// The run's detector and planner, and the arm's start configuration.
struct Pipeline<'a> {
    det: &'a dyn GraspDetector,
    planner: &'a QpPlanner,
    start: &'a [f64],
    execution: &'a PickParams,
}

/// One episode: the outcome class (or `error`), the number of grasps detected and,
/// when no grasp could be planned, why each was rejected ([`tog::planning::RejectReason::class`]).
fn episode(
    scene: &TabletopScene,
    frame: &tog::core::RgbdFrame,
    target: &Target,
    id: u16,
    Pipeline {
        det,
        planner,
        start,
        execution,
    }: &Pipeline,
    timing: &mut Timing,
) -> Result<Episode> {
    let world_to_base = robot_base_pose().inverse();
    let camera_to_base = *frame
        .camera_to_base()
        .ok_or_else(|| anyhow::anyhow!("frame without extrinsics"))?;
    let t = Instant::now();
    let grasps: GraspSet = det.detect(frame, target)?;
    timing.detect += t.elapsed().as_secs_f64();
    if grasps.is_empty() {
        return Ok(Episode {
            class: "no_grasp".into(),
            grasps: 0,
            rejections: Vec::new(),
            touch: None,
        });
    }
    let t = Instant::now();
    let planning_scene = PlanningScene::from_frame(
        frame,
        Some(&target.mask),
        vec![scene.table_obstacle(&world_to_base)],
    )?;
    let plan = planner.plan(&PlanRequest {
        grasps: &grasps,
        camera_to_base: &camera_to_base,
        state: &RobotState::of(planner.robot(), start),
        scene: &planning_scene,
    })?;
    timing.plan += t.elapsed().as_secs_f64();
    // every episode's rejections at debug: in a planned one, why the grasps before the
    // executed one were passed over
    for r in &plan.rejections {
        tracing::debug!(grasp = r.grasp_index, reason = ?r.reason, "rejected");
    }
    let rejections = if plan.trajectory.is_none() {
        plan.rejections.iter().map(|r| r.reason.class()).collect()
    } else {
        Vec::new()
    };
    // at debug the poses are kept for the target's motion in the hand (at the default
    // interval, which also samples the target's height for the outcome)
    let debug = tracing::enabled!(tracing::Level::DEBUG);
    let t = Instant::now();
    let report = execute_plan(
        scene,
        id,
        &plan,
        planner.robot(),
        UR5E_2F85_URDF,
        &robot_base_pose(),
        &PickParams {
            record: debug || execution.record,
            ..(*execution).clone()
        },
    )?;
    timing.execute += t.elapsed().as_secs_f64();
    if debug
        && let PlanOutcome::Planned { grasp_index } = plan.outcome
        && let Some(g) = grasps.as_slice().get(grasp_index)
    {
        log_executed(frame, target, g, grasp_index, &camera_to_base, &report)?;
        if let Some(m) = motion_in_hand(
            &report,
            &plan,
            planner.robot(),
            &robot_base_pose(),
            scene,
            id,
            &planner.config().tcp_link,
        )? {
            tracing::debug!(
                rot_deg = m.rotation_deg,
                max_rot_deg = m.max_rotation_deg,
                shift_mm = 1e3 * m.shift,
                at_s = m.after_lift_start,
                "target in the hand"
            );
        }
    }
    // a plan without a trajectory never reached DART
    let touch = plan.trajectory.is_some().then(|| {
        report
            .finger_touches
            .values()
            .map(|t| t.angle_deg)
            .reduce(f64::max)
    });
    Ok(Episode {
        class: report.outcome.class().to_string(),
        grasps: grasps.len(),
        rejections,
        touch,
    })
}

/// What one episode gave.
struct Episode {
    class: String,
    /// The detector's grasps.
    grasps: usize,
    /// Every rejection, when nothing was planned.
    rejections: Vec<String>,
    /// For an executed plan: the larger of the fingers' first-touch angles, degrees
    /// (`None` when no finger pushed the target).
    touch: Option<Option<f64>>,
}

/// The upper edges of the first-touch buckets, degrees (the last is open).
const TOUCH_EDGES: [f64; 4] = [10.0, 20.0, 30.0, 45.0];

/// The bucket of an executed episode's larger first-touch angle (`None`: no finger
/// pushed the target): `"00-10"`, `"10-20"`, `"20-30"`, `"30-45"`, `"45+"` or `"none"`,
/// names that sort in angle order.
fn touch_bucket(angle: Option<f64>) -> String {
    let Some(a) = angle else {
        return "none".into();
    };
    let mut lo = 0.0;
    for hi in TOUCH_EDGES {
        if a < hi {
            return format!("{lo:02}-{hi:02}");
        }
        lo = hi;
    }
    format!("{lo:02}+")
}

/// `picked / executed` per first-touch bucket, in one line.
fn touch_line(touches: &BTreeMap<String, [usize; 2]>) -> String {
    touches
        .iter()
        .map(|(k, [p, n])| {
            let unit = if k == "none" { "" } else { "°" };
            format!("{k}{unit}: {p}/{n}")
        })
        .collect::<Vec<_>>()
        .join(", ")
}

/// Logs (at debug) the executed grasp and the target's observed points in its frame:
/// how many lie between the jaws, their middle and extent across the jaws, their top
/// along the approach, their extent across the jaws slice by slice along the approach;
/// and how the fingers ended. Tells why a pick missed.
fn log_executed(
    frame: &tog::core::RgbdFrame,
    target: &Target,
    g: &Grasp,
    grasp_index: usize,
    camera_to_base: &Isometry3<f64>,
    report: &PickReport,
) -> Result<()> {
    let gb = g.transformed(camera_to_base);
    let rt = g.rotation.transpose();
    let local: Vec<_> = PointCloud::from_frame_masked(frame, &target.mask)?
        .points()
        .iter()
        .map(|p| rt * (p - g.point()))
        .collect();
    let closing = GripperModel::robotiq_2f85().boxes(g.width, g.depth).closing;
    let inside: Vec<_> = local
        .iter()
        .filter(|q| closing.contains(&Point3::from(**q)))
        .collect();
    let (ymin, ymax) = inside
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), q| {
            (a.min(q.y), b.max(q.y))
        });
    let xmin = inside.iter().map(|q| q.x).fold(f64::INFINITY, f64::min);
    // the target's extent across the jaws in FIT_SLICE slices along the approach, from
    // the fingers' base to MAX_FIT_PUSH past the fingertips (the band TOGNet's fit_depth
    // reads, here over every observed point)
    let (lo, hi) = (
        closing.center.x - closing.half_extents.x,
        g.depth + MAX_FIT_PUSH,
    );
    let mut slices =
        vec![(f64::INFINITY, f64::NEG_INFINITY); ((hi - lo) / FIT_SLICE).ceil() as usize];
    for q in &local {
        if q.x >= lo
            && q.x < hi
            && q.y.abs() < closing.half_extents.y
            && q.z.abs() < closing.half_extents.z
        {
            let s = &mut slices[((q.x - lo) / FIT_SLICE) as usize];
            *s = (s.0.min(q.y), s.1.max(q.y));
        }
    }
    let extents_mm: Vec<i64> = slices
        .iter()
        .map(|&(a, b)| {
            if b > a {
                (1e3 * (b - a)).round() as i64
            } else {
                0
            }
        })
        .collect();
    tracing::debug!(
        target_points = local.len(),
        between_jaws = inside.len(),
        y_mid_mm = 1e3 * (ymin + ymax) / 2.0,
        y_span_mm = 1e3 * (ymax - ymin),
        top_x_mm = 1e3 * xmin,
        extents_from_mm = 1e3 * lo,
        extents_mm = ?extents_mm,
        "target in the grasp frame"
    );
    let tilt = gb.approach().angle(&-Vector3::z()).to_degrees();
    tracing::debug!(
        grasp_index,
        score = g.score,
        width_mm = 1e3 * g.width,
        depth_mm = 1e3 * g.depth,
        tilt_deg = tilt,
        max_lift_cm = 1e2 * report.target_max_lift,
        fingers_mm = ?report.finger_positions.iter().map(|p| (1e4 * p).round() / 10.0).collect::<Vec<_>>(),
        held = ?report.held,
        contacts = ?report.contacts,
        touch_deg = ?report
            .finger_touches
            .values()
            .map(|t| t.angle_deg.round())
            .collect::<Vec<_>>(),
        "executed"
    );
    Ok(())
}

/// Wall-clock seconds per stage, summed over a run.
#[derive(Default)]
struct Timing {
    /// settling and rendering the scenes (once per scene)
    scene: f64,
    detect: f64,
    /// the planning scene and the planner
    plan: f64,
    /// the plan in DART (a scene rebuilt per episode)
    execute: f64,
}

impl Timing {
    fn per_episode_ms(&self, episodes: usize) -> serde_json::Value {
        let n = episodes.max(1) as f64;
        serde_json::json!({
            "scene": 1e3 * self.scene / n,
            "detect": 1e3 * self.detect / n,
            "plan": 1e3 * self.plan / n,
            "execute": 1e3 * self.execute / n,
        })
    }
}

fn chart(
    classes: &BTreeMap<String, usize>,
    episodes: usize,
    title: &str,
    path: &Path,
) -> Result<()> {
    let (w, h) = (900u32, 340u32);
    let mut img = titled_canvas(w, h, &title.to_uppercase());
    let base = h as i64 - 60;
    for (i, c) in ORDER.iter().enumerate() {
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
    if !args.merge.is_empty() {
        return merge(&args.merge, &args.png, &args.touch_png);
    }
    if !matches!(args.guidance.as_str(), "mask" | "click") {
        bail!("--guidance must be mask or click, not {:?}", args.guidance);
    }
    if args.weights.is_some() && args.detector != "tognet" {
        bail!("--weights is for --detector tognet, not {}", args.detector);
    }
    // --guidance-only scores the targets alone: no detector is built (the planner still
    // is, for the wrist camera's observation pose)
    let det = if args.guidance_only {
        None
    } else {
        Some(detector(
            &args.detector,
            &args.tognet_config,
            args.weights.as_deref(),
        )?)
    };
    let planner_config = common::with_changes(
        &PlannerConfig {
            // the success line is 10 cm; a held object settles a little in the fingers
            lift_height: 0.15,
            ..PlannerConfig::default()
        },
        &args.planner_config,
        "--planner-config",
    )?;
    let planner = QpPlanner::new(
        RobotModel::ur5e_2f85(),
        planner_config,
        Box::new(ParryChecker),
    )?;
    let execution: PickParams =
        common::with_changes(&PickParams::default(), &args.pick_config, "--pick-config")?;
    let sensor = SensorModel::default();
    let world_to_base = robot_base_pose().inverse();
    // the wrist camera's view is the same for every scene: the arm's observation pose
    let wrist = WristCamera::default();
    let (intrinsics, wrist_view) = match args.camera.as_str() {
        "wrist" => {
            let q = wrist.observation_pose(
                planner.robot(),
                &robot_base_pose(),
                &ObservationView::default(),
            )?;
            let pose = wrist.pose(planner.robot(), &q, &robot_base_pose())?;
            (wrist.intrinsics, Some((pose, q)))
        }
        "scene" => (CameraIntrinsics::d435_640x480(), None),
        other => bail!("--camera must be wrist or scene, not {other:?}"),
    };
    if args.scenes == 0 {
        bail!("--scenes is 0: the benchmark needs at least one scene (the paper's has 50)");
    }
    let scenes: Vec<usize> = (0..args.scenes)
        .filter(|k| *k as u32 % args.shard.1 == args.shard.0)
        .collect();
    let bar = common::progress(scenes.len() as u64, "scenes")?;
    let mut classes: BTreeMap<String, usize> = BTreeMap::new();
    let mut episodes = 0usize;
    // every rejection in the episodes that ended without a plan, by kind and stage
    let mut rejections: BTreeMap<String, usize> = BTreeMap::new();
    let mut grasps_total = 0usize;
    // executed episodes by first-touch bucket: [picked, executed]
    let mut touches: BTreeMap<String, [usize; 2]> = BTreeMap::new();
    let mut guidance_tally = GuidanceTally::default();
    let mut timing = Timing::default();
    let t0 = Instant::now();
    for k in scenes {
        let seed = args.seed + k as u64;
        let split = SPLITS[k % 3];
        let t_scene = Instant::now();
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
        let (camera, start) = match &wrist_view {
            Some((pose, q)) => (*pose, q.clone()),
            None => (
                sample_camera_pose(seed, &ViewParams::default())?,
                HOME.to_vec(),
            ),
        };
        let out = render(&scene, &intrinsics, &camera)?;
        let frame = sensor
            .apply(&out.frame, seed)?
            .with_camera_to_base(world_to_base * camera);
        timing.scene += t_scene.elapsed().as_secs_f64();
        let pipeline = det.as_deref().map(|det| Pipeline {
            det,
            planner: &planner,
            start: &start,
            execution: &execution,
        });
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
            let Some(pipeline) = &pipeline else {
                tracing::debug!(
                    seed,
                    id = o.id,
                    category = o.category.as_str(),
                    u,
                    v,
                    "target"
                );
                guidance_tally.add(target.as_ref().ok(), &out.labels, o.id);
                continue;
            };
            let class = match target {
                // guidance that finds nothing leaves nothing to grasp
                Err(e) => {
                    tracing::debug!(seed, id = o.id, "guidance failed: {e}");
                    "no_grasp".to_string()
                }
                Ok(target) => match episode(&scene, &frame, &target, o.id, pipeline, &mut timing) {
                    Ok(ep) => {
                        grasps_total += ep.grasps;
                        for r in ep.rejections {
                            *rejections.entry(r).or_default() += 1;
                        }
                        if let Some(angle) = ep.touch {
                            let e = touches.entry(touch_bucket(angle)).or_insert([0, 0]);
                            e[0] += usize::from(ep.class == "success");
                            e[1] += 1;
                        }
                        ep.class
                    }
                    Err(e) => {
                        tracing::warn!(seed, id = o.id, "episode failed: {e}");
                        "error".to_string()
                    }
                },
            };
            tracing::info!(
                seed,
                ?split,
                id = o.id,
                category = o.category.as_str(),
                class,
                "episode"
            );
            *classes.entry(class).or_default() += 1;
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    if args.guidance_only {
        let g = &guidance_tally;
        let n = g.episodes.max(1) as f64;
        println!(
            "{} guidance on {} targets: mask precision {:.3}, IoU {:.3} (means, a failed \
             locate scores 0); {} take in more than 10 % of other pixels, {} failed",
            args.guidance,
            g.episodes,
            g.precision / n,
            g.iou / n,
            g.impure,
            g.failed
        );
        return Ok(());
    }
    let secs = t0.elapsed().as_secs_f64();
    let successes = classes.get("success").copied().unwrap_or(0);
    let rate = successes as f64 / episodes.max(1) as f64;
    let failures: BTreeMap<&String, &usize> =
        classes.iter().filter(|(k, _)| *k != "success").collect();
    println!(
        "{} + {} guidance ({} camera): {successes} / {episodes} picks ({:.1} %), {:.1} s per episode; failures {failures:?}",
        args.detector,
        args.guidance,
        args.camera,
        100.0 * rate,
        secs / episodes.max(1) as f64
    );
    println!("time per episode, ms: {}", timing.per_episode_ms(episodes));
    println!(
        "executed grasps by their first touch off the closing axis (the larger of the two \
         fingers'), picked / executed: {}",
        touch_line(&touches)
    );
    println!(
        "{:.1} grasps per episode; rejections in the no_feasible_plan episodes: {rejections:?}",
        grasps_total as f64 / episodes.max(1) as f64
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
                "camera": args.camera,
                "shard": format!("{}/{}", args.shard.0, args.shard.1),
                "grasps_per_episode": grasps_total as f64 / episodes.max(1) as f64,
                "rejections": rejections,
                "touches": touches,
                "ms_per_episode": timing.per_episode_ms(episodes),
                "tognet_config": args.tognet_config,
                "planner_config": args.planner_config,
                "pick_config": args.pick_config,
                "weights": args.weights.as_ref().map(|p| p.display().to_string()),
            })
        );
    }
    Ok(())
}
