//! The input layer: ROS messages (slipmap-msgs) in, domain types out (`TryFrom`), with a named
//! drop reason for everything refused. Nothing here panics on bad data.

use std::sync::Arc;

use image::{GrayImage, RgbImage};
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use slipmap_msgs::geometry_msgs;
use slipmap_msgs::nav_msgs::Odometry;
use slipmap_msgs::rosgraph_msgs::Clock;
use slipmap_msgs::sensor_msgs::{CameraInfo, CompressedImage, Image, Imu};
use slipmap_msgs::stereo_msgs::DisparityImage;
use slipmap_msgs::tf2_msgs::TFMessage;
use slipmap_msgs::{geometry_msgs::PoseStamped, RosMessage};

use crate::params::Params;

/// Why an input message (or a frame built from several) was dropped; the names are the keys of
/// the drop counters in the status.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum DropReason {
    /// Image encoding other than mono8 / mono16 / rgb8 / bgr8 / rgba8 / bgra8 (or disparity not 32FC1).
    BadEncoding,
    /// Image size, step or data length inconsistent.
    BadImageSize,
    /// A NaN or infinite value in a pose, twist, quaternion or calibration.
    NonFinite,
    /// A stamp older than the newest one already seen on the same topic.
    OutOfOrder,
    /// The clock (or a topic's stamps) jumped backwards: the map was reset.
    ClockJumpBackwards,
    /// A stereo frame arrived before both camera infos.
    MissingCameraInfo,
    /// A camera info with a non-positive focal length or baseline.
    BadCameraInfo,
    /// A frame whose camera frame is not linked to base_link by tf.
    UnknownFrame,
    /// An odometry message in a frame other than the odom frame / base frame.
    WrongFrame,
    /// A stereo image without its partner within the tolerance.
    UnpairedImage,
    /// A frame with no visual odometry around its stamp.
    NoOdometry,
    /// The internal stereo matcher failed on a frame.
    StereoFailed,
    /// A frame skipped by `frame_decimation`.
    Decimated,
    /// Feature extraction failed on a patch (e.g. rg on a grey camera).
    FeatureFailed,
    /// A traversed cell without an appearance patch (no sample).
    CellWithoutPatch,
    /// A traversed cell without a valid slope (no sample).
    CellWithoutSlope,
    /// A traversed cell with too few slip measurements (no sample).
    CellFewMeasurements,
    /// A message on a topic the pipeline does not use.
    UnknownTopic,
    /// A message that failed to decode (CDR).
    Undecodable,
    /// A compressed image that is not a readable JPEG or PNG (or is too large).
    BadCompressedImage,
    /// A compressed image on a camera that also publishes raw images (the raw ones are used).
    CompressedDuplicate,
    /// A buffered message stamped so far ahead that the next messages of its topic were refused
    /// (`sync::HEAL_AFTER` in a row); dropped then, so the topic goes on.
    StampOutlier,
}

impl DropReason {
    /// Snake-case name used in status messages and logs.
    pub fn name(self) -> &'static str {
        match self {
            DropReason::BadEncoding => "bad_encoding",
            DropReason::BadImageSize => "bad_image_size",
            DropReason::NonFinite => "non_finite",
            DropReason::OutOfOrder => "out_of_order",
            DropReason::ClockJumpBackwards => "clock_jump_backwards",
            DropReason::MissingCameraInfo => "missing_camera_info",
            DropReason::BadCameraInfo => "bad_camera_info",
            DropReason::UnknownFrame => "unknown_frame",
            DropReason::WrongFrame => "wrong_frame",
            DropReason::UnpairedImage => "unpaired_image",
            DropReason::NoOdometry => "no_odometry",
            DropReason::StereoFailed => "stereo_failed",
            DropReason::Decimated => "decimated",
            DropReason::FeatureFailed => "feature_failed",
            DropReason::CellWithoutPatch => "cell_without_patch",
            DropReason::CellWithoutSlope => "cell_without_slope",
            DropReason::CellFewMeasurements => "cell_few_measurements",
            DropReason::UnknownTopic => "unknown_topic",
            DropReason::Undecodable => "undecodable",
            DropReason::BadCompressedImage => "bad_compressed_image",
            DropReason::CompressedDuplicate => "compressed_duplicate",
            DropReason::StampOutlier => "stamp_outlier",
        }
    }
}

/// One decoded input message, as the node's callbacks or a bag reader hand it over.
#[derive(Debug, Clone)]
pub enum Input {
    /// Left rectified image.
    LeftImage(Image),
    /// Right rectified image.
    RightImage(Image),
    /// Left rectified image, compressed (`<left_image_topic>/compressed`).
    LeftCompressed(CompressedImage),
    /// Right rectified image, compressed (`<right_image_topic>/compressed`).
    RightCompressed(CompressedImage),
    /// Left camera info.
    LeftInfo(CameraInfo),
    /// Right camera info.
    RightInfo(CameraInfo),
    /// Disparity image (replaces internal stereo).
    Disparity(DisparityImage),
    /// IMU sample.
    Imu(Imu),
    /// Fused global pose (tilt source when the IMU has no orientation).
    GlobalPose(PoseStamped),
    /// Wheel odometry (commanded velocity).
    WheelOdom(Odometry),
    /// Visual odometry (actual motion, odom pose).
    VoOdom(Odometry),
    /// Dynamic transforms.
    Tf(TFMessage),
    /// Static transforms.
    TfStatic(TFMessage),
    /// Simulation clock.
    Clock(Clock),
}

/// The image_transport topic of the compressed images of raw image topic `image_topic`.
pub fn compressed_topic(image_topic: &str) -> String {
    format!("{}/compressed", image_topic.trim_end_matches('/'))
}

/// Whether `topic` is [`compressed_topic`] of `image_topic` (without allocating).
fn compressed_of(topic: &str, image_topic: &str) -> bool {
    topic
        .strip_suffix("/compressed")
        .is_some_and(|t| t == image_topic.trim_end_matches('/'))
}

fn decode<T: serde::de::DeserializeOwned>(bytes: &[u8]) -> Result<T, DropReason> {
    slipmap_msgs::decode_cdr::<T>(bytes).map_err(|_| DropReason::Undecodable)
}

impl Input {
    /// Decodes a CDR message received on `topic` into the input it feeds, using the topic
    /// parameters; `Err(UnknownTopic)` for topics the pipeline does not use.
    pub fn decode(params: &Params, topic: &str, cdr: &[u8]) -> Result<Input, DropReason> {
        let t = topic;
        Ok(if t == params.left_image_topic {
            Input::LeftImage(decode(cdr)?)
        } else if t == params.right_image_topic {
            Input::RightImage(decode(cdr)?)
        } else if compressed_of(t, &params.left_image_topic) {
            Input::LeftCompressed(decode(cdr)?)
        } else if compressed_of(t, &params.right_image_topic) {
            Input::RightCompressed(decode(cdr)?)
        } else if t == params.left_info_topic {
            Input::LeftInfo(decode(cdr)?)
        } else if t == params.right_info_topic {
            Input::RightInfo(decode(cdr)?)
        } else if t == params.disparity_topic {
            Input::Disparity(decode(cdr)?)
        } else if t == params.imu_topic {
            Input::Imu(decode(cdr)?)
        } else if t == params.global_pose_topic {
            Input::GlobalPose(decode(cdr)?)
        } else if t == params.wheel_odom_topic {
            Input::WheelOdom(decode(cdr)?)
        } else if t == params.vo_odom_topic {
            Input::VoOdom(decode(cdr)?)
        } else if t == params.tf_topic {
            Input::Tf(decode(cdr)?)
        } else if t == params.tf_static_topic {
            Input::TfStatic(decode(cdr)?)
        } else if t == "/clock" {
            Input::Clock(decode(cdr)?)
        } else {
            return Err(DropReason::UnknownTopic);
        })
    }

    /// The ROS 2 type name expected on each subscribed topic (topic, type), for subscribers.
    pub fn subscriptions(params: &Params) -> Vec<(String, &'static str)> {
        vec![
            (params.left_image_topic.clone(), Image::TYPE_NAME),
            (params.right_image_topic.clone(), Image::TYPE_NAME),
            (
                compressed_topic(&params.left_image_topic),
                CompressedImage::TYPE_NAME,
            ),
            (
                compressed_topic(&params.right_image_topic),
                CompressedImage::TYPE_NAME,
            ),
            (params.left_info_topic.clone(), CameraInfo::TYPE_NAME),
            (params.right_info_topic.clone(), CameraInfo::TYPE_NAME),
            (params.disparity_topic.clone(), DisparityImage::TYPE_NAME),
            (params.imu_topic.clone(), Imu::TYPE_NAME),
            (params.global_pose_topic.clone(), PoseStamped::TYPE_NAME),
            (params.wheel_odom_topic.clone(), Odometry::TYPE_NAME),
            (params.vo_odom_topic.clone(), Odometry::TYPE_NAME),
            (params.tf_topic.clone(), TFMessage::TYPE_NAME),
            (params.tf_static_topic.clone(), TFMessage::TYPE_NAME),
            ("/clock".to_string(), Clock::TYPE_NAME),
        ]
    }

    /// Header stamp (ns) of the message (the clock value for /clock; 0 for a TFMessage).
    pub fn header_stamp_ns(&self) -> i64 {
        match self {
            Input::LeftImage(m) | Input::RightImage(m) => m.header.stamp.to_nanos(),
            Input::LeftCompressed(m) | Input::RightCompressed(m) => m.header.stamp.to_nanos(),
            Input::LeftInfo(m) | Input::RightInfo(m) => m.header.stamp.to_nanos(),
            Input::Disparity(m) => m.header.stamp.to_nanos(),
            Input::Imu(m) => m.header.stamp.to_nanos(),
            Input::GlobalPose(m) => m.header.stamp.to_nanos(),
            Input::WheelOdom(m) | Input::VoOdom(m) => m.header.stamp.to_nanos(),
            Input::Tf(m) | Input::TfStatic(m) => m
                .transforms
                .first()
                .map(|t| t.header.stamp.to_nanos())
                .unwrap_or(0),
            Input::Clock(m) => m.clock.to_nanos(),
        }
    }
}

/// A rectified camera picture: RGB or grey, 8 bit.
#[derive(Debug, Clone)]
pub enum Picture {
    /// 8-bit RGB.
    Rgb(RgbImage),
    /// 8-bit grey.
    Gray(GrayImage),
}

impl Picture {
    /// Width and height (px).
    pub fn size_px(&self) -> (u32, u32) {
        match self {
            Picture::Rgb(i) => i.dimensions(),
            Picture::Gray(i) => i.dimensions(),
        }
    }

    /// Grey (luma) version shrunk `factor` times by box averaging (1 = full size), for stereo;
    /// the size is rounded down to whole blocks (an image smaller than the factor gives an
    /// empty one: see [`Picture::try_to_gray_downsampled`] for an error instead).
    pub fn to_gray_downsampled(&self, factor: u32) -> GrayImage {
        let g = self.to_gray();
        let f = factor.max(1);
        if f == 1 {
            return g;
        }
        let (w, h) = (g.width() / f, g.height() / f);
        let mut out = GrayImage::new(w, h);
        if w == 0 || h == 0 {
            return out;
        }
        let src = g.as_raw();
        let sw = g.width() as usize;
        let (fu, n) = (f as usize, f * f);
        for (y, row) in out.as_mut().chunks_exact_mut(w as usize).enumerate() {
            for (x, px) in row.iter_mut().enumerate() {
                let mut sum = 0u32;
                for dy in 0..fu {
                    let base = (y * fu + dy) * sw + x * fu;
                    sum += src[base..base + fu]
                        .iter()
                        .map(|v| u32::from(*v))
                        .sum::<u32>();
                }
                *px = ((sum + n / 2) / n) as u8;
            }
        }
        out
    }

    /// Like [`Picture::to_gray_downsampled`], but an image narrower or shorter than `factor`
    /// (nothing left after shrinking) is refused with [`DropReason::BadImageSize`].
    pub fn try_to_gray_downsampled(&self, factor: u32) -> Result<GrayImage, DropReason> {
        let (w, h) = self.size_px();
        let f = factor.max(1);
        if w / f == 0 || h / f == 0 {
            return Err(DropReason::BadImageSize);
        }
        Ok(self.to_gray_downsampled(f))
    }

    /// Grey (luma) version for stereo matching.
    pub fn to_gray(&self) -> GrayImage {
        match self {
            Picture::Gray(g) => g.clone(),
            Picture::Rgb(c) => {
                let (w, h) = c.dimensions();
                let mut g = GrayImage::new(w, h);
                for (d, s) in g.pixels_mut().zip(c.pixels()) {
                    let y =
                        (77 * u32::from(s[0]) + 150 * u32::from(s[1]) + 29 * u32::from(s[2]) + 128)
                            >> 8;
                    d[0] = y.min(255) as u8;
                }
                g
            }
        }
    }
}

/// A decoded camera image with its optical frame.
#[derive(Debug, Clone)]
pub struct ImageFrame {
    /// Optical frame id of the camera.
    pub frame_id: String,
    /// The picture (shared, images are large).
    pub picture: Arc<Picture>,
}

impl TryFrom<&Image> for ImageFrame {
    type Error = DropReason;
    fn try_from(m: &Image) -> Result<Self, DropReason> {
        let (w, h) = (m.width, m.height);
        // (bytes per pixel, channels kept, swap R and B)
        let (bpp, ch, swap): (u32, u32, bool) = match m.encoding.as_str() {
            "mono8" | "8UC1" => (1, 1, false),
            "mono16" | "16UC1" => (2, 1, false),
            "rgb8" | "8UC3" => (3, 3, false),
            "bgr8" => (3, 3, true),
            "rgba8" | "8UC4" => (4, 3, false),
            "bgra8" => (4, 3, true),
            _ => return Err(DropReason::BadEncoding),
        };
        if w == 0 || h == 0 || m.step < w.saturating_mul(bpp) {
            return Err(DropReason::BadImageSize);
        }
        let need = (m.step as usize)
            .checked_mul(h as usize)
            .ok_or(DropReason::BadImageSize)?;
        if m.data.len() < need {
            return Err(DropReason::BadImageSize);
        }
        let row_in = (w * bpp) as usize;
        let rows = || (0..h as usize).map(|r| &m.data[r * m.step as usize..][..row_in]);
        let mut buf = Vec::with_capacity((w * ch * h) as usize);
        match bpp {
            2 => {
                // 16-bit grey: scaled to 8 bits by the image's own bit depth (10-, 12- and
                // 16-bit sensors all fill 0..255), so brightness keeps its meaning.
                let val = |b: &[u8]| {
                    if m.is_bigendian != 0 {
                        u16::from_be_bytes([b[0], b[1]])
                    } else {
                        u16::from_le_bytes([b[0], b[1]])
                    }
                };
                let max = rows()
                    .flat_map(|r| r.chunks_exact(2).map(val))
                    .max()
                    .unwrap_or(0);
                let shift = (16 - max.leading_zeros()).saturating_sub(8);
                for r in rows() {
                    buf.extend(r.chunks_exact(2).map(|b| (val(b) >> shift).min(255) as u8));
                }
            }
            4 => {
                for r in rows() {
                    for px in r.chunks_exact(4) {
                        buf.extend_from_slice(&px[..3]);
                    }
                }
            }
            _ => rows().for_each(|r| buf.extend_from_slice(r)),
        }
        let picture = if ch == 1 {
            Picture::Gray(GrayImage::from_raw(w, h, buf).ok_or(DropReason::BadImageSize)?)
        } else {
            if swap {
                for px in buf.chunks_exact_mut(3) {
                    px.swap(0, 2);
                }
            }
            Picture::Rgb(RgbImage::from_raw(w, h, buf).ok_or(DropReason::BadImageSize)?)
        };
        Ok(ImageFrame {
            frame_id: m.header.frame_id.clone(),
            picture: Arc::new(picture),
        })
    }
}

/// Calibration of one rectified camera (CameraInfo K and P).
#[derive(Debug, Clone, PartialEq)]
pub struct CameraModel {
    /// Optical frame id.
    pub frame_id: String,
    /// Image width (px).
    pub width_px: u32,
    /// Image height (px).
    pub height_px: u32,
    /// Intrinsics K, row-major.
    pub k: [f64; 9],
    /// Projection P, row-major (`P[3]` = -fx * baseline for the right camera).
    pub p: [f64; 12],
}

impl TryFrom<&CameraInfo> for CameraModel {
    type Error = DropReason;
    fn try_from(m: &CameraInfo) -> Result<Self, DropReason> {
        if m.k.iter().chain(m.p.iter()).any(|v| !v.is_finite()) {
            return Err(DropReason::NonFinite);
        }
        if !(m.k[0] > 0.0 && m.k[4] > 0.0) || m.width == 0 || m.height == 0 {
            return Err(DropReason::BadCameraInfo);
        }
        Ok(CameraModel {
            frame_id: m.header.frame_id.clone(),
            width_px: m.width,
            height_px: m.height,
            k: m.k,
            p: m.p,
        })
    }
}

/// A disparity map (px, NaN or <= 0 invalid) with its reprojection constants.
#[derive(Debug, Clone)]
pub struct DisparityFrame {
    /// Optical frame id of the left camera.
    pub frame_id: String,
    /// Width (px).
    pub width_px: u32,
    /// Height (px).
    pub height_px: u32,
    /// Disparities, row-major (px).
    pub disparity_px: Arc<Vec<f32>>,
    /// Focal length (px).
    pub focal_px: f64,
    /// Baseline (m).
    pub baseline_m: f64,
}

impl TryFrom<&DisparityImage> for DisparityFrame {
    type Error = DropReason;
    fn try_from(m: &DisparityImage) -> Result<Self, DropReason> {
        let img = &m.image;
        if img.encoding != "32FC1" {
            return Err(DropReason::BadEncoding);
        }
        if !(m.f.is_finite() && m.t.is_finite()) {
            return Err(DropReason::NonFinite);
        }
        if !(m.f > 0.0 && m.t.abs() > 0.0) {
            return Err(DropReason::BadCameraInfo);
        }
        let (w, h) = (img.width as usize, img.height as usize);
        if w == 0 || h == 0 || (img.step as usize) < 4 * w || img.data.len() < img.step as usize * h
        {
            return Err(DropReason::BadImageSize);
        }
        let mut d = Vec::with_capacity(w * h);
        for r in 0..h {
            let row = &img.data[r * img.step as usize..];
            for c in 0..w {
                let b = [row[4 * c], row[4 * c + 1], row[4 * c + 2], row[4 * c + 3]];
                d.push(if img.is_bigendian != 0 {
                    f32::from_be_bytes(b)
                } else {
                    f32::from_le_bytes(b)
                });
            }
        }
        Ok(DisparityFrame {
            frame_id: m.header.frame_id.clone(),
            width_px: img.width,
            height_px: img.height,
            disparity_px: Arc::new(d),
            focal_px: f64::from(m.f),
            baseline_m: f64::from(m.t).abs(),
        })
    }
}

/// Converts a ROS quaternion, normalising it; `None` for NaN, zero or (0,0,0,0)-style "unknown".
pub fn unit_quaternion(q: &geometry_msgs::Quaternion) -> Option<UnitQuaternion<f64>> {
    let v = [q.x, q.y, q.z, q.w];
    if v.iter().any(|x| !x.is_finite()) {
        return None;
    }
    let n = v.iter().map(|x| x * x).sum::<f64>().sqrt();
    if n < 1e-6 {
        return None;
    }
    Some(UnitQuaternion::from_quaternion(Quaternion::new(
        q.w / n,
        q.x / n,
        q.y / n,
        q.z / n,
    )))
}

/// An attitude sample (world_from_body rotation) for gravity levelling.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Attitude {
    /// Rotation world_from_body (world z up).
    pub world_from_body: UnitQuaternion<f64>,
}

impl TryFrom<&Imu> for Attitude {
    type Error = DropReason;
    fn try_from(m: &Imu) -> Result<Self, DropReason> {
        // REP-145: orientation_covariance[0] = -1 means "no orientation".
        if m.orientation_covariance[0] == -1.0 {
            return Err(DropReason::NonFinite);
        }
        unit_quaternion(&m.orientation)
            .map(|q| Attitude { world_from_body: q })
            .ok_or(DropReason::NonFinite)
    }
}

impl TryFrom<&PoseStamped> for Attitude {
    type Error = DropReason;
    fn try_from(m: &PoseStamped) -> Result<Self, DropReason> {
        unit_quaternion(&m.pose.orientation)
            .map(|q| Attitude { world_from_body: q })
            .ok_or(DropReason::NonFinite)
    }
}

/// An odometry sample: pose of base_link in odom and forward speed along base x.
#[derive(Debug, Clone, PartialEq)]
pub struct OdomSample {
    /// Parent frame (odom).
    pub frame_id: String,
    /// Child frame (base_link).
    pub child_frame_id: String,
    /// Pose odom_from_base.
    pub odom_from_base: Isometry3<f64>,
    /// Forward speed along base_link x (m/s), from the twist (child frame, REP-105).
    pub forward_speed_mps: f64,
}

/// Converts a ROS pose to an isometry; `None` for non-finite values.
pub fn isometry(p: &geometry_msgs::Pose) -> Option<Isometry3<f64>> {
    let t = [p.position.x, p.position.y, p.position.z];
    if t.iter().any(|x| !x.is_finite()) {
        return None;
    }
    let q = unit_quaternion(&p.orientation)?;
    Some(Isometry3::from_parts(
        Translation3::new(t[0], t[1], t[2]),
        q,
    ))
}

impl TryFrom<&Odometry> for OdomSample {
    type Error = DropReason;
    fn try_from(m: &Odometry) -> Result<Self, DropReason> {
        let odom_from_base = isometry(&m.pose.pose).ok_or(DropReason::NonFinite)?;
        let v = m.twist.twist.linear.x;
        if !v.is_finite() {
            return Err(DropReason::NonFinite);
        }
        Ok(OdomSample {
            frame_id: m.header.frame_id.clone(),
            child_frame_id: m.child_frame_id.clone(),
            odom_from_base,
            forward_speed_mps: v,
        })
    }
}

/// One transform edge `parent_from_child`.
#[derive(Debug, Clone, PartialEq)]
pub struct TfEdge {
    /// Parent frame.
    pub parent: String,
    /// Child frame.
    pub child: String,
    /// Transform parent_from_child.
    pub parent_from_child: Isometry3<f64>,
}

impl TryFrom<&geometry_msgs::TransformStamped> for TfEdge {
    type Error = DropReason;
    fn try_from(m: &geometry_msgs::TransformStamped) -> Result<Self, DropReason> {
        let t = &m.transform.translation;
        if ![t.x, t.y, t.z].iter().all(|x| x.is_finite()) {
            return Err(DropReason::NonFinite);
        }
        let q = unit_quaternion(&m.transform.rotation).ok_or(DropReason::NonFinite)?;
        Ok(TfEdge {
            parent: m.header.frame_id.trim_start_matches('/').to_string(),
            child: m.child_frame_id.trim_start_matches('/').to_string(),
            parent_from_child: Isometry3::from_parts(Translation3::new(t.x, t.y, t.z), q),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use slipmap_msgs::std_msgs::Header;

    #[test]
    fn grey_downsampling_box_averages_whole_blocks() {
        // 5x3 grey ramp: value = 10 x + 50 y; 2x shrink keeps 2x1 blocks.
        let g = GrayImage::from_fn(5, 3, |x, y| image::Luma([(10 * x + 50 * y) as u8]));
        let pic = Picture::Gray(g.clone());
        assert_eq!(pic.to_gray_downsampled(1), g);
        let d = pic.to_gray_downsampled(2);
        assert_eq!(d.dimensions(), (2, 1));
        // Block (0,0): 0, 10, 50, 60 -> 30; block (1,0): 20, 30, 70, 80 -> 50.
        assert_eq!(d.as_raw(), &vec![30, 50]);
        let d4 = pic.to_gray_downsampled(4);
        assert_eq!(d4.dimensions(), (1, 0));
        assert_eq!(
            pic.try_to_gray_downsampled(4).unwrap_err(),
            DropReason::BadImageSize
        );
        assert_eq!(pic.try_to_gray_downsampled(2).unwrap(), d);
    }

    #[test]
    fn images_smaller_than_the_downsampling_factor_are_refused_not_a_panic() {
        // 1 px wide (and 1 px high) at factors 2 and 4: nothing left after shrinking.
        for (w, h) in [(1, 8), (8, 1), (1, 1), (3, 9)] {
            let grey = Picture::Gray(GrayImage::from_pixel(w, h, image::Luma([7])));
            let rgb = Picture::Rgb(RgbImage::from_pixel(w, h, image::Rgb([1, 2, 3])));
            for pic in [&grey, &rgb] {
                for f in [2, 4] {
                    let small = w < f || h < f;
                    let d = pic.to_gray_downsampled(f);
                    assert_eq!(d.dimensions(), (w / f, h / f), "{w}x{h} at {f}");
                    match pic.try_to_gray_downsampled(f) {
                        Err(e) => {
                            assert!(small, "{w}x{h} at {f}");
                            assert_eq!(e, DropReason::BadImageSize);
                        }
                        Ok(g) => {
                            assert!(!small, "{w}x{h} at {f}");
                            assert_eq!(g, d);
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn image_encodings() {
        let mut m = Image {
            width: 2,
            height: 1,
            step: 6,
            encoding: "bgr8".into(),
            data: vec![1, 2, 3, 4, 5, 6],
            ..Default::default()
        };
        let f = ImageFrame::try_from(&m).unwrap();
        match &*f.picture {
            Picture::Rgb(i) => assert_eq!(i.as_raw(), &vec![3, 2, 1, 6, 5, 4]),
            Picture::Gray(_) => panic!("expected rgb"),
        }
        m.encoding = "32FC1".into();
        assert_eq!(
            ImageFrame::try_from(&m).unwrap_err(),
            DropReason::BadEncoding
        );
        // 12-bit grey in 16 bits, little endian: 4095 -> 255, 2048 -> 128
        let m16 = Image {
            width: 3,
            height: 1,
            step: 6,
            encoding: "mono16".into(),
            data: [4095u16, 2048, 0]
                .iter()
                .flat_map(|v| v.to_le_bytes())
                .collect(),
            ..Default::default()
        };
        match &*ImageFrame::try_from(&m16).unwrap().picture {
            Picture::Gray(i) => assert_eq!(i.as_raw(), &vec![255, 128, 0]),
            Picture::Rgb(_) => panic!("expected grey"),
        }
        // bgra8: alpha dropped, channels swapped
        let m4 = Image {
            width: 1,
            height: 1,
            step: 4,
            encoding: "bgra8".into(),
            data: vec![10, 20, 30, 255],
            ..Default::default()
        };
        match &*ImageFrame::try_from(&m4).unwrap().picture {
            Picture::Rgb(i) => assert_eq!(i.as_raw(), &vec![30, 20, 10]),
            Picture::Gray(_) => panic!("expected rgb"),
        }
        m.encoding = "rgb8".into();
        m.data.pop();
        assert_eq!(
            ImageFrame::try_from(&m).unwrap_err(),
            DropReason::BadImageSize
        );
        let g = Image {
            width: 2,
            height: 2,
            step: 3,
            encoding: "mono8".into(),
            data: vec![1, 2, 0, 3, 4, 0],
            ..Default::default()
        };
        match &*ImageFrame::try_from(&g).unwrap().picture {
            Picture::Gray(i) => assert_eq!(i.as_raw(), &vec![1, 2, 3, 4]),
            Picture::Rgb(_) => panic!("expected grey"),
        }
    }

    #[test]
    fn nan_odometry_is_refused() {
        let mut m = Odometry {
            header: Header {
                frame_id: "odom".into(),
                ..Default::default()
            },
            ..Default::default()
        };
        m.pose.pose.orientation.w = 1.0;
        assert!(OdomSample::try_from(&m).is_ok());
        m.twist.twist.linear.x = f64::NAN;
        assert_eq!(OdomSample::try_from(&m).unwrap_err(), DropReason::NonFinite);
        m.twist.twist.linear.x = 0.3;
        m.pose.pose.position.y = f64::INFINITY;
        assert_eq!(OdomSample::try_from(&m).unwrap_err(), DropReason::NonFinite);
        m.pose.pose.position.y = 0.0;
        m.pose.pose.orientation.w = 0.0;
        assert_eq!(OdomSample::try_from(&m).unwrap_err(), DropReason::NonFinite);
    }

    #[test]
    fn camera_info_checks() {
        let mut c = CameraInfo {
            width: 640,
            height: 480,
            ..Default::default()
        };
        assert_eq!(
            CameraModel::try_from(&c).unwrap_err(),
            DropReason::BadCameraInfo
        );
        c.k = [400.0, 0.0, 320.0, 0.0, 400.0, 240.0, 0.0, 0.0, 1.0];
        assert!(CameraModel::try_from(&c).is_ok());
        c.p[3] = f64::NAN;
        assert_eq!(
            CameraModel::try_from(&c).unwrap_err(),
            DropReason::NonFinite
        );
    }
}
