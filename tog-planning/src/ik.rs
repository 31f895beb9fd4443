//! QP differential inverse kinematics with clarabel, in the manner of pink and mink.
//!
//! Each iteration solves, for the step `dq` of the joints that move the link,
//!
//! ```text
//! min  ½ ‖J dq − g·e‖²_W + ½ λ ‖dq‖² + ½ μ ‖q + dq − q_posture‖²
//! s.t. max(lower − q, −v_max·dt) ≤ dq ≤ min(upper − q, v_max·dt)
//! ```
//!
//! (plus, optionally, linear rows `c·dq ≤ u` from a [`StepConstraints`], e.g. the
//! collision velocity dampers of [`crate::collision::CollisionDampers`])
//! with `e` the pose error (position, and the rotation vector of `R_target · Rᵀ`, base
//! frame), `W = diag(1, 1, 1, w_o, w_o, w_o)`, `λ = λ₀ + λ_e‖e‖²` (Levenberg–Marquardt
//! damping, which keeps steps sane near singularities), a small posture term `μ` towards
//! `q_posture` (the start by default), joint position limits and velocity limits × `dt`.
//! The QP's unconstrained minimiser is tried first: when it satisfies the bounds it is
//! the QP's optimum (the problem is convex) and clarabel is not called; otherwise
//! clarabel solves the bounded QP. The loop stops when the position error is within
//! `position_tolerance` and the angle within `angle_tolerance` (1 mm, 0.5° by default).
//! With `restarts > 0`, a solve that does not converge from the start is retried from
//! that many other starts (a fixed pseudo-random sequence inside the joint limits, so
//! results are reproducible), as TRAC-IK does; the first converged one is returned.
//!
//! Not converging is an outcome ([`IkOutcome`]), not an error: `Err` is for bad input
//! (a non-finite target, a joint vector of the wrong length, an unknown link).

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus,
};
use std::f64::consts::PI;

use nalgebra::{DMatrix, DVector, Isometry3, Matrix6, Vector6};
use serde::{Deserialize, Serialize};
use tog_core::{Error, Result};

use crate::robot::RobotModel;

/// Settings of [`QpIk`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IkConfig {
    /// Converged when the position error is below this, metres.
    pub position_tolerance: f64,
    /// ... and the orientation error below this, radians.
    pub angle_tolerance: f64,
    /// Iterations before giving up.
    pub max_iterations: usize,
    /// Time step of one iteration, seconds: each joint moves at most `v_max · dt`.
    pub dt: f64,
    /// Fraction of the pose error asked for per iteration.
    pub gain: f64,
    /// Weight of the orientation error against the position error, m/rad.
    pub orientation_weight: f64,
    /// Constant damping λ₀.
    pub damping: f64,
    /// Error-scaled damping λ_e (λ = λ₀ + λ_e ‖e‖²).
    pub error_damping: f64,
    /// Posture weight μ.
    pub posture_weight: f64,
    /// Extra starts tried after a failed solve from the given start.
    pub restarts: usize,
}

impl Default for IkConfig {
    fn default() -> Self {
        Self {
            position_tolerance: 1e-3,
            angle_tolerance: 0.5f64.to_radians(),
            max_iterations: 300,
            dt: 0.1,
            gain: 1.0,
            orientation_weight: 0.3,
            damping: 1e-6,
            error_damping: 1e-3,
            posture_weight: 1e-6,
            restarts: 0,
        }
    }
}

impl IkConfig {
    /// Checks the values.
    pub fn validate(&self) -> Result<()> {
        let positive = |v: f64| v.is_finite() && v > 0.0;
        let nonneg = |v: f64| v.is_finite() && v >= 0.0;
        if positive(self.position_tolerance)
            && positive(self.angle_tolerance)
            && self.max_iterations > 0
            && positive(self.dt)
            && positive(self.gain)
            && self.gain <= 1.0
            && positive(self.orientation_weight)
            && nonneg(self.damping)
            && nonneg(self.error_damping)
            && nonneg(self.posture_weight)
        {
            Ok(())
        } else {
            Err(Error::Config {
                plugin: "qp-ik".into(),
                reason: format!(
                    "tolerances, dt, gain (<= 1) and orientation_weight must be > 0, max_iterations >= 1, the weights >= 0; got {self:?}"
                ),
            })
        }
    }
}

/// How an IK solve ended.
#[derive(Clone, Debug, PartialEq)]
pub enum IkOutcome {
    /// Within both tolerances.
    Converged,
    /// `max_iterations` ran out.
    MaxIterations,
    /// The steps became negligible away from the target (a joint limit or a local
    /// minimum holds the arm back).
    Stalled,
    /// The QP could not be solved (a start outside the joint limits, a solver failure).
    Infeasible {
        /// Why.
        reason: String,
    },
}

/// The result of [`QpIk::solve`].
#[derive(Clone, Debug, PartialEq)]
pub struct IkSolution {
    /// How it ended.
    pub outcome: IkOutcome,
    /// The last joint vector (every degree of freedom, the others unchanged).
    pub q: Vec<f64>,
    /// Position error at `q`, metres.
    pub position_error: f64,
    /// Orientation error at `q`, radians.
    pub angle_error: f64,
    /// Iterations run.
    pub iterations: usize,
    /// Iterations that needed clarabel (a bound was active).
    pub qp_solves: usize,
    /// Starts tried (1 without restarts).
    pub starts: usize,
    /// Every iterate from the start to `q` when [`SolveOptions::record_path`] was set
    /// (the last start's, after restarts), else empty.
    pub path: Vec<Vec<f64>>,
}

/// One linear row `coefficients · dq ≤ upper` on a step (`coefficients` has one entry per
/// degree of freedom of the robot).
#[derive(Clone, Debug, PartialEq)]
pub struct LinearConstraint {
    /// One per degree of freedom.
    pub coefficients: Vec<f64>,
    /// Right-hand side.
    pub upper: f64,
}

/// Extra rows on each IK step, recomputed at every iterate (collision dampers).
pub trait StepConstraints: Send + Sync {
    /// Rows at joint vector `q` whose link poses are `fk`.
    fn rows(&self, q: &[f64], fk: &crate::robot::LinkPoses) -> Result<Vec<LinearConstraint>>;
}

/// Options of [`QpIk::solve_with`].
#[derive(Clone, Copy, Default)]
pub struct SolveOptions<'c> {
    /// Configuration the posture term pulls towards (default: the start).
    pub posture: Option<&'c [f64]>,
    /// Extra rows per step.
    pub constraints: Option<&'c dyn StepConstraints>,
    /// Keep every iterate in [`IkSolution::path`].
    pub record_path: bool,
    /// Overrides the configured restarts (0 = one start only).
    pub restarts: Option<usize>,
}

impl IkSolution {
    /// Whether it converged.
    pub fn converged(&self) -> bool {
        self.outcome == IkOutcome::Converged
    }
}

/// QP differential IK for one link of a robot (see the [module docs](self)).
#[derive(Clone, Debug)]
pub struct QpIk<'a> {
    robot: &'a RobotModel,
    link: usize,
    config: IkConfig,
    /// Degrees of freedom that move the link.
    active: Vec<usize>,
}

/// Pose error `[position; rotation vector]` of `current` towards `target`, base frame
/// (the rotation vector of the shortest rotation, angle in `[0, π]`).
pub fn pose_error(target: &Isometry3<f64>, current: &Isometry3<f64>) -> Vector6<f64> {
    let p = target.translation.vector - current.translation.vector;
    // the quaternion's angle is an atan2: finite for every pair of rotations, where the
    // matrix's acos((trace − 1) / 2) is NaN once rounding puts the trace above 3
    let r = (target.rotation * current.rotation.inverse()).scaled_axis();
    Vector6::new(p.x, p.y, p.z, r.x, r.y, r.z)
}

impl<'a> QpIk<'a> {
    /// IK for link `link` of `robot`.
    pub fn new(robot: &'a RobotModel, link: &str, config: IkConfig) -> Result<Self> {
        config.validate()?;
        let l = robot.require_link(link)?;
        // the degrees of freedom on the path from the root to the link
        let mut active = Vec::new();
        let mut cur = l;
        while let Some(j) = robot.links()[cur].parent_joint {
            let joint = &robot.joints()[j];
            if let Some(d) = joint.dof.or(joint.mimic.map(|m| m.dof))
                && !active.contains(&d)
            {
                active.push(d);
            }
            cur = joint.parent;
        }
        active.sort_unstable();
        Ok(Self {
            robot,
            link: l,
            config,
            active,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &IkConfig {
        &self.config
    }

    /// Degrees of freedom that move the link, ascending.
    pub fn active_dofs(&self) -> &[usize] {
        &self.active
    }

    /// Drives the link from `q0` to `target` (`T_base←link`); `posture` (default `q0`)
    /// is the configuration the small posture term pulls towards.
    pub fn solve(
        &self,
        target: &Isometry3<f64>,
        q0: &[f64],
        posture: Option<&[f64]>,
    ) -> Result<IkSolution> {
        self.solve_with(
            target,
            q0,
            &SolveOptions {
                posture,
                ..SolveOptions::default()
            },
        )
    }

    /// [`QpIk::solve`] with extra rows, a recorded path, or other restarts.
    pub fn solve_with(
        &self,
        target: &Isometry3<f64>,
        q0: &[f64],
        opts: &SolveOptions<'_>,
    ) -> Result<IkSolution> {
        let first = self.solve_once(target, q0, opts)?;
        let restarts = opts.restarts.unwrap_or(self.config.restarts);
        // a start outside the limits is the caller's to fix, not a reason to wander
        let bad_start =
            matches!(first.outcome, IkOutcome::Infeasible { .. }) && first.iterations == 0;
        if first.converged() || restarts == 0 || bad_start {
            return Ok(first);
        }
        let limits = self.robot.dof_limits();
        let mut rng = SplitMix64(0x5eed);
        let (mut iterations, mut qp_solves) = (first.iterations, first.qp_solves);
        let mut best = first;
        let mut starts = 1;
        while starts <= restarts && !best.converged() {
            let mut q = q0.to_vec();
            for &d in &self.active {
                let (lo, hi) = (limits[d].lower.max(-PI), limits[d].upper.min(PI));
                q[d] = lo + (hi - lo) * rng.next_unit();
            }
            let sol = self.solve_once(target, &q, opts)?;
            starts += 1;
            iterations += sol.iterations;
            qp_solves += sol.qp_solves;
            if sol.converged() || sol.position_error < best.position_error {
                best = sol;
            }
        }
        best.iterations = iterations;
        best.qp_solves = qp_solves;
        best.starts = starts;
        Ok(best)
    }

    fn solve_once(
        &self,
        target: &Isometry3<f64>,
        q0: &[f64],
        opts: &SolveOptions<'_>,
    ) -> Result<IkSolution> {
        let posture = opts.posture;
        if !(target.translation.vector.iter().all(|v| v.is_finite())
            && target.rotation.coords.iter().all(|v| v.is_finite()))
        {
            return Err(Error::invalid_argument(
                "target",
                "the target pose must be finite",
            ));
        }
        let fk0 = self.robot.forward_kinematics(q0)?;
        let posture = posture.unwrap_or(q0);
        if posture.len() != q0.len() || posture.iter().any(|v| !v.is_finite()) {
            return Err(Error::invalid_argument(
                "posture",
                format!("needs {} finite values", q0.len()),
            ));
        }
        let c = &self.config;
        let limits = self.robot.dof_limits();
        let n = self.active.len();
        let mut q = q0.to_vec();
        let mut pose = fk0.poses[self.link];
        let mut fk = fk0;
        let mut qp_solves = 0;
        let mut workspace = QpWorkspace::default();
        let w = Vector6::new(
            1.0,
            1.0,
            1.0,
            c.orientation_weight,
            c.orientation_weight,
            c.orientation_weight,
        );
        let wm = Matrix6::from_diagonal(&w);
        let mut path = Vec::new();
        if opts.record_path {
            path.push(q.clone());
        }
        let finish = |outcome, q: Vec<f64>, pose: &Isometry3<f64>, it, qp_solves, path| {
            let e = pose_error(target, pose);
            IkSolution {
                outcome,
                q,
                position_error: e.fixed_rows::<3>(0).norm(),
                angle_error: e.fixed_rows::<3>(3).norm(),
                iterations: it,
                qp_solves,
                starts: 1,
                path,
            }
        };
        if let Some(&d) = self
            .active
            .iter()
            .find(|&&d| q[d] < limits[d].lower - 1e-9 || q[d] > limits[d].upper + 1e-9)
        {
            let reason = format!(
                "the start has joint `{}` at {:.4}, outside [{:.4}, {:.4}]",
                self.robot.dof_names()[d],
                q[d],
                limits[d].lower,
                limits[d].upper
            );
            return Ok(finish(
                IkOutcome::Infeasible { reason },
                q,
                &pose,
                0,
                0,
                path,
            ));
        }
        for it in 0..c.max_iterations {
            let e = pose_error(target, &pose);
            if e.fixed_rows::<3>(0).norm() <= c.position_tolerance
                && e.fixed_rows::<3>(3).norm() <= c.angle_tolerance
            {
                return Ok(finish(IkOutcome::Converged, q, &pose, it, qp_solves, path));
            }
            let jac_full = self.robot.jacobian_from(&fk, self.link)?;
            let jac = DMatrix::from_fn(6, n, |r, k| jac_full[(r, self.active[k])]);
            let ew = e * c.gain;
            let lambda = c.damping + c.error_damping * e.component_mul(&w).norm_squared();
            let jt_w = jac.transpose() * DMatrix::from_column_slice(6, 6, wm.as_slice());
            let mut p = &jt_w * &jac;
            for k in 0..n {
                p[(k, k)] += lambda + c.posture_weight;
            }
            let mut g = -(&jt_w * DVector::from_column_slice(ew.as_slice()));
            for (k, &d) in self.active.iter().enumerate() {
                g[k] += c.posture_weight * (q[d] - posture[d]);
            }
            let (lb, ub): (Vec<f64>, Vec<f64>) = self
                .active
                .iter()
                .map(|&d| {
                    let step = limits[d].velocity * c.dt;
                    (
                        (limits[d].lower - q[d]).max(-step).min(0.0),
                        (limits[d].upper - q[d]).min(step).max(0.0),
                    )
                })
                .unzip();
            let rows: Vec<(Vec<f64>, f64)> = match opts.constraints {
                Some(c) => c
                    .rows(&q, &fk)?
                    .into_iter()
                    .map(|r| {
                        let coef = self
                            .active
                            .iter()
                            .map(|&d| r.coefficients.get(d).copied().unwrap_or(0.0))
                            .collect();
                        (coef, r.upper)
                    })
                    .collect(),
                None => Vec::new(),
            };
            let satisfies = |x: &DVector<f64>| {
                (0..n).all(|k| x[k] >= lb[k] && x[k] <= ub[k])
                    && rows.iter().all(|(c, u)| {
                        c.iter().zip(x.iter()).map(|(a, b)| a * b).sum::<f64>() <= *u + 1e-12
                    })
            };
            // the unconstrained minimiser, when it satisfies every row, is the QP's
            let dq = match p.clone().cholesky().map(|ch| ch.solve(&(-&g))) {
                Some(x) if satisfies(&x) => x,
                _ => {
                    qp_solves += 1;
                    match workspace.solve(&p, &g, &lb, &ub, &rows) {
                        Ok(x) => x,
                        Err(reason) => {
                            return Ok(finish(
                                IkOutcome::Infeasible { reason },
                                q,
                                &pose,
                                it,
                                qp_solves,
                                path,
                            ));
                        }
                    }
                }
            };
            for (k, &d) in self.active.iter().enumerate() {
                q[d] = (q[d] + dq[k]).clamp(limits[d].lower, limits[d].upper);
            }
            fk = self.robot.forward_kinematics(&q)?;
            pose = fk.poses[self.link];
            if opts.record_path {
                path.push(q.clone());
            }
            if dq.amax() < 1e-10 {
                return Ok(finish(
                    IkOutcome::Stalled,
                    q,
                    &pose,
                    it + 1,
                    qp_solves,
                    path,
                ));
            }
        }
        let e = pose_error(target, &pose);
        let outcome = if e.fixed_rows::<3>(0).norm() <= c.position_tolerance
            && e.fixed_rows::<3>(3).norm() <= c.angle_tolerance
        {
            IkOutcome::Converged
        } else {
            IkOutcome::MaxIterations
        };
        Ok(finish(outcome, q, &pose, c.max_iterations, qp_solves, path))
    }
}

/// A small deterministic generator for restart seeds (no `rand` dependency).
struct SplitMix64(u64);

impl SplitMix64 {
    fn next_unit(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Clarabel for the steps of one solve: `min ½ xᵀPx + gᵀx` s.t. `lb ≤ x ≤ ub` and
/// `cᵢ·x ≤ uᵢ`. The solver is built once and its data updated for the next step (the
/// sparsity is fixed: P's dense upper triangle, A = [I; −I; C] with C dense), until the
/// number of rows changes.
#[derive(Default)]
struct QpWorkspace {
    solver: Option<DefaultSolver<f64>>,
    rows: usize,
}

impl QpWorkspace {
    fn solve(
        &mut self,
        p: &DMatrix<f64>,
        g: &DVector<f64>,
        lb: &[f64],
        ub: &[f64],
        rows: &[(Vec<f64>, f64)],
    ) -> std::result::Result<DVector<f64>, String> {
        let n = g.len();
        let m = rows.len();
        let b: Vec<f64> = ub
            .iter()
            .copied()
            .chain(lb.iter().map(|v| -v))
            .chain(rows.iter().map(|r| r.1))
            .collect();
        // P's upper triangle, column by column
        let p_vals: Vec<f64> = (0..n)
            .flat_map(|c| (0..=c).map(move |r| (r, c)))
            .map(|(r, c)| p[(r, c)])
            .collect();
        // A's columns: +1 at k, −1 at n + k, then the rows' coefficients
        let a_vals: Vec<f64> = (0..n)
            .flat_map(|k| {
                [1.0, -1.0]
                    .into_iter()
                    .chain(rows.iter().map(move |r| r.0[k]))
            })
            .collect();
        let reuse = self.solver.is_some() && self.rows == m;
        if reuse {
            let solver = self.solver.as_mut().expect("checked");
            let upd = solver
                .update_P(&p_vals)
                .and_then(|_| solver.update_q(&g.as_slice().to_vec()))
                .and_then(|_| solver.update_A(&a_vals))
                .and_then(|_| solver.update_b(&b));
            if let Err(e) = upd {
                return Err(format!("clarabel data update: {e:?}"));
            }
        } else {
            let mut colptr = vec![0];
            let mut rowval = Vec::new();
            for c in 0..n {
                rowval.extend(0..=c);
                colptr.push(rowval.len());
            }
            let pm = CscMatrix::new(n, n, colptr, rowval, p_vals);
            let mut colptr = vec![0];
            let mut rowval = Vec::new();
            for k in 0..n {
                rowval.push(k);
                rowval.push(n + k);
                rowval.extend((0..m).map(|r| 2 * n + r));
                colptr.push(rowval.len());
            }
            let am = CscMatrix::new(2 * n + m, n, colptr, rowval, a_vals);
            // a step of a few dozen variables: no equilibration (it would make data
            // updates rescale) or presolve, tolerances well below what one step needs
            let settings = DefaultSettingsBuilder::default()
                .verbose(false)
                .max_iter(100)
                .equilibrate_enable(false)
                .presolve_enable(false)
                .input_sparse_dropzeros(false)
                .tol_gap_abs(1e-7)
                .tol_gap_rel(1e-7)
                .tol_feas(1e-7)
                .build()
                .map_err(|e| format!("clarabel settings: {e}"))?;
            let cones = [NonnegativeConeT(2 * n + m)];
            let solver = DefaultSolver::new(&pm, g.as_slice(), &am, &b, &cones, settings)
                .map_err(|e| format!("clarabel rejected the QP: {e}"))?;
            self.solver = Some(solver);
            self.rows = m;
        }
        let solver = self.solver.as_mut().expect("set above");
        solver.solve();
        match solver.solution.status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => {
                Ok(DVector::from_vec(solver.solution.x.clone()))
            }
            s => {
                // a failed solve leaves the iterates anywhere: start afresh next time
                self.solver = None;
                Err(format!("clarabel: {s:?}"))
            }
        }
    }
}
