//! What the planning and picking tests share: a rendered scene's first well visible
//! object clicked, antipodal grasps on it, and the pick planned from the frame.

use tog::core::{AntipodalDetector, CameraIntrinsics, GraspDetector, GraspSet, Mask, RgbdFrame};
use tog::guidance::{Cue, Guidance};
use tog::planning::{GraspPlan, PlanRequest, Planner, PlanningScene, QpPlanner, RobotState};
use tog::plugins::ClickGuidance;
use tog::sim::{
    SceneParams, TabletopScene, ViewParams, first_visible, render, robot_base_pose,
    sample_camera_pose,
};

/// The UR5e's ready pose.
pub const HOME: [f64; 7] = tog::planning::UR5E_READY;

/// A scene, the clicked object and its plan.
pub struct Episode {
    /// The scene (world frame).
    pub scene: TabletopScene,
    /// The clicked object.
    pub target: u16,
    /// What `planner` made of the antipodal grasps on it.
    pub plan: GraspPlan,
    /// The rendered frame, with its camera pose (this and the next two: the picking
    /// test's recording).
    #[allow(dead_code)]
    pub frame: RgbdFrame,
    /// The clicked target's mask.
    #[allow(dead_code)]
    pub mask: Mask,
    /// The antipodal grasps, camera frame.
    #[allow(dead_code)]
    pub grasps: GraspSet,
}

/// Scene `seed` rendered from its camera, its first object showing ≥ 400 pixels clicked,
/// antipodal grasps detected and planned by `planner` for the robot at
/// `robot_base_pose()`.
pub fn plan_seed(seed: u64, planner: &QpPlanner) -> Episode {
    let scene = TabletopScene::generate(seed, &SceneParams::default()).expect("valid params");
    let camera = sample_camera_pose(seed, &ViewParams::default()).expect("valid view");
    let out = render(&scene, &CameraIntrinsics::d435_640x480(), &camera).expect("renders");
    let world_to_base = robot_base_pose().inverse();
    let camera_to_base = world_to_base * camera;
    let frame = out.frame.clone().with_camera_to_base(camera_to_base);
    let (id, (u, v)) = first_visible(&scene, &out.labels, 400).expect("some object is visible");
    let target = ClickGuidance::default()
        .locate(&frame, &Cue::pixel(f64::from(u), f64::from(v)))
        .expect("click on a visible object");
    let grasps = AntipodalDetector::default()
        .detect(&frame, &target)
        .expect("valid target");
    let planning_scene = PlanningScene::from_frame(
        &frame,
        Some(&target.mask),
        vec![scene.table_obstacle(&world_to_base)],
    )
    .expect("extrinsics");
    let plan = planner
        .plan(&PlanRequest {
            grasps: &grasps,
            camera_to_base: &camera_to_base,
            state: &RobotState::of(planner.robot(), &HOME),
            scene: &planning_scene,
        })
        .expect("a valid request");
    Episode {
        scene,
        target: id,
        plan,
        frame,
        mask: target.mask,
        grasps,
    }
}
