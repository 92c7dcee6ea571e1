//! Frame sets on disk: a written set reads back bit for bit, and each kind of bad file is
//! reported naming it while the other cameras still read.

use nalgebra::Vector3;
use robocraft_geom::{Camera, ColliderShape, FingerShape, Intrinsics, Pose};
use robocraft_rgbd::{write_frame_set, FrameSet, RgbdImage, ToolState};

fn camera(name: &str, x: f32) -> Camera {
    Camera {
        name: name.into(),
        intrinsics: Intrinsics {
            width: 24,
            height: 16,
            fx: 20.0,
            fy: 20.0,
            cx: 11.5,
            cy: 7.5,
        },
        world_from_camera: Pose::look_at(
            Vector3::new(x, -0.4, 0.3),
            Vector3::zeros(),
            Vector3::z(),
        )
        .unwrap(),
        depth_scale: 1000.0,
    }
}

/// An image whose every pixel differs from its neighbours and from the other cameras', with
/// holes (depth 0) as a real sensor has them.
fn image(camera: &Camera, salt: u32) -> RgbdImage {
    let (w, h) = (
        camera.intrinsics.width as usize,
        camera.intrinsics.height as usize,
    );
    let hash = |i: usize| (i as u32).wrapping_mul(2_654_435_761) ^ salt.wrapping_mul(40_503);
    RgbdImage {
        width: w,
        height: h,
        depth: (0..w * h)
            .map(|i| {
                if i % 7 == 3 {
                    0
                } else {
                    300 + (hash(i) % 900) as u16
                }
            })
            .collect(),
        color: (0..w * h)
            .map(|i| {
                let v = hash(i);
                [v as u8, (v >> 8) as u8, (v >> 16) as u8]
            })
            .collect(),
    }
}

fn finger() -> ToolState {
    ToolState::finger(
        1,
        &Pose::from_rz(0.3, Vector3::new(0.02, -0.01, 0.045)),
        FingerShape::Capsule,
        0.008,
        0.07,
    )
}

fn written_set(tag: &str) -> (tempfile::TempDir, Vec<Camera>, Vec<RgbdImage>) {
    let dir = tempfile::Builder::new()
        .prefix(&format!("robocraft-rgbd-{tag}"))
        .tempdir()
        .unwrap();
    let cameras: Vec<Camera> = (0..4)
        .map(|i| camera(&format!("cam{i}"), -0.3 + 0.2 * i as f32))
        .collect();
    let images: Vec<RgbdImage> = cameras
        .iter()
        .enumerate()
        .map(|(i, c)| image(c, i as u32))
        .collect();
    let refs: Vec<&RgbdImage> = images.iter().collect();
    write_frame_set(dir.path(), &cameras, &refs, &[finger()]).unwrap();
    (dir, cameras, images)
}

#[test]
fn a_frame_set_reads_back_as_written() {
    let (dir, cameras, images) = written_set("roundtrip");
    let set = FrameSet::read(dir.path()).unwrap();
    assert_eq!(set.cameras.len(), cameras.len());
    for (r, w) in set.cameras.iter().zip(&cameras) {
        assert_eq!(
            (&r.name, r.intrinsics, r.depth_scale),
            (&w.name, w.intrinsics, w.depth_scale)
        );
        let (a, b) = (
            r.world_from_camera.to_matrix_row_major(),
            w.world_from_camera.to_matrix_row_major(),
        );
        assert!(
            a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-6),
            "{a:?} vs {b:?}"
        );
    }
    assert_eq!(set.tools, vec![finger()]);
    for (read, wrote) in set.images.iter().zip(&images) {
        assert_eq!(read.as_ref().unwrap(), wrote);
    }
}

#[test]
fn a_tool_state_gives_the_finger_it_describes() {
    let tool = finger();
    let shape = tool.shape().unwrap();
    let ColliderShape::Capsule(c) = shape else {
        panic!("a capsule finger is a capsule: {shape:?}")
    };
    // The tip (the lowest point of the cap) is half the length below the pose's origin, and
    // the axis runs along world z for an upright finger.
    let tip_z = c.a.z.min(c.b.z) - c.radius;
    assert!((tip_z - (0.045 - 0.035)).abs() < 1e-6, "tip at {tip_z}");
    assert!((c.a.x - 0.02).abs() < 1e-6 && (c.b.y + 0.01).abs() < 1e-6);
    // A point on the axis is a radius inside; one a radius past the surface is outside.
    let mid = [0.02, -0.01, 0.045];
    assert!((shape.distance(&mid) + 0.008).abs() < 1e-6);
    assert!((shape.distance(&[0.02 + 0.016, -0.01, 0.045]) - 0.008).abs() < 1e-6);
}

#[test]
fn a_bad_image_fails_only_its_camera_and_names_the_file() {
    let (dir, _, _) = written_set("bad-images");
    let dir = dir.path();
    // A truncated colour image and a missing depth image.
    let color1 = dir.join("cam1_color.png");
    let bytes = std::fs::read(&color1).unwrap();
    std::fs::write(&color1, &bytes[..bytes.len() / 3]).unwrap();
    std::fs::remove_file(dir.join("cam2_depth.png")).unwrap();
    let set = FrameSet::read(dir).unwrap();
    let e1 = set.images[1].as_ref().unwrap_err().to_string();
    assert!(e1.contains("cam1_color.png"), "{e1}");
    let e2 = set.images[2].as_ref().unwrap_err().to_string();
    assert!(e2.contains("cam2_depth.png"), "{e2}");
    assert!(set.images[0].is_ok() && set.images[3].is_ok());

    // An 8-bit colour image where the 16-bit depth belongs, as from a misconfigured export.
    std::fs::copy(dir.join("cam0_color.png"), dir.join("cam3_depth.png")).unwrap();
    let set = FrameSet::read(dir).unwrap();
    let e3 = set.images[3].as_ref().unwrap_err().to_string();
    assert!(
        e3.contains("cam3_depth.png") && e3.contains("16-bit"),
        "{e3}"
    );
}

#[test]
fn an_image_of_another_size_than_its_camera_is_refused() {
    let (dir, _, _) = written_set("size");
    let dir = dir.path();
    let mut small = camera("cam0", -0.3);
    small.intrinsics.width = 12;
    let im = image(&small, 9);
    let other = tempfile::tempdir().unwrap();
    write_frame_set(other.path(), &[small], &[&im], &[]).unwrap();
    std::fs::copy(
        other.path().join("cam0_depth.png"),
        dir.join("cam0_depth.png"),
    )
    .unwrap();
    let set = FrameSet::read(dir).unwrap();
    let e = set.images[0].as_ref().unwrap_err().to_string();
    assert!(
        e.contains("cam0_depth.png") && e.contains("12x16") && e.contains("24x16"),
        "{e}"
    );
}

#[test]
fn a_set_without_its_rig_or_with_a_bad_tool_is_refused() {
    let (dir, cameras, images) = written_set("bad-set");
    let dir = dir.path();
    // A tool pose whose quaternion is not a rotation.
    let tools = std::fs::read_to_string(dir.join("tools.json")).unwrap();
    let mut json: serde_json::Value = serde_json::from_str(&tools).unwrap();
    json["tools"][0]["pose"] = serde_json::json!([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    std::fs::write(dir.join("tools.json"), json.to_string()).unwrap();
    let e = FrameSet::read(dir).unwrap_err().to_string();
    assert!(e.contains("tools.json") && e.contains("finger_1"), "{e}");

    // No cameras.json: not a frame set.
    std::fs::remove_file(dir.join("cameras.json")).unwrap();
    let e = FrameSet::read(dir).unwrap_err().to_string();
    assert!(
        e.contains("cameras.json") && e.contains("not an RGBD frame set"),
        "{e}"
    );

    // Images and cameras of different counts are refused before anything is written.
    let out = tempfile::tempdir().unwrap();
    let refs: Vec<&RgbdImage> = images.iter().take(2).collect();
    let e = write_frame_set(out.path(), &cameras, &refs, &[])
        .unwrap_err()
        .to_string();
    assert!(e.contains("4 cameras but 2 images"), "{e}");
    assert!(std::fs::read_dir(out.path()).unwrap().next().is_none());
}
