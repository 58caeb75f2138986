//! Bad inputs give counted drops in the status, never a panic: frames without camera info,
//! unsupported image encodings, NaN odometry, a clock jump backwards, out-of-order stamps.

use slipmap_msgs::builtin_interfaces::Time;
use slipmap_msgs::geometry_msgs::{Quaternion, TransformStamped};
use slipmap_msgs::nav_msgs::Odometry;
use slipmap_msgs::rosgraph_msgs::Clock;
use slipmap_msgs::sensor_msgs::{CameraInfo, CompressedImage, Image};
use slipmap_msgs::std_msgs::Header;
use slipmap_msgs::tf2_msgs::TFMessage;
use slipmap_pipeline::{Input, Params, Pipeline};

const S: i64 = 1_000_000_000;

fn hdr(t: i64, frame: &str) -> Header {
    Header {
        stamp: Time::from_nanos(t),
        frame_id: frame.into(),
    }
}

fn image(t: i64, encoding: &str) -> Image {
    let (w, h) = (64u32, 48u32);
    let ch = if encoding == "mono8" { 1 } else { 3 };
    Image {
        header: hdr(t, "cam_optical"),
        width: w,
        height: h,
        encoding: encoding.into(),
        step: w * ch,
        data: (0..w * h * ch).map(|i| (i % 251) as u8).collect(),
        ..Default::default()
    }
}

fn odom(t: i64, x: f64, v: f64) -> Odometry {
    let mut o = Odometry {
        header: hdr(t, "odom"),
        child_frame_id: "base_link".into(),
        ..Default::default()
    };
    o.pose.pose.position.x = x;
    o.pose.pose.orientation = Quaternion {
        x: 0.0,
        y: 0.0,
        z: 0.0,
        w: 1.0,
    };
    o.twist.twist.linear.x = v;
    o
}

fn tf_static() -> TFMessage {
    let mut t = TransformStamped {
        header: hdr(0, "base_link"),
        child_frame_id: "cam_optical".into(),
        ..Default::default()
    };
    // optical z forward = base x; optical x = -base y; optical y = -base z
    t.transform.rotation = Quaternion {
        x: -0.5,
        y: 0.5,
        z: -0.5,
        w: 0.5,
    };
    t.transform.translation.z = 1.0;
    TFMessage {
        transforms: vec![t],
    }
}

fn info(t: i64, right: bool) -> CameraInfo {
    let mut c = CameraInfo {
        header: hdr(t, "cam_optical"),
        width: 64,
        height: 48,
        ..Default::default()
    };
    c.k = [50.0, 0.0, 32.0, 0.0, 50.0, 24.0, 0.0, 0.0, 1.0];
    c.p = [
        50.0,
        0.0,
        32.0,
        if right { -5.0 } else { 0.0 },
        0.0,
        50.0,
        24.0,
        0.0,
        0.0,
        0.0,
        1.0,
        0.0,
    ];
    c
}

fn pipeline(dir: &std::path::Path) -> Pipeline {
    // the test images are 64 x 48: 16 disparities
    let p = Params {
        deterministic_training: true,
        max_disparity_px: 16,
        ..Default::default()
    };
    Pipeline::new(p, dir).expect("pipeline starts")
}

fn drops(p: &Pipeline, name: &str) -> u64 {
    p.status().drops.get(name).copied().unwrap_or(0)
}

/// Feeds `n` frames (10 Hz) with odometry; camera infos only if `with_info`.
fn drive(p: &mut Pipeline, t0: i64, n: i64, with_info: bool, encoding: &str) {
    p.handle(Input::TfStatic(tf_static()), t0);
    for k in 0..n {
        let t = t0 + k * S / 10;
        if with_info {
            p.handle(Input::LeftInfo(info(t, false)), t);
            p.handle(Input::RightInfo(info(t, true)), t);
        }
        p.handle(Input::WheelOdom(odom(t, 0.05 * k as f64, 0.5)), t);
        p.handle(Input::LeftImage(image(t, encoding)), t);
        p.handle(Input::RightImage(image(t, encoding)), t);
        p.handle(Input::VoOdom(odom(t, 0.04 * k as f64, 0.4)), t);
    }
}

#[test]
fn frames_without_camera_info_are_counted() {
    let dir = tempfile::tempdir().unwrap();
    let mut p = pipeline(dir.path());
    drive(&mut p, S, 20, false, "rgb8");
    assert_eq!(p.status().n_frames, 0);
    assert!(
        drops(&p, "missing_camera_info") >= 19,
        "{:?}",
        p.status().drops
    );
    // With camera infos the same frames are processed.
    let dir2 = tempfile::tempdir().unwrap();
    let mut q = pipeline(dir2.path());
    drive(&mut q, S, 20, true, "rgb8");
    assert!(q.status().n_frames >= 19, "{:?}", q.status());
    assert_eq!(drops(&q, "missing_camera_info"), 0);
}

#[test]
fn unsupported_encoding_is_counted() {
    let dir = tempfile::tempdir().unwrap();
    let mut p = pipeline(dir.path());
    drive(&mut p, S, 10, true, "yuv422");
    assert_eq!(p.status().n_frames, 0);
    assert_eq!(drops(&p, "bad_encoding"), 20, "{:?}", p.status().drops);
}

#[test]
fn nan_odometry_is_counted() {
    let dir = tempfile::tempdir().unwrap();
    let mut p = pipeline(dir.path());
    for k in 0..10 {
        let t = S + k * S / 10;
        p.handle(Input::VoOdom(odom(t, f64::NAN, 0.4)), t);
        p.handle(Input::WheelOdom(odom(t, 0.0, f64::INFINITY)), t);
    }
    assert_eq!(drops(&p, "non_finite"), 20);
    assert_eq!(p.status().n_samples, 0);
}

#[test]
fn clock_jump_backwards_resets_and_counts() {
    let dir = tempfile::tempdir().unwrap();
    let mut p = pipeline(dir.path());
    drive(&mut p, 100 * S, 10, true, "rgb8");
    assert!(p.status().n_cells > 0 || p.status().n_frames > 0);
    p.handle(
        Input::Clock(Clock {
            clock: Time::from_nanos(10 * S),
        }),
        10 * S,
    );
    assert_eq!(drops(&p, "clock_jump_backwards"), 1);
    assert_eq!(p.status().n_cells, 0, "the cell map was reset");
    // and the pipeline keeps working from the new time
    drive(&mut p, 10 * S, 10, true, "rgb8");
    assert_eq!(drops(&p, "clock_jump_backwards"), 1);
    assert!(p.status().n_frames >= 15);
}

#[test]
fn out_of_order_stamps_are_counted() {
    let dir = tempfile::tempdir().unwrap();
    let mut p = pipeline(dir.path());
    p.handle(Input::VoOdom(odom(2 * S, 0.0, 0.4)), 2 * S);
    p.handle(Input::VoOdom(odom(S + S / 2, 0.0, 0.4)), 2 * S);
    assert_eq!(drops(&p, "out_of_order"), 1);
}

#[test]
fn truncated_sample_log_and_garbage_snapshot_do_not_panic() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir_all(dir.path().join("samples")).unwrap();
    std::fs::write(
        dir.path().join("samples/segment-000000.mcap"),
        b"\x89MCAP0\r\n\x01\x02",
    )
    .unwrap();
    std::fs::create_dir_all(dir.path().join("models")).unwrap();
    std::fs::write(dir.path().join("models/model-000001.json"), b"{not json").unwrap();
    let mut p = pipeline(dir.path());
    assert_eq!(p.status().n_samples, 0);
    assert!(p.load_model().is_err());
    assert!(p.save_model().is_err(), "no model to save yet");
}

#[test]
fn images_narrower_than_the_stereo_downsampling_are_counted_not_a_panic() {
    // A 1 px wide (and a 1 px high) stereo pair at stereo_downsample 2 and 4: the shrunk image
    // would be empty; the frame is dropped as a bad image size.
    for (w, h) in [(1u32, 48u32), (64, 1)] {
        for factor in [2i64, 4] {
            let dir = tempfile::tempdir().unwrap();
            let params = Params {
                deterministic_training: true,
                max_disparity_px: 16,
                stereo_downsample: factor,
                ..Default::default()
            };
            let mut p = Pipeline::new(params, dir.path()).expect("pipeline starts");
            p.handle(Input::TfStatic(tf_static()), S);
            for k in 0..5 {
                let t = S + k * S / 10;
                for right in [false, true] {
                    let mut c = info(t, right);
                    (c.width, c.height) = (w, h);
                    let input = if right {
                        Input::RightInfo(c)
                    } else {
                        Input::LeftInfo(c)
                    };
                    p.handle(input, t);
                }
                p.handle(Input::WheelOdom(odom(t, 0.05 * k as f64, 0.5)), t);
                for right in [false, true] {
                    let m = Image {
                        header: hdr(t, "cam_optical"),
                        width: w,
                        height: h,
                        encoding: "mono8".into(),
                        step: w,
                        data: vec![100; (w * h) as usize],
                        ..Default::default()
                    };
                    let input = if right {
                        Input::RightImage(m)
                    } else {
                        Input::LeftImage(m)
                    };
                    p.handle(input, t);
                }
                p.handle(Input::VoOdom(odom(t, 0.04 * k as f64, 0.4)), t);
            }
            assert!(
                drops(&p, "bad_image_size") >= 4,
                "{w}x{h} at {factor}: {:?}",
                p.status().drops
            );
        }
    }
}

/// `image` as PNG (or, with `garbage`, bytes that are no image) on the compressed transport.
fn compressed(t: i64, garbage: bool) -> CompressedImage {
    let raw = image(t, "rgb8");
    let mut png = std::io::Cursor::new(Vec::new());
    image::RgbImage::from_raw(raw.width, raw.height, raw.data)
        .expect("rgb8 buffer of width x height")
        .write_to(&mut png, image::ImageFormat::Png)
        .expect("PNG encodes");
    CompressedImage {
        header: raw.header,
        format: "rgb8; png compressed rgb8".into(),
        data: if garbage {
            vec![0xFF; 64]
        } else {
            png.into_inner()
        },
    }
}

#[test]
fn compressed_images_are_frames_duplicates_and_garbage_are_counted() {
    let with = |raw_too: bool, garbage: bool| {
        let dir = tempfile::tempdir().unwrap();
        let mut p = pipeline(dir.path());
        p.handle(Input::TfStatic(tf_static()), S);
        for k in 0..20 {
            let t = S + k * S / 10;
            p.handle(Input::LeftInfo(info(t, false)), t);
            p.handle(Input::RightInfo(info(t, true)), t);
            p.handle(Input::WheelOdom(odom(t, 0.05 * k as f64, 0.5)), t);
            if raw_too {
                p.handle(Input::LeftImage(image(t, "rgb8")), t);
                p.handle(Input::RightImage(image(t, "rgb8")), t);
            }
            p.handle(Input::LeftCompressed(compressed(t, garbage)), t);
            p.handle(Input::RightCompressed(compressed(t, garbage)), t);
            p.handle(Input::VoOdom(odom(t, 0.04 * k as f64, 0.4)), t);
        }
        let s = p.status();
        (
            s.n_frames,
            drops(&p, "compressed_duplicate"),
            drops(&p, "bad_compressed_image"),
        )
    };
    let (frames, dup, bad) = with(false, false);
    assert!(frames >= 19 && dup == 0 && bad == 0, "{frames} {dup} {bad}");
    // Both transports: the raw frames are processed once, every compressed one is a duplicate.
    let (frames_both, dup, bad) = with(true, false);
    assert_eq!((frames_both, dup, bad), (frames, 40, 0));
    let (frames, _, bad) = with(false, true);
    assert_eq!((frames, bad), (0, 40));
}
