//! The GraspNet-layout writer and tog-core's reader agree, the same seed writes the same
//! bytes, and broken files give typed errors that name the file. Needs DART (settling);
//! skips without it unless `TOG_REQUIRE_DART=1`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use tog_core::Error;
use tog_core::io::graspnet::{GraspNetDataset, SceneSplit};
use tog_sim::dataset::object_split;
use tog_sim::{DatasetParams, DatasetWriter, dart_or_skip};

/// A small but complete configuration: 2 views at 160×90, labels every 2 cm.
fn params() -> DatasetParams {
    let mut p = DatasetParams {
        views: 2,
        ..DatasetParams::default()
    };
    p.intrinsics = p.intrinsics.scaled(160, 90).expect("valid");
    p.annotation.point_spacing = 0.02;
    p
}

fn files(root: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    fn walk(dir: &Path, root: &Path, out: &mut BTreeMap<PathBuf, Vec<u8>>) {
        for e in std::fs::read_dir(dir).expect("dir").flatten() {
            let p = e.path();
            if p.is_dir() {
                walk(&p, root, out);
            } else {
                let rel = p.strip_prefix(root).expect("inside").to_path_buf();
                out.insert(rel, std::fs::read(&p).expect("read"));
            }
        }
    }
    let mut out = BTreeMap::new();
    walk(root, root, &mut out);
    out
}

#[test]
fn written_scenes_read_back_and_are_byte_identical_for_a_seed() {
    if !dart_or_skip("written_scenes_read_back_and_are_byte_identical_for_a_seed") {
        return;
    }
    let (a, b) = (
        tempfile::tempdir().expect("tempdir"),
        tempfile::tempdir().expect("tempdir"),
    );
    for dir in [a.path(), b.path()] {
        let w = DatasetWriter::new(dir, 11, params()).expect("writer");
        w.write_scene(160, &mut |_| {}).expect("scene 160");
    }
    let (fa, fb) = (files(a.path()), files(b.path()));
    assert_eq!(
        fa.keys().collect::<Vec<_>>(),
        fb.keys().collect::<Vec<_>>(),
        "same files"
    );
    for (k, v) in &fa {
        assert!(
            fb[k] == *v,
            "{} differs between two runs of seed 11",
            k.display()
        );
    }
    for must in [
        "scenes/scene_0160/object_id_list.txt",
        "scenes/scene_0160/objects.json",
        "scenes/scene_0160/realsense/rgb/0001.png",
        "scenes/scene_0160/realsense/depth/0001.png",
        "scenes/scene_0160/realsense/label/0001.png",
        "scenes/scene_0160/realsense/meta/0001.mat",
        "scenes/scene_0160/realsense/annotations/0001.xml",
        "scenes/scene_0160/realsense/camK.npy",
        "scenes/scene_0160/realsense/camera_poses.npy",
        "scenes/scene_0160/realsense/cam0_wrt_table.npy",
        "scenes/scene_0160/realsense/targets.json",
        "collision_label/scene_0160/collision_labels.npz",
    ] {
        assert!(fa.contains_key(Path::new(must)), "{must} missing");
    }

    // read it back
    let ds = GraspNetDataset::open(a.path()).expect("open");
    assert_eq!(ds.scene_ids().expect("ids"), vec![160]);
    let scene = ds.scene(160, "realsense").expect("scene");
    assert_eq!(scene.num_views(), 2);
    assert!(
        (scene.camera_poses[0] - tog_core::nalgebra::Matrix4::identity()).amax() < 1e-12,
        "camera_poses[0] = I"
    );
    let info = scene
        .objects_info()
        .expect("json")
        .expect("ours has objects.json");
    for (o, &id) in info.iter().zip(&scene.object_ids) {
        assert_eq!(o.obj_id, id);
        assert_eq!(o.split, object_split(SceneSplit::TestNovel).as_str());
        assert!(tog_sim::model(id as u16).expect("library model").split == tog_sim::Split::Novel);
    }
    // one evaluation target per view, visible enough, and the same as choosing anew
    let targets = scene
        .targets()
        .expect("targets.json")
        .expect("ours has targets");
    assert_eq!(targets.len(), 2, "a target in each view: {targets:?}");
    for t in &targets {
        let label = scene.label(t.ann).expect("label");
        // the label image stores model id + 1
        let px = label
            .as_slice()
            .iter()
            .filter(|&&l| u32::from(l) == t.obj_id + 1)
            .count();
        assert_eq!(px, t.visible_px);
        assert_eq!(label.mask_of(t.obj_id as u16).count(), px);
        assert!(t.visible_px as f64 >= tog_core::io::graspnet::MIN_VISIBLE_FRACTION * 160.0 * 90.0);
    }
    let mut labels = BTreeMap::new();
    for &id in &scene.object_ids {
        labels.insert(id, ds.grasp_labels(id).expect("labels"));
    }
    let collisions = ds.collision_labels(160).expect("collisions");
    assert_eq!(collisions.len(), scene.object_ids.len());
    for ann in 0..2 {
        let frame = scene.frame(ann).expect("frame");
        assert_eq!(frame.size(), (160, 90));
        assert!(frame.depth().valid_count() > 160 * 90 / 2);
        let meta = scene.meta(ann).expect("meta");
        let xml = scene.annotation(ann).expect("xml");
        for (m, o) in meta.poses.iter().zip(&xml) {
            assert!((m - o.pose.to_homogeneous()).amax() < 1e-8);
        }
        let cls: Vec<u32> = scene.object_ids.iter().map(|i| i + 1).collect();
        assert_eq!(meta.cls_indexes, cls);
        let label = scene.label(ann).expect("label");
        assert!(
            label
                .as_slice()
                .iter()
                .all(|&l| l == 0 || cls.contains(&u32::from(l)))
        );
        // every object sits on the table: its pose in the table frame has z ≥ 0 for the
        // lowest point is checked by the physics tests; here the views must agree on it
        let t = scene.camera_to_table(ann).expect("pose");
        for o in &xml {
            let in_table = t * o.pose.to_homogeneous();
            let first = scene.camera_to_table(0).expect("pose")
                * scene.annotation(0).expect("xml")
                    [xml.iter().position(|x| x.obj_id == o.obj_id).expect("same")]
                .pose
                .to_homogeneous();
            assert!(
                (in_table - first).amax() < 1e-8,
                "views disagree on object {}",
                o.obj_id
            );
        }
        let grasps = scene
            .grasps(ann, &labels, &collisions, 0.4)
            .expect("grasps");
        assert!(!grasps.is_empty(), "no grasps in view {ann}");
        for g in grasps.iter() {
            assert!(
                g.score >= 0.7 - 1e-6 && g.score <= 1.0 + 1e-6,
                "score {}",
                g.score
            );
            assert!(g.width > 0.0 && g.width <= 0.1);
            assert!(scene.object_ids.contains(&(g.object_id as u32)));
        }
    }
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).expect("mkdir");
    for e in std::fs::read_dir(from).expect("dir").flatten() {
        let (p, q) = (e.path(), to.join(e.file_name()));
        if p.is_dir() {
            copy_dir(&p, &q);
        } else {
            std::fs::copy(&p, &q).expect("copy");
        }
    }
}

#[test]
fn broken_layouts_give_typed_errors_naming_the_file() {
    if !dart_or_skip("broken_layouts_give_typed_errors_naming_the_file") {
        return;
    }
    let good = tempfile::tempdir().expect("tempdir");
    let mut p = params();
    p.views = 1;
    let w = DatasetWriter::new(good.path(), 4, p).expect("writer");
    w.write_scene(100, &mut |_| {}).expect("scene");

    let expect_err =
        |mutate: &dyn Fn(&Path), read: &dyn Fn(&Path) -> Result<(), Error>, file: &str| {
            let dir = tempfile::tempdir().expect("tempdir");
            copy_dir(good.path(), dir.path());
            mutate(dir.path());
            let err = read(dir.path()).expect_err(file);
            assert!(
                matches!(err, Error::Io { .. } | Error::Format { .. }),
                "{file}: {err:?}"
            );
            assert!(
                err.to_string().contains(file),
                "`{err}` does not name {file}"
            );
        };
    let cam = "scenes/scene_0100/realsense";
    let open_scene = |root: &Path| {
        GraspNetDataset::open(root)?
            .scene(100, "realsense")
            .map(|_| ())
    };
    // missing files
    expect_err(
        &|r| std::fs::remove_file(r.join(cam).join("camK.npy")).expect("rm"),
        &open_scene,
        "camK.npy",
    );
    expect_err(
        &|r| std::fs::remove_file(r.join("scenes/scene_0100/object_id_list.txt")).expect("rm"),
        &open_scene,
        "object_id_list.txt",
    );
    // wrong shape
    expect_err(
        &|r| {
            std::fs::copy(
                r.join(cam).join("camK.npy"),
                r.join(cam).join("camera_poses.npy"),
            )
            .expect("cp");
        },
        &open_scene,
        "camera_poses.npy",
    );
    // truncated npz and mat
    let truncate = |path: PathBuf| {
        let bytes = std::fs::read(&path).expect("read");
        std::fs::write(&path, &bytes[..bytes.len() / 2]).expect("write");
    };
    expect_err(
        &|r| truncate(r.join("collision_label/scene_0100/collision_labels.npz")),
        &|r| GraspNetDataset::open(r)?.collision_labels(100).map(|_| ()),
        "collision_labels.npz",
    );
    let first_model =
        std::fs::read_to_string(good.path().join("scenes/scene_0100/object_id_list.txt"))
            .expect("list")
            .lines()
            .next()
            .expect("an object")
            .parse::<u32>()
            .expect("id");
    let label_file = format!("{first_model:03}_labels.npz");
    expect_err(
        &|r| truncate(r.join("grasp_label").join(&label_file)),
        &|r| {
            GraspNetDataset::open(r)?
                .grasp_labels(first_model)
                .map(|_| ())
        },
        &label_file,
    );
    expect_err(
        &|r| truncate(r.join(cam).join("meta/0000.mat")),
        &|r| {
            GraspNetDataset::open(r)?
                .scene(100, "realsense")?
                .meta(0)
                .map(|_| ())
        },
        "0000.mat",
    );
    expect_err(
        &|r| truncate(r.join(cam).join("annotations/0000.xml")),
        &|r| {
            GraspNetDataset::open(r)?
                .scene(100, "realsense")?
                .annotation(0)
                .map(|_| ())
        },
        "0000.xml",
    );
    expect_err(
        &|r| truncate(r.join(cam).join("depth/0000.png")),
        &|r| {
            GraspNetDataset::open(r)?
                .scene(100, "realsense")?
                .frame(0)
                .map(|_| ())
        },
        "0000.png",
    );
    expect_err(
        &|r| {
            std::fs::write(
                r.join(cam).join("targets.json"),
                "[{\"ann\": 7, \"obj_id\": 1, \"visible_px\": 3}]",
            )
            .expect("write")
        },
        &|r| {
            GraspNetDataset::open(r)?
                .scene(100, "realsense")?
                .targets()
                .map(|_| ())
        },
        "targets.json",
    );
    // not a dataset, unknown split, a view that does not exist
    let err = GraspNetDataset::open(good.path().join("scenes")).expect_err("no scenes/");
    assert!(err.to_string().contains("scenes"), "{err}");
    let err = "validation"
        .parse::<SceneSplit>()
        .expect_err("unknown split");
    assert!(matches!(err, Error::InvalidArgument { .. }) && err.to_string().contains("test_novel"));
    let scene = GraspNetDataset::open(good.path())
        .expect("open")
        .scene(100, "realsense")
        .expect("scene");
    let err = scene.frame(5).expect_err("one view only");
    assert!(err.to_string().contains("1 views"), "{err}");
    let err = DatasetWriter::new(good.path(), 4, params())
        .expect("writer")
        .write_scene(190, &mut |_| {})
        .expect_err("no scene 190");
    assert!(err.to_string().contains("189"), "{err}");
}

#[test]
fn reused_labels_are_read_back_not_annotated_again() {
    let dir = tempfile::tempdir().expect("tempdir");
    let first = DatasetWriter::new(dir.path(), 11, params()).expect("writer");
    let (labels, annotated) = first.model_labels(3).expect("model 3");
    assert!(annotated, "a fresh root annotates");
    // a later run into the same root: without reuse it annotates again, with it reads
    let again = DatasetWriter::new(dir.path(), 11, params()).expect("writer");
    assert!(
        again.model_labels(3).expect("model 3").1,
        "no reuse: annotated"
    );
    let reuse = DatasetWriter::new(dir.path(), 11, params())
        .expect("writer")
        .reuse_existing_labels(true);
    let (read, annotated) = reuse.model_labels(3).expect("model 3");
    assert!(!annotated, "reuse: read back");
    assert_eq!(read, labels, "the labels read back are the annotated ones");
    // a model with no files yet is still annotated
    assert!(
        reuse.model_labels(4).expect("model 4").1,
        "no file: annotated"
    );
    // a labels file without its model files is not taken as complete
    std::fs::remove_dir_all(dir.path().join("models").join("004")).expect("rm");
    let partial = DatasetWriter::new(dir.path(), 11, params())
        .expect("writer")
        .reuse_existing_labels(true);
    assert!(
        partial.model_labels(4).expect("model 4").1,
        "no model files: annotated"
    );
}
