//! Frame sync: converting inputs into the stamp-ordered buffers (counting drops), pairing each
//! left image with its right image (or disparity image), waiting for odometry at or after its
//! stamp, and frame decimation. Also the per-frame lookups into the buffers: the camera model
//! and the IMU attitude.

use nalgebra::{Quaternion, UnitQuaternion, Vector4};
use slipmap_geometry::PinholeCamera;
use slipmap_msgs::sensor_msgs::CompressedImage;

use crate::compressed::decompress;
use crate::input::{
    Attitude, CameraModel, DisparityFrame, DropReason, ImageFrame, Input, OdomSample, TfEdge,
};
use crate::params::Params;
use crate::state::Drops;
use crate::sync::StampBuffer;
use crate::tf::TfTree;

/// Images kept waiting for their partner / odometry.
pub(crate) const IMAGE_BUFFER_LEN: usize = 8;
/// IMU orientations within this much (ns) of a frame's stamp are averaged for its attitude.
const ATTITUDE_WINDOW_NS: i64 = 50_000_000;

/// A synchronised stereo frame, ready to process.
#[derive(Debug)]
pub(crate) struct SyncedFrame {
    /// Stamp of the left image (ns).
    pub stamp_ns: i64,
    /// The left image.
    pub left: ImageFrame,
    /// The right image (None when a disparity image was paired instead).
    pub right: Option<ImageFrame>,
    /// The disparity image paired with the left image, if any.
    pub disparity: Option<DisparityFrame>,
}

/// Every stamp-ordered input buffer, the latest camera infos and the frame counter.
pub(crate) struct FrameSync {
    pub left: StampBuffer<ImageFrame>,
    pub right: StampBuffer<ImageFrame>,
    pub disparity: StampBuffer<DisparityFrame>,
    pub imu: StampBuffer<Attitude>,
    pub global_pose: StampBuffer<Attitude>,
    pub wheel: StampBuffer<OdomSample>,
    pub vo: StampBuffer<OdomSample>,
    pub left_info: Option<CameraModel>,
    pub right_info: Option<CameraModel>,
    /// Synchronised frames so far, decimated ones included.
    frame_counter: u64,
    /// Whether a raw (uncompressed) image has arrived on the left / right camera: from then on
    /// that camera's compressed images are duplicates and dropped.
    raw_seen: [bool; 2],
}

impl FrameSync {
    /// Empty buffers: images hold [`IMAGE_BUFFER_LEN`], the others `buffer_len` messages.
    pub fn new(buffer_len: usize) -> Self {
        Self {
            left: StampBuffer::new(IMAGE_BUFFER_LEN),
            right: StampBuffer::new(IMAGE_BUFFER_LEN),
            disparity: StampBuffer::new(IMAGE_BUFFER_LEN),
            imu: StampBuffer::new(buffer_len),
            global_pose: StampBuffer::new(buffer_len),
            wheel: StampBuffer::new(buffer_len),
            vo: StampBuffer::new(buffer_len),
            left_info: None,
            right_info: None,
            frame_counter: 0,
            raw_seen: [false; 2],
        }
    }

    /// Empties every buffer (a map reset); camera infos and the frame counter are kept.
    pub fn clear(&mut self) {
        self.left.clear();
        self.right.clear();
        self.disparity.clear();
        self.imu.clear();
        self.global_pose.clear();
        self.wheel.clear();
        self.vo.clear();
    }

    /// Buffers a compressed image of camera `side` (0 left, 1 right) once decoded, unless the
    /// camera also sends raw images (then it is a counted duplicate).
    fn accept_compressed(&mut self, side: usize, m: &CompressedImage, drops: &mut Drops) {
        if self.raw_seen[side] {
            drops.count(DropReason::CompressedDuplicate);
            return;
        }
        let s = m.header.stamp.to_nanos();
        let frame = decompress(m).and_then(|raw| ImageFrame::try_from(&raw));
        let buf = if side == 0 {
            &mut self.left
        } else {
            &mut self.right
        };
        buffer(buf, s, frame, drops);
    }

    /// Converts one input into its buffer (camera infos kept, tf edges stored in `tf`), counting
    /// what cannot be converted or comes out of order. Returns a VO message that was buffered
    /// (its stamp and sample), for the slip stage.
    pub fn accept(
        &mut self,
        input: Input,
        tf: &mut TfTree,
        params: &Params,
        drops: &mut Drops,
    ) -> Option<(i64, OdomSample)> {
        match input {
            Input::Clock(_) => {}
            Input::LeftInfo(m) => match CameraModel::try_from(&m) {
                Ok(c) => self.left_info = Some(c),
                Err(r) => drops.count(r),
            },
            Input::RightInfo(m) => match CameraModel::try_from(&m) {
                Ok(c) => self.right_info = Some(c),
                Err(r) => drops.count(r),
            },
            Input::Tf(m) | Input::TfStatic(m) => {
                for t in &m.transforms {
                    match TfEdge::try_from(t) {
                        Ok(e) => tf.insert(e),
                        Err(r) => drops.count(r),
                    }
                }
            }
            Input::Imu(m) => {
                let s = m.header.stamp.to_nanos();
                buffer(&mut self.imu, s, Attitude::try_from(&m), drops);
            }
            Input::GlobalPose(m) => {
                let s = m.header.stamp.to_nanos();
                buffer(&mut self.global_pose, s, Attitude::try_from(&m), drops);
            }
            Input::WheelOdom(m) => {
                let s = m.header.stamp.to_nanos();
                buffer(&mut self.wheel, s, OdomSample::try_from(&m), drops);
            }
            Input::VoOdom(m) => {
                let s = m.header.stamp.to_nanos();
                match OdomSample::try_from(&m) {
                    Ok(o)
                        if !o.frame_id.is_empty()
                            && o.frame_id.trim_start_matches('/') != params.odom_frame =>
                    {
                        drops.count(DropReason::WrongFrame)
                    }
                    Ok(o) => {
                        if buffer(&mut self.vo, s, Ok(o.clone()), drops) {
                            return Some((s, o));
                        }
                    }
                    Err(r) => drops.count(r),
                }
            }
            Input::LeftImage(m) => {
                self.raw_seen[0] = true;
                let s = m.header.stamp.to_nanos();
                buffer(&mut self.left, s, ImageFrame::try_from(&m), drops);
            }
            Input::RightImage(m) => {
                self.raw_seen[1] = true;
                let s = m.header.stamp.to_nanos();
                buffer(&mut self.right, s, ImageFrame::try_from(&m), drops);
            }
            Input::LeftCompressed(m) => self.accept_compressed(0, &m, drops),
            Input::RightCompressed(m) => self.accept_compressed(1, &m, drops),
            Input::Disparity(m) => {
                let s = m.header.stamp.to_nanos();
                buffer(&mut self.disparity, s, DisparityFrame::try_from(&m), drops);
            }
        }
        None
    }

    /// The next frame to process, oldest left image first: paired with the right image (or the
    /// disparity image, once any has arrived) within `stereo_sync_tolerance_s`, once VO has
    /// reached its stamp, and not decimated. Images that can no longer be paired or that wait
    /// too long are dropped (counted). `None` when the oldest image must wait for more input.
    pub fn next_frame(&mut self, params: &Params, drops: &mut Drops) -> Option<SyncedFrame> {
        let stereo_tol = (params.stereo_sync_tolerance_s * 1e9) as i64;
        loop {
            let (ls, _) = self.left.iter().next()?;
            let use_disp = !self.disparity.is_empty();
            let partner = if use_disp {
                self.disparity.nearest(ls, stereo_tol).map(|(s, _)| s)
            } else {
                self.right.nearest(ls, stereo_tol).map(|(s, _)| s)
            };
            let Some(ps) = partner else {
                // Wait for the partner unless it can no longer come.
                let newest = if use_disp {
                    self.disparity.newest_ns()
                } else {
                    self.right.newest_ns()
                };
                if newest.is_some_and(|n| n > ls + stereo_tol)
                    || self.left.len() >= IMAGE_BUFFER_LEN
                {
                    self.left.take_exact(ls);
                    drops.count(DropReason::UnpairedImage);
                    continue;
                }
                return None;
            };
            // Wait for odometry at or after the frame stamp.
            match self.vo.newest_ns() {
                Some(n) if n >= ls => {}
                _ if self.left.len() >= IMAGE_BUFFER_LEN => {
                    self.left.take_exact(ls);
                    drops.count(DropReason::NoOdometry);
                    continue;
                }
                _ => return None,
            }
            let left = self.left.take_exact(ls)?;
            let right = if use_disp {
                None
            } else {
                self.right.take_exact(ps)
            };
            let disparity = if use_disp {
                self.disparity.take_exact(ps)
            } else {
                None
            };
            self.right.prune_before(ls - stereo_tol);
            self.disparity.prune_before(ls - stereo_tol);
            self.frame_counter += 1;
            if !(self.frame_counter - 1).is_multiple_of(params.frame_decimation as u64) {
                drops.count(DropReason::Decimated);
                continue;
            }
            return Some(SyncedFrame {
                stamp_ns: ls,
                left,
                right,
                disparity,
            });
        }
    }

    /// The left camera for a left image and the stereo baseline (m; 0 when the right camera
    /// info has no focal length), from the latest camera infos.
    pub fn camera(&self, left: &ImageFrame) -> Result<(PinholeCamera, f64), DropReason> {
        let (Some(li), Some(ri)) = (self.left_info.as_ref(), self.right_info.as_ref()) else {
            return Err(DropReason::MissingCameraInfo);
        };
        let (w, h) = left.picture.size_px();
        if li.width_px != w || li.height_px != h {
            return Err(DropReason::BadImageSize);
        }
        let camera = PinholeCamera::from_k(&li.k, w, h).map_err(|_| DropReason::BadCameraInfo)?;
        let baseline_m = if ri.p[0] > 0.0 {
            -ri.p[3] / ri.p[0]
        } else {
            0.0
        };
        Ok((camera, baseline_m))
    }

    /// Body attitude at `stamp_ns` (within `tol_ns`): the mean of the IMU orientations within
    /// [`ATTITUDE_WINDOW_NS`] of it (the ones buffered so far), else the nearest IMU
    /// orientation, else the global pose's. Averaging the 5-20 readings of a 50-200 Hz IMU takes
    /// the per-reading tilt noise (0.1-0.3 deg on the randomized worlds) down, which tilted each
    /// frame's points: slope RMS 0.65 -> 0.57 deg, 0.88 -> 0.79 deg, 1.59 -> 1.50 deg on three
    /// randomized worlds.
    pub fn attitude_at(&self, stamp_ns: i64, tol_ns: i64) -> Option<UnitQuaternion<f64>> {
        if let Some((_, near)) = self.imu.nearest(stamp_ns, tol_ns) {
            let near = near.world_from_body;
            let w = ATTITUDE_WINDOW_NS.min(tol_ns);
            let mut sum = Vector4::zeros();
            for (s, a) in self.imu.iter() {
                if (s - stamp_ns).abs() <= w {
                    // q and -q are the same rotation: add them on the nearest one's side.
                    let q = a.world_from_body.into_inner().coords;
                    sum += if q.dot(&near.coords) < 0.0 { -q } else { q };
                }
            }
            return Some(if sum.norm() > 1e-9 {
                UnitQuaternion::from_quaternion(Quaternion::from(sum))
            } else {
                near
            });
        }
        self.global_pose
            .nearest(stamp_ns, tol_ns)
            .map(|(_, a)| a.world_from_body)
    }
}

/// Pushes a converted message into a buffer, counting a failed conversion, an out-of-order
/// stamp or a buffered stamp outlier dropped; returns true when accepted.
fn buffer<T>(
    buf: &mut StampBuffer<T>,
    stamp_ns: i64,
    v: Result<T, DropReason>,
    drops: &mut Drops,
) -> bool {
    let v = match v {
        Ok(v) => v,
        Err(r) => {
            drops.count(r);
            return false;
        }
    };
    match buf.push(stamp_ns, v) {
        Ok(outliers) => {
            if outliers > 0 {
                tracing::warn!(
                    stamp_ns,
                    outliers,
                    "stamps ran behind a buffered one for {} messages: the newer one(s) dropped",
                    crate::sync::HEAL_AFTER
                );
                for _ in 0..outliers {
                    drops.count(DropReason::StampOutlier);
                }
            }
            true
        }
        Err(_) => {
            drops.count(DropReason::OutOfOrder);
            false
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn attitude_averages_the_imu_readings_around_the_frame() {
        // 100 Hz readings of a body pitched 5 deg nose up and yawed 120 deg (the IMU's own yaw
        // reference), each with +-0.3 deg of roll and pitch noise (alternating signs).
        let mut sync = FrameSync::new(200);
        let truth = UnitQuaternion::from_euler_angles(0.0, -5f64.to_radians(), 2.1);
        for k in 0..100i64 {
            let e = if k % 2 == 0 { 0.3f64 } else { -0.3 }.to_radians();
            let q = truth * UnitQuaternion::from_euler_angles(e, -e, 0.0);
            // Stored as -q half of the time: the same rotation.
            let q = if k % 3 == 0 {
                UnitQuaternion::new_unchecked(-q.into_inner())
            } else {
                q
            };
            let a = Attitude { world_from_body: q };
            sync.imu.push(k * 10_000_000, a).unwrap();
        }
        let tol = 100_000_000;
        let stamp = 500_000_000;
        let got = sync.attitude_at(stamp, tol).unwrap();
        assert!(
            got.angle_to(&truth).to_degrees() < 0.05,
            "{}",
            got.angle_to(&truth).to_degrees()
        );
        // The nearest reading alone is 0.42 deg off.
        let (_, near) = sync.imu.nearest(stamp, tol).unwrap();
        assert!(near.world_from_body.angle_to(&truth).to_degrees() > 0.4);
        // Nothing within the tolerance: no attitude (the caller falls back to the odometry's).
        assert!(sync.attitude_at(5_000_000_000, tol).is_none());
    }
}
