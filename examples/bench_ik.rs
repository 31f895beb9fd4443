//! IK benchmark: TOG's QP IK against pink (QP IK on Pinocchio) and ikpy (SciPy least
//! squares) on the UR5e + 2F-85, same targets, same start, same tolerances, one run.
//!
//! Targets are the tcp poses of random joint configurations (each arm joint uniform in
//! its limits clipped to ±π), so every target is reachable; every solve starts from the
//! same ready pose and must reach 1 mm and 0.5°. Every solver's answer is checked with
//! TOG's forward kinematics (the URDF both sides load is the shipped one), so "success"
//! means the same thing for all three. pink and ikpy run in
//! `python/ik_baselines.py` (venv: `scripts/setup-ik-baselines.sh`); their times are
//! measured inside Python around each solve only.
//!
//! ```sh
//! scripts/setup-ik-baselines.sh
//! cargo run --release --example bench_ik -- --targets 1000 --seed 0
//! cargo run --release --example bench_ik -- --targets 1000 --seed 0 --json
//! ```
//!
//! With `--json`, one line per solver: `{"solver","targets","success_rate","median_ms",
//! "p95_ms"}`; solvers `tog-qp` (with the planner's restarts), `tog-qp-1start` (one
//! start, as pink and ikpy get), `pink`, `ikpy`. A bar chart goes to `--png`. Times are
//! each target's fastest of `--rounds` round-robin runs (default 3).

mod common;

use std::path::PathBuf;
use std::process::Command;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Parser;
use image::{Rgb, RgbImage};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tog::core::nalgebra::Isometry3;
use tog::planning::{IkConfig, PlannerConfig, QpIk, RobotModel, SolveOptions, ik::pose_error};

/// The ready pose every solve starts from (elbow up, tool down).
const HOME: [f64; 7] = tog::planning::UR5E_READY;

#[derive(Parser, Debug)]
#[command(
    about = "Success rate and solve time of TOG's QP IK, pink and ikpy on FK-sampled targets"
)]
struct Args {
    /// Number of targets.
    #[arg(long, default_value_t = 1000)]
    targets: usize,
    /// Seed of the sampled configurations.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// IK time step (each joint moves at most v_max · dt per iteration), seconds; pink
    /// integrates with the same.
    #[arg(long, default_value_t = IkConfig::default().dt)]
    dt: f64,
    /// Iteration limit (per start), also pink's.
    #[arg(long, default_value_t = IkConfig::default().max_iterations)]
    max_iterations: usize,
    /// Restarts of the `tog-qp` row (default: the planner's).
    #[arg(long, default_value_t = PlannerConfig::default().ik.restarts)]
    restarts: usize,
    /// Python of the baselines' venv (default: $TOG_IK_VENV or .venv-ik, bin/python).
    #[arg(long)]
    python: Option<PathBuf>,
    /// Run TOG's solver only.
    #[arg(long)]
    only_tog: bool,
    /// Rounds: every solver runs this many times, round-robin, and each target keeps its
    /// fastest time (this VM's timing noise is ±50 % between seconds; success is the
    /// same every round, the solvers being deterministic).
    #[arg(long, default_value_t = 3)]
    rounds: usize,
    /// One JSON line per solver.
    #[arg(long)]
    json: bool,
    /// Bar chart of the results.
    #[arg(long, default_value = "out/bench_ik.png")]
    png: PathBuf,
}

/// One solver's results.
struct Row {
    solver: String,
    successes: usize,
    ms: Vec<f64>,
    detail: String,
}

impl Row {
    fn rate(&self) -> f64 {
        self.successes as f64 / self.ms.len().max(1) as f64
    }
    fn percentile(&self, p: f64) -> f64 {
        let mut t = self.ms.clone();
        t.sort_by(f64::total_cmp);
        if t.is_empty() {
            return f64::NAN;
        }
        t[((t.len() - 1) as f64 * p).round() as usize]
    }
}

fn within(robot: &RobotModel, q: &[f64], target: &Isometry3<f64>, c: &IkConfig) -> Result<bool> {
    let e = pose_error(target, &robot.link_pose(q, "tcp")?);
    Ok(e.fixed_rows::<3>(0).norm() <= c.position_tolerance
        && e.fixed_rows::<3>(3).norm() <= c.angle_tolerance)
}

fn run_tog(
    robot: &RobotModel,
    targets: &[Isometry3<f64>],
    config: IkConfig,
    restarts: usize,
    name: &str,
) -> Result<Row> {
    let ik = QpIk::new(robot, "tcp", config)?;
    let bar = common::progress(targets.len() as u64, name)?;
    let (mut ok, mut iterations, mut starts) = (0, 0, 0);
    let mut ms = Vec::with_capacity(targets.len());
    let opts = SolveOptions {
        restarts: Some(restarts),
        ..SolveOptions::default()
    };
    for t in targets {
        let t0 = Instant::now();
        let s = ik.solve_with(t, &HOME, &opts)?;
        ms.push(t0.elapsed().as_secs_f64() * 1e3);
        if within(robot, &s.q, t, &config)? {
            ok += 1;
        }
        iterations += s.iterations;
        starts += s.starts;
        bar.inc(1);
    }
    bar.finish_and_clear();
    let n = targets.len().max(1) as f64;
    Ok(Row {
        solver: name.into(),
        successes: ok,
        ms,
        detail: format!(
            "{:.1} iterations, {:.2} starts per target",
            iterations as f64 / n,
            starts as f64 / n
        ),
    })
}

fn baseline_python(args: &Args) -> PathBuf {
    if let Some(p) = &args.python {
        return p.clone();
    }
    let venv = std::env::var_os("TOG_IK_VENV")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(".venv-ik"));
    venv.join("bin").join("python")
}

fn run_python(
    robot: &RobotModel,
    targets: &[Isometry3<f64>],
    config: &IkConfig,
    python: &std::path::Path,
    solver: &str,
) -> Result<Row> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let urdf = root.join("tog-planning/assets/ur5e_2f85.urdf");
    let names: Vec<&str> = robot.dof_names()[..6].to_vec();
    let spec = serde_json::json!({
        "urdf": urdf,
        "base_link": "base_link",
        "tip_link": "tcp",
        "joint_names": names,
        "q0": &HOME[..6],
        "targets": targets.iter().map(|t| {
            let v = t.translation.vector;
            let q = t.rotation.quaternion();
            [v.x, v.y, v.z, q.w, q.i, q.j, q.k]
        }).collect::<Vec<_>>(),
        "position_tolerance": config.position_tolerance,
        "angle_tolerance": config.angle_tolerance,
        "max_iterations": config.max_iterations,
        "dt": config.dt,
        "orientation_weight": config.orientation_weight,
        "posture_weight": config.posture_weight,
    });
    let dir = tempfile::tempdir()?;
    let input = dir.path().join("targets.json");
    std::fs::write(&input, spec.to_string())?;
    tracing::info!(
        solver,
        targets = targets.len(),
        "running python/ik_baselines.py"
    );
    let out = Command::new(python)
        .arg(root.join("python/ik_baselines.py"))
        .arg("--input")
        .arg(&input)
        .arg("--solver")
        .arg(solver)
        .output()
        .with_context(|| {
            format!(
                "could not run {} (create the baselines' venv with scripts/setup-ik-baselines.sh, \
                 or pass --python, or --only-tog)",
                python.display()
            )
        })?;
    if !out.status.success() {
        bail!(
            "python/ik_baselines.py --solver {solver} failed ({}): {}",
            out.status,
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let v: serde_json::Value = serde_json::from_slice(&out.stdout)
        .with_context(|| format!("{solver}: the script's stdout is not one JSON line"))?;
    let qs = v["q"].as_array().context("no q in the output")?;
    let ms: Vec<f64> = v["ms"]
        .as_array()
        .context("no ms in the output")?
        .iter()
        .filter_map(|x| x.as_f64())
        .collect();
    if qs.len() != targets.len() || ms.len() != targets.len() {
        bail!(
            "{solver}: {} answers and {} times for {} targets",
            qs.len(),
            ms.len(),
            targets.len()
        );
    }
    let mut ok = 0;
    for (q, t) in qs.iter().zip(targets) {
        let mut full: Vec<f64> = q
            .as_array()
            .context("q rows are arrays")?
            .iter()
            .map(|x| x.as_f64().unwrap_or(f64::NAN))
            .collect();
        full.resize(robot.dof(), 0.0);
        let limits = robot.dof_limits();
        let inside = full
            .iter()
            .zip(&limits)
            .all(|(x, l)| x.is_finite() && *x >= l.lower - 1e-9 && *x <= l.upper + 1e-9);
        if inside && within(robot, &full, t, config)? {
            ok += 1;
        }
    }
    let version = v["version"].as_str().unwrap_or("?");
    let detail = match v["qp_solver"].as_str() {
        Some(qp) => format!("{solver} {version}, QP {qp}"),
        None => format!("{solver} {version}"),
    };
    Ok(Row {
        solver: solver.into(),
        successes: ok,
        ms,
        detail,
    })
}

fn chart(rows: &[Row], path: &std::path::Path) -> Result<()> {
    let (w, h) = (800u32, 300u32);
    let mut img = RgbImage::from_pixel(w, h, Rgb([255, 255, 255]));
    let colours = [
        [46, 117, 182],
        [120, 170, 220],
        [214, 96, 77],
        [90, 160, 90],
    ];
    let panel = |img: &mut RgbImage, x0: u32, title: &str, values: &[f64], max: f64| {
        common::draw_text(img, x0 as i64 + 10, 10, title, [0, 0, 0], 2);
        let base = h - 40;
        for (i, v) in values.iter().enumerate() {
            let bh = if max > 0.0 {
                ((v / max).clamp(0.0, 1.0) * 200.0) as u32
            } else {
                0
            };
            let x = x0 + 20 + i as u32 * 92;
            for yy in base - bh..base {
                for xx in x..x + 50 {
                    img.put_pixel(xx, yy, Rgb(colours[i % colours.len()]));
                }
            }
            common::draw_text(
                img,
                x as i64,
                (base - bh) as i64 - 12,
                &format!("{v:.2}"),
                [0, 0, 0],
                1,
            );
            let label = rows[i].solver.to_uppercase();
            common::draw_text(img, x as i64, base as i64 + 8, &label, [0, 0, 0], 1);
        }
    };
    let rates: Vec<f64> = rows.iter().map(|r| 100.0 * r.rate()).collect();
    let medians: Vec<f64> = rows.iter().map(|r| r.percentile(0.5)).collect();
    let mmax = medians.iter().copied().fold(0.0, f64::max);
    panel(&mut img, 0, "SUCCESS %", &rates, 100.0);
    panel(&mut img, 400, "MEDIAN MS", &medians, mmax);
    common::save_png(&img, path)
}

fn main() -> Result<()> {
    common::init_tracing();
    let args = Args::parse();
    if args.targets == 0 {
        bail!("--targets is 0: the benchmark needs at least one target");
    }
    let robot = RobotModel::ur5e_2f85();
    let config = IkConfig {
        dt: args.dt,
        max_iterations: args.max_iterations,
        ..IkConfig::default()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(args.seed);
    let limits = robot.dof_limits();
    let targets: Vec<Isometry3<f64>> = (0..args.targets)
        .map(|_| {
            let q: Vec<f64> = (0..robot.dof())
                .map(|i| {
                    if i < 6 {
                        let (lo, hi) = (
                            limits[i].lower.max(-std::f64::consts::PI),
                            limits[i].upper.min(std::f64::consts::PI),
                        );
                        rng.random_range(lo..hi)
                    } else {
                        0.0
                    }
                })
                .collect();
            robot.link_pose(&q, "tcp")
        })
        .collect::<tog::core::Result<_>>()?;

    let python = baseline_python(&args);
    if !args.only_tog && !python.exists() {
        bail!(
            "{} does not exist: create the baselines' venv with scripts/setup-ik-baselines.sh \
             (or pass --python, or --only-tog)",
            python.display()
        );
    }
    let mut rows: Vec<Row> = Vec::new();
    for round in 0..args.rounds.max(1) {
        tracing::info!(round, "round");
        let mut this = vec![
            run_tog(&robot, &targets, config, args.restarts, "tog-qp")?,
            run_tog(&robot, &targets, config, 0, "tog-qp-1start")?,
        ];
        if !args.only_tog {
            for solver in ["pink", "ikpy"] {
                this.push(run_python(&robot, &targets, &config, &python, solver)?);
            }
        }
        if rows.is_empty() {
            rows = this;
        } else {
            for (r, t) in rows.iter_mut().zip(this) {
                if r.successes != t.successes {
                    tracing::warn!(solver = %r.solver, a = r.successes, b = t.successes, "success differs between rounds");
                }
                for (a, b) in r.ms.iter_mut().zip(t.ms) {
                    *a = a.min(b);
                }
            }
        }
    }
    if args.json {
        for r in &rows {
            println!(
                "{}",
                serde_json::json!({
                    "solver": r.solver,
                    "targets": targets.len(),
                    "success_rate": r.rate(),
                    "median_ms": r.percentile(0.5),
                    "p95_ms": r.percentile(0.95),
                })
            );
        }
    } else {
        println!(
            "{} targets (seed {}), tcp of the UR5e + 2F-85, from the ready pose, {} mm / {:.1}°, {} iterations per start, fastest of {} rounds per target",
            targets.len(),
            args.seed,
            config.position_tolerance * 1e3,
            config.angle_tolerance.to_degrees(),
            config.max_iterations,
            args.rounds.max(1)
        );
        println!(
            "| {:<14} | {:>8} | {:>9} | {:>9} | notes",
            "solver", "success", "median ms", "p95 ms"
        );
        for r in &rows {
            println!(
                "| {:<14} | {:>7.1}% | {:>9.3} | {:>9.3} | {}",
                r.solver,
                100.0 * r.rate(),
                r.percentile(0.5),
                r.percentile(0.95),
                r.detail
            );
        }
    }
    chart(&rows, &args.png)?;
    tracing::info!(png = %args.png.display(), "wrote the chart");
    Ok(())
}
