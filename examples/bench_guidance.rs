//! Guidance benchmark: how often each modality designates the intended object.
//!
//! Seeded tabletop scenes of 4–8 objects are rendered (640 × 480, D435-like intrinsics,
//! with the simulated depth sensor's noise). For every scene:
//! - **click**: every visible object is clicked at its visible centre plus a uniform
//!   offset of up to ±5 px in u and v (`--click-noise-px`);
//! - **pointing-keypoints**: a skin-coloured hand is rendered pointing at up to two
//!   objects (`tog::sim::PointingHand::for_view`); the ground-truth landmarks, with
//!   Gaussian noise of σ = 3 px (`--landmark-sigma-px`), go to the pointing plugin through
//!   `FixedLandmarks`;
//! - **pointing-image**: the same renders go through MediaPipe Hands (the shipped lite
//!   models, run in tract, `MediaPipeConfig::for_tabletop`: tiled palm detection and one
//!   landmark refinement pass) and then the pointing plugin, end to end;
//! - **language**: instructions from templates over colour ("the red one"), colour and
//!   category ("the red mug"), category ("the mug", when only one is present), size
//!   ("the tallest object") and spatial words ("the leftmost object", "the second object
//!   from the left", "the nearest object"), each emitted only when its answer is unique
//!   in the scene by the scene's ground truth (names, sizes, visible positions).
//!
//! An episode is correct when at least half of the target mask's pixels lie on the
//! intended object. Timings are per `locate` call (the landmark models included for
//! pointing-image), release build, this machine.
//!
//! ```sh
//! cargo run --release --example bench_guidance -- --scenes 30 --seed 0
//! cargo run --release --example bench_guidance -- --scenes 30 --seed 0 --json
//! ```
//!
//! Prints a table (per modality, and per template kind for language); with `--json` one
//! line per modality, `{"modality","episodes","correct_rate","ms_per_call"}`. Writes
//! `out/bench_guidance/pointing.png` and `language.png` (one episode each, the chosen
//! target outlined: green when correct, red when not; the landmarks and the ray drawn)
//! and `rates.png` (the table as bars).

mod common;

use common::MaskScore;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Parser;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tog::core::io::overlay::draw_line;
use tog::core::nalgebra::{Point2, Point3};
use tog::core::{CameraIntrinsics, Error, LabelImage, RgbImage, RgbdFrame, Target};
use tog::guidance::{Cue, Guidance};
use tog::plugins::hands::NUM_LANDMARKS;
use tog::plugins::{
    ClickGuidance, FixedLandmarks, Hand, HandLandmarker, LanguageGuidance, MediaPipeConfig,
    MediaPipeHands, PointingConfig, PointingGuidance,
};
use tog::sim::{
    HandParams, PointingHand, SceneParams, SensorModel, TabletopScene, ViewParams,
    render_with_hand, sample_camera_pose, visible_center,
};

/// Objects with fewer visible pixels are not targets.
const MIN_TARGET_PX: usize = 400;
/// Objects with fewer visible pixels do not count for uniqueness (too little to see).
const MIN_SEEN_PX: usize = 60;
/// Pointing episodes per scene (objects tried in order until this many hands fit).
const POINTING_PER_SCENE: usize = 2;
/// Hand placements tried per object.
const PLACEMENT_TRIES: u64 = 4;
/// A size superlative is unique when the winner beats the runner-up by this factor.
const SIZE_FACTOR: f64 = 1.3;
/// A left/right superlative or ordinal is unique with this gap to the neighbours, px.
const SIDE_GAP_PX: f64 = 40.0;
/// A near/far superlative is unique with this gap in camera distance, metres.
const DEPTH_GAP_M: f64 = 0.04;

#[derive(Parser, Debug)]
#[command(about = "Correct-target rate and latency of the click, pointing and language plugins")]
struct Args {
    /// Number of scenes.
    #[arg(long, default_value_t = 30)]
    scenes: u64,
    /// First scene seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Click noise: uniform in ±this many pixels, u and v.
    #[arg(long, default_value_t = 5.0)]
    click_noise_px: f64,
    /// Landmark noise for pointing-keypoints: σ in pixels.
    #[arg(long, default_value_t = 3.0)]
    landmark_sigma_px: f64,
    /// Skip the MediaPipe (pointing-image) episodes.
    #[arg(long)]
    no_mediapipe: bool,
    /// Also print the first error messages of each modality.
    #[arg(long)]
    verbose: bool,
    /// One JSON line per modality.
    #[arg(long)]
    json: bool,
    /// Output folder for the pictures.
    #[arg(long, default_value = "out/bench_guidance")]
    out: PathBuf,
}

#[derive(Default)]
struct Tally {
    episodes: usize,
    correct: usize,
    /// Sums over the episodes with a target (an error scores 0): the fraction of the
    /// target mask's pixels on the intended object, and the mask's IoU with the
    /// object's visible pixels.
    precision: f64,
    iou: f64,
    ms: f64,
    /// Episodes that ended in an error, by its kind.
    errors: BTreeMap<String, usize>,
    /// The first few error messages in full.
    messages: Vec<String>,
}

impl Tally {
    fn add(&mut self, score: MaskScore, ms: f64) {
        self.episodes += 1;
        self.correct += usize::from(score.correct());
        self.precision += score.precision;
        self.iou += score.iou;
        self.ms += ms;
    }
    fn add_error(&mut self, e: &Error, ms: f64) {
        self.add(MaskScore::default(), ms);
        let kind = format!("{e:?}")
            .split([' ', '{', '('])
            .next()
            .unwrap_or("")
            .to_string();
        *self.errors.entry(kind).or_default() += 1;
        if self.messages.len() < 3 {
            self.messages.push(e.to_string());
        }
    }
    fn rate(&self) -> f64 {
        self.correct as f64 / self.episodes.max(1) as f64
    }
    fn mean_precision(&self) -> f64 {
        self.precision / self.episodes.max(1) as f64
    }
    fn mean_iou(&self) -> f64 {
        self.iou / self.episodes.max(1) as f64
    }
    fn ms_per_call(&self) -> f64 {
        self.ms / self.episodes.max(1) as f64
    }
}

fn timed<T>(f: impl FnOnce() -> T) -> (T, f64) {
    let t0 = Instant::now();
    let out = f();
    (out, t0.elapsed().as_secs_f64() * 1e3)
}

/// What a person sees of an object: enough to tell templates' answers.
struct Seen {
    id: u16,
    color: String,
    category: String,
    /// Visible pixel centroid, u.
    u: f64,
    /// Camera distance of the object's centre, metres.
    range: f64,
    height: f64,
    /// Bounding-box volume, table frame, m³ (what "big" looks like).
    volume: f64,
    visible_px: usize,
}

fn seen_objects(
    scene: &TabletopScene,
    labels: &LabelImage,
    camera_pose: &tog::core::nalgebra::Isometry3<f64>,
) -> Vec<Seen> {
    scene
        .objects
        .iter()
        .filter_map(|o| {
            let mask = labels.mask_of(o.id);
            let visible_px = mask.count();
            if visible_px < MIN_SEEN_PX {
                return None;
            }
            let (u, _) = mask.centroid()?;
            let aabb = o.aabb().ok()?;
            let eye = Point3::from(camera_pose.translation.vector);
            Some(Seen {
                id: o.id,
                color: o.color_name.clone(),
                category: o.category.clone(),
                u,
                range: (Point3::from(o.pose.translation.vector) - eye).norm(),
                height: aabb.maxs.z,
                volume: aabb.volume(),
                visible_px,
            })
        })
        .collect()
}

/// The object with the largest `key`, if it beats the runner-up by `ok(best, second)`.
fn unique_max(
    seen: &[Seen],
    key: impl Fn(&Seen) -> f64,
    ok: impl Fn(f64, f64) -> bool,
) -> Option<u16> {
    let mut order: Vec<&Seen> = seen.iter().collect();
    order.sort_by(|a, b| key(b).total_cmp(&key(a)));
    match order.as_slice() {
        [a] => Some(a.id),
        [a, b, ..] if ok(key(a), key(b)) => Some(a.id),
        _ => None,
    }
}

/// `(kind, instruction, intended object)` for a scene, each with a unique answer.
fn language_templates(seen: &[Seen], scene: u64) -> Vec<(&'static str, String, u16)> {
    let mut out = Vec::new();
    let count = |f: &dyn Fn(&Seen) -> bool| seen.iter().filter(|s| f(s)).count();
    let verbs = ["give me", "pick up", "grab", "hand me"];
    for (k, s) in seen.iter().enumerate() {
        if s.visible_px < MIN_TARGET_PX {
            continue;
        }
        let verb = verbs[(scene as usize + k) % verbs.len()];
        if count(&|o| o.color == s.color) == 1 {
            out.push(("colour", format!("{verb} the {} one", s.color), s.id));
        }
        if count(&|o| o.color == s.color && o.category == s.category) == 1 {
            out.push((
                "colour+category",
                format!("{verb} the {} {}", s.color, s.category),
                s.id,
            ));
        }
        if count(&|o| o.category == s.category) == 1 {
            out.push(("category", format!("{verb} the {}", s.category), s.id));
        }
    }
    let targets: Vec<&Seen> = seen
        .iter()
        .filter(|s| s.visible_px >= MIN_TARGET_PX)
        .collect();
    let pick = |id: Option<u16>| id.filter(|id| targets.iter().any(|t| t.id == *id));
    let factor = |a: f64, b: f64| a > SIZE_FACTOR * b;
    for (words, id) in [
        (
            "the biggest object",
            pick(unique_max(seen, |s| s.volume, factor)),
        ),
        (
            "the smallest object",
            pick(unique_max(seen, |s| 1.0 / s.volume, factor)),
        ),
        (
            "the tallest object",
            pick(unique_max(seen, |s| s.height, factor)),
        ),
    ] {
        if let Some(id) = id {
            out.push(("size", format!("give me {words}"), id));
        }
    }
    let gap = |px: f64| move |a: f64, b: f64| a - b > px;
    for (words, id) in [
        (
            "the leftmost object",
            pick(unique_max(seen, |s| -s.u, gap(SIDE_GAP_PX))),
        ),
        (
            "the object on the right",
            pick(unique_max(seen, |s| s.u, gap(SIDE_GAP_PX))),
        ),
        (
            "the nearest object",
            pick(unique_max(seen, |s| -s.range, gap(DEPTH_GAP_M))),
        ),
        (
            "the farthest object",
            pick(unique_max(seen, |s| s.range, gap(DEPTH_GAP_M))),
        ),
    ] {
        if let Some(id) = id {
            out.push(("spatial", format!("pick up {words}"), id));
        }
    }
    // "the second object from the left": clear gaps on both sides of the second
    let mut by_u: Vec<&Seen> = seen.iter().collect();
    by_u.sort_by(|a, b| a.u.total_cmp(&b.u));
    if by_u.len() >= 3
        && by_u[1].u - by_u[0].u > SIDE_GAP_PX
        && by_u[2].u - by_u[1].u > SIDE_GAP_PX
        && let Some(id) = pick(Some(by_u[1].id))
    {
        out.push(("spatial", "the second object from the left".to_string(), id));
    }
    out
}

fn gaussian(rng: &mut ChaCha8Rng) -> f64 {
    // Box–Muller
    let u1: f64 = rng.random_range(f64::EPSILON..1.0);
    let u2: f64 = rng.random_range(0.0..1.0);
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// An episode worth drawing.
struct Picture {
    rgb: RgbImage,
    target: Target,
    correct: bool,
    caption: String,
    landmarks: Option<[Point2<f64>; NUM_LANDMARKS]>,
    ray: Option<(Point2<f64>, Point2<f64>)>,
}

fn to_image(rgb: &RgbImage) -> Result<image::RgbImage> {
    let (w, h) = rgb.size();
    image::RgbImage::from_raw(w, h, rgb.as_bytes().to_vec()).context("image buffer size")
}

fn draw_picture(p: &Picture, path: &Path) -> Result<()> {
    let mut rgb = p.rgb.clone();
    if let Some((a, b)) = p.ray {
        draw_line(&mut rgb, (a.x, a.y), (b.x, b.y), [255, 255, 0], 2);
    }
    let mut img = to_image(&rgb)?;
    let (w, h) = (img.width(), img.height());
    let colour = if p.correct { [0, 230, 0] } else { [255, 0, 0] };
    let m = &p.target.mask;
    for (u, v) in m.pixels() {
        let edge = [(-1i64, 0i64), (1, 0), (0, -1), (0, 1)]
            .iter()
            .any(|(du, dv)| {
                let (x, y) = (i64::from(u) + du, i64::from(v) + dv);
                x < 0
                    || y < 0
                    || x >= i64::from(w)
                    || y >= i64::from(h)
                    || !m.get(x as u32, y as u32)
            });
        if edge {
            for (du, dv) in [(0, 0), (1, 0), (0, 1), (-1, 0), (0, -1)] {
                let (x, y) = (i64::from(u) + du, i64::from(v) + dv);
                if x >= 0 && y >= 0 && x < i64::from(w) && y < i64::from(h) {
                    img.put_pixel(x as u32, y as u32, image::Rgb(colour));
                }
            }
        }
    }
    if let Some(lm) = &p.landmarks {
        for (i, q) in lm.iter().enumerate() {
            let c = if (5..=8).contains(&i) {
                [0, 255, 255]
            } else {
                [0, 90, 255]
            };
            for du in -2i64..=2 {
                for dv in -2i64..=2 {
                    let (x, y) = (q.x.round() as i64 + du, q.y.round() as i64 + dv);
                    if x >= 0 && y >= 0 && x < i64::from(w) && y < i64::from(h) {
                        img.put_pixel(x as u32, y as u32, image::Rgb(c));
                    }
                }
            }
        }
    }
    for (dx, dy, c) in [(1, 1, [0, 0, 0]), (0, 0, [255, 255, 255])] {
        common::draw_text(&mut img, 8 + dx, 8 + dy, &p.caption.to_uppercase(), c, 2);
    }
    img.save(path)
        .with_context(|| format!("writing {}", path.display()))
}

fn draw_rates(rows: &[(String, &Tally)], path: &Path) -> Result<()> {
    let (w, row_h) = (960u32, 34u32);
    let h = row_h * rows.len() as u32 + 40;
    let mut img = image::RgbImage::from_pixel(w, h, image::Rgb([255, 255, 255]));
    common::draw_text(&mut img, 10, 10, "CORRECT-TARGET RATE", [0, 0, 0], 2);
    for (k, (name, t)) in rows.iter().enumerate() {
        let y = 40 + k as u32 * row_h;
        common::draw_text(
            &mut img,
            10,
            i64::from(y) + 8,
            &name.to_uppercase(),
            [0, 0, 0],
            2,
        );
        let x0 = 400u32;
        let len = (t.rate() * f64::from(w - x0 - 190)).round() as u32;
        for x in x0..x0 + len {
            for yy in y + 4..y + row_h - 6 {
                img.put_pixel(x, yy, image::Rgb([60, 120, 200]));
            }
        }
        let label = format!("{:.1}% OF {}", 100.0 * t.rate(), t.episodes);
        common::draw_text(
            &mut img,
            i64::from(x0 + len + 6),
            i64::from(y) + 8,
            &label,
            [0, 0, 0],
            2,
        );
    }
    img.save(path)
        .with_context(|| format!("writing {}", path.display()))
}

fn main() -> Result<()> {
    common::init_tracing();
    let args = Args::parse();
    if args.scenes == 0 {
        bail!("--scenes is 0: the benchmark needs at least one scene");
    }
    for (name, v) in [
        ("--click-noise-px", args.click_noise_px),
        ("--landmark-sigma-px", args.landmark_sigma_px),
    ] {
        if !(v.is_finite() && v >= 0.0) {
            bail!("{name} must be finite and >= 0 pixels (0: no noise), got {v}");
        }
    }
    let intrinsics = CameraIntrinsics::d435_640x480();
    let scene_params = SceneParams {
        min_objects: 4,
        max_objects: 8,
        spread: 0.17,
        ..SceneParams::default()
    };
    let sensor = SensorModel::default();
    let hand_params = HandParams::default();
    let click = ClickGuidance::default();
    let language = LanguageGuidance::default();
    let mediapipe = if args.no_mediapipe {
        None
    } else {
        Some(
            MediaPipeHands::new(MediaPipeConfig::for_tabletop())
                .context("loading the MediaPipe hand models (pass --no-mediapipe to skip)")?,
        )
    };

    let mut tallies: BTreeMap<&str, Tally> = BTreeMap::new();
    let mut by_template: BTreeMap<&str, Tally> = BTreeMap::new();
    let mut presences: Vec<f64> = Vec::new();
    let mut mediapipe_found = 0usize;
    let (mut pointing_pic, mut language_pic): (Option<Picture>, Option<Picture>) = (None, None);
    let mut rng = ChaCha8Rng::seed_from_u64(args.seed ^ 0x6775_6964);

    let bar = common::progress(args.scenes, "scenes")?;
    for seed in args.seed..args.seed + args.scenes {
        let scene = TabletopScene::generate(seed, &scene_params)?;
        let camera_pose = sample_camera_pose(seed, &ViewParams::default())?;
        let clean = render_with_hand(&scene, &intrinsics, &camera_pose, None)?;
        let frame = sensor.apply(&clean.frame, seed)?;
        let labels = &clean.labels;
        let seen = seen_objects(&scene, labels, &camera_pose);

        // click
        for s in seen.iter().filter(|s| s.visible_px >= MIN_TARGET_PX) {
            let Some(((u, v), _)) = visible_center(labels, s.id) else {
                continue;
            };
            let n = args.click_noise_px;
            let cue = Cue::pixel(
                f64::from(u) + rng.random_range(-n..=n),
                f64::from(v) + rng.random_range(-n..=n),
            );
            let (res, ms) = timed(|| click.locate(&frame, &cue));
            let t = tallies.entry("click").or_default();
            match res {
                Ok(target) => t.add(MaskScore::of(&target.mask, labels, s.id), ms),
                Err(e) => t.add_error(&e, ms),
            }
        }

        // language
        for (kind, text, id) in language_templates(&seen, seed) {
            let (res, ms) = timed(|| language.locate(&frame, &Cue::text(text.clone())));
            for t in [
                tallies.entry("language").or_default(),
                by_template.entry(kind).or_default(),
            ] {
                match &res {
                    Ok(target) => t.add(MaskScore::of(&target.mask, labels, id), ms),
                    Err(e) => t.add_error(e, ms),
                }
            }
            if language_pic.is_none()
                && kind == "colour+category"
                && let Ok(target) = &res
            {
                language_pic = Some(Picture {
                    rgb: frame.rgb().clone(),
                    correct: MaskScore::of(&target.mask, labels, id).correct(),
                    target: target.clone(),
                    caption: format!("\"{text}\""),
                    landmarks: None,
                    ray: None,
                });
            }
        }

        // pointing
        let mut placed = 0;
        for s in seen.iter().filter(|s| s.visible_px >= MIN_TARGET_PX) {
            if placed == POINTING_PER_SCENE {
                break;
            }
            let Some(aim) = scene.object(s.id).and_then(|o| o.top_center().ok()) else {
                continue;
            };
            let Some(hand) = (0..PLACEMENT_TRIES)
                .filter_map(|k| {
                    PointingHand::for_view(
                        aim,
                        &camera_pose,
                        &intrinsics,
                        &hand_params,
                        seed * 16 + k,
                    )
                })
                .find(|h| matches!(h.intersects_scene(&scene), Ok(false)))
            else {
                continue;
            };
            placed += 1;
            let with_hand = render_with_hand(&scene, &intrinsics, &camera_pose, Some(&hand))?;
            let hframe: RgbdFrame = sensor.apply(&with_hand.frame, seed ^ 0x68)?;
            let hlabels = &with_hand.labels;

            // ground-truth keypoints with noise
            let truth = hand.keypoints_in_image(&intrinsics, &camera_pose);
            if let Some(points) = truth.iter().copied().collect::<Option<Vec<Point2<f64>>>>() {
                let sigma = args.landmark_sigma_px;
                let noisy: Vec<Point2<f64>> = points
                    .iter()
                    .map(|p| {
                        Point2::new(
                            p.x + sigma * gaussian(&mut rng),
                            p.y + sigma * gaussian(&mut rng),
                        )
                    })
                    .collect();
                let lm: [Point2<f64>; NUM_LANDMARKS] = noisy
                    .try_into()
                    .map_err(|_| anyhow::anyhow!("21 keypoints"))?;
                let fixed = FixedLandmarks::from_image_points(lm)?;
                let plugin = PointingGuidance::new(PointingConfig::default(), Arc::new(fixed))?;
                let (res, ms) = timed(|| plugin.locate(&hframe, &Cue::Gesture));
                let t = tallies.entry("pointing-keypoints").or_default();
                match res {
                    Ok(target) => t.add(MaskScore::of(&target.mask, hlabels, s.id), ms),
                    Err(e) => t.add_error(&e, ms),
                }
            }

            // end to end from the image
            // (the landmarks are read once, then handed to the plugin: the same work as
            // `PointingGuidance::new(config, mediapipe).locate`, timed as the sum)
            if let Some(landmarker) = &mediapipe {
                let (hands, ms_landmarks) = timed(|| landmarker.landmarks(hframe.rgb()));
                let hands: Vec<Hand> = hands?;
                let plugin = PointingGuidance::new(
                    PointingConfig::default(),
                    Arc::new(FixedLandmarks::new(hands.clone())),
                )?;
                let (res, ms_locate) = timed(|| plugin.locate(&hframe, &Cue::Gesture));
                let ms = ms_landmarks + ms_locate;
                if let Some(h) = hands.first() {
                    mediapipe_found += 1;
                    presences.push(h.presence);
                }
                let t = tallies.entry("pointing-image").or_default();
                match res {
                    Ok(target) => {
                        let score = MaskScore::of(&target.mask, hlabels, s.id);
                        let correct = score.correct();
                        t.add(score, ms);
                        if pointing_pic.as_ref().is_none_or(|p| !p.correct && correct) {
                            let ray = plugin.ray_from_hand(&hframe).ok().and_then(|(ray, _)| {
                                let k = hframe.intrinsics();
                                let hit = target.seeds.first()?;
                                Some((k.project(&ray.origin)?, k.project(hit)?))
                            });
                            pointing_pic = Some(Picture {
                                rgb: hframe.rgb().clone(),
                                target,
                                correct,
                                caption: "pointing (mediapipe)".to_string(),
                                landmarks: hands.first().map(|h| h.landmarks),
                                ray,
                            });
                        }
                    }
                    Err(e) => t.add_error(&e, ms),
                }
            }
        }
        bar.inc(1);
    }
    bar.finish_and_clear();

    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    if let Some(p) = &pointing_pic {
        draw_picture(p, &args.out.join("pointing.png"))?;
    }
    if let Some(p) = &language_pic {
        draw_picture(p, &args.out.join("language.png"))?;
    }
    let order = ["click", "pointing-keypoints", "pointing-image", "language"];
    let mut rows: Vec<(String, &Tally)> = order
        .iter()
        .filter_map(|m| tallies.get(m).map(|t| (m.to_string(), t)))
        .collect();
    rows.extend(
        by_template
            .iter()
            .map(|(k, t)| (format!("  language: {k}"), t)),
    );
    draw_rates(&rows, &args.out.join("rates.png"))?;

    if args.json {
        for m in order {
            if let Some(t) = tallies.get(m) {
                println!(
                    "{}",
                    serde_json::json!({
                        "modality": m,
                        "episodes": t.episodes,
                        "correct_rate": t.rate(),
                        "mask_precision": t.mean_precision(),
                        "mask_iou": t.mean_iou(),
                        "ms_per_call": t.ms_per_call(),
                    })
                );
            }
        }
    } else {
        println!(
            "{} scenes from seed {}, click noise ±{} px, landmark noise σ = {} px",
            args.scenes, args.seed, args.click_noise_px, args.landmark_sigma_px
        );
        println!(
            "{:<28} {:>8} {:>9} {:>10} {:>9} {:>11}  errors",
            "modality", "episodes", "correct", "precision", "IoU", "ms/call"
        );
        for (name, t) in &rows {
            let errors: Vec<String> = t.errors.iter().map(|(k, n)| format!("{n}× {k}")).collect();
            println!(
                "{name:<28} {:>8} {:>8.1}% {:>10.3} {:>9.3} {:>11.1}  {}",
                t.episodes,
                100.0 * t.rate(),
                t.mean_precision(),
                t.mean_iou(),
                t.ms_per_call(),
                errors.join("; ")
            );
            if args.verbose {
                for m in &t.messages {
                    println!("    {m}");
                }
            }
        }
        if !presences.is_empty() {
            let mut p = presences.clone();
            p.sort_by(f64::total_cmp);
            let above = p.iter().filter(|&&x| x >= 0.8).count();
            println!(
                "MediaPipe on the rendered hands: a hand found in {mediapipe_found} of {} renders; presence median {:.3}, min {:.3}, ≥ 0.8 in {above}",
                tallies.get("pointing-image").map_or(0, |t| t.episodes),
                p[p.len() / 2],
                p[0],
            );
        }
        println!("pictures in {}", args.out.display());
    }
    Ok(())
}
