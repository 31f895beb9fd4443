//! IK benchmark: success rate and solve time of TOG's QP IK on the UR5e + 2F-85.
//!
//! Targets are the tcp poses of random joint configurations (uniform in each arm joint's
//! limits, the elbow in ±π, the others in ±π as well so that the targets stay within one
//! turn), so every target is reachable; every solve starts from the same ready pose and
//! must reach 1 mm and 0.5°.
//!
//! ```sh
//! cargo run --release --example bench_ik -- --targets 1000 --seed 0
//! cargo run --release --example bench_ik -- --targets 1000 --seed 0 --json
//! ```
//!
//! With `--json`, one line per solver: `{"solver","targets","success_rate","median_ms",
//! "p95_ms"}`. Only `tog-qp` runs so far: the pink and ikpy columns of the issue need
//! their Python side, which is not written yet.

mod common;

use std::time::Instant;

use anyhow::Result;
use clap::Parser;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tog::planning::{IkConfig, IkOutcome, QpIk, RobotModel};

/// The ready pose every solve starts from (elbow up, tool down).
const HOME: [f64; 7] = [0.0, -1.57, 1.57, -1.57, -1.57, 0.0, 0.0];

#[derive(Parser, Debug)]
#[command(about = "Success rate and solve time of the QP IK on FK-sampled targets")]
struct Args {
    /// Number of targets.
    #[arg(long, default_value_t = 1000)]
    targets: usize,
    /// Seed of the sampled configurations.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// IK time step (each joint moves at most v_max · dt per iteration), seconds.
    #[arg(long, default_value_t = IkConfig::default().dt)]
    dt: f64,
    /// IK iteration limit.
    #[arg(long, default_value_t = IkConfig::default().max_iterations)]
    max_iterations: usize,
    /// One JSON line per solver.
    #[arg(long)]
    json: bool,
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

fn main() -> Result<()> {
    common::init_tracing();
    let args = Args::parse();
    let robot = RobotModel::ur5e_2f85();
    let config = IkConfig {
        dt: args.dt,
        max_iterations: args.max_iterations,
        ..IkConfig::default()
    };
    let ik = QpIk::new(&robot, "tcp", config)?;
    let mut rng = ChaCha8Rng::seed_from_u64(args.seed);
    let limits = robot.dof_limits();
    let targets: Vec<_> = (0..args.targets)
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

    let bar = common::progress(targets.len() as u64, "targets")?;
    let mut times = Vec::with_capacity(targets.len());
    let (mut ok, mut max_iter, mut stalled, mut infeasible, mut iterations, mut qp) =
        (0usize, 0usize, 0usize, 0usize, 0usize, 0usize);
    for t in &targets {
        let t0 = Instant::now();
        let s = ik.solve(t, &HOME, None)?;
        times.push(t0.elapsed().as_secs_f64() * 1e3);
        match s.outcome {
            IkOutcome::Converged => ok += 1,
            IkOutcome::MaxIterations => max_iter += 1,
            IkOutcome::Stalled => stalled += 1,
            IkOutcome::Infeasible { .. } => infeasible += 1,
        }
        iterations += s.iterations;
        qp += s.qp_solves;
        bar.inc(1);
    }
    bar.finish_and_clear();
    times.sort_by(f64::total_cmp);
    let n = targets.len().max(1);
    let rate = ok as f64 / n as f64;
    let (median, p95) = (percentile(&times, 0.5), percentile(&times, 0.95));
    if args.json {
        println!(
            "{}",
            serde_json::json!({
                "solver": "tog-qp",
                "targets": targets.len(),
                "success_rate": rate,
                "median_ms": median,
                "p95_ms": p95,
            })
        );
    } else {
        println!(
            "{} targets (seed {}), tcp of the UR5e + 2F-85, from the ready pose, 1 mm / 0.5°",
            targets.len(),
            args.seed
        );
        println!(
            "{:<8} {:>8} {:>10} {:>10}  outcomes",
            "solver", "success", "median ms", "p95 ms"
        );
        println!(
            "{:<8} {:>7.1}% {:>10.3} {:>10.3}  {ok} converged, {max_iter} max iterations, {stalled} stalled, {infeasible} infeasible; {:.1} iterations and {:.2} clarabel solves per target",
            "tog-qp",
            100.0 * rate,
            median,
            p95,
            iterations as f64 / n as f64,
            qp as f64 / n as f64
        );
        println!("pink, ikpy: not run (their Python side is not written yet)");
    }
    Ok(())
}
