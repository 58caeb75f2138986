//! Poses: the tf tree (latest transform per child frame, /tf and /tf_static alike) and base_link
//! in odom interpolated between VO messages at a frame stamp.

use std::collections::BTreeMap;

use nalgebra::{Isometry3, Translation3};

use crate::input::{OdomSample, TfEdge};
use crate::sync::StampBuffer;

/// Longest chain of frames followed up to a tree root (guards against loops).
const MAX_CHAIN_FRAMES: usize = 32;

/// The latest transform of every child frame: child -> (parent, parent_from_child).
#[derive(Debug, Clone, Default)]
pub(crate) struct TfTree {
    edges: BTreeMap<String, (String, Isometry3<f64>)>,
}

impl TfTree {
    /// Stores (or replaces) the transform of `edge.child`.
    pub fn insert(&mut self, edge: TfEdge) {
        self.edges
            .insert(edge.child, (edge.parent, edge.parent_from_child));
    }

    /// `target_from_source` through the tree; `None` when either frame is unknown, they have
    /// no common root, or a chain is longer than 32 frames.
    pub fn lookup(&self, target: &str, source: &str) -> Option<Isometry3<f64>> {
        let chain = |start: &str| -> Option<(String, Isometry3<f64>)> {
            let mut frame = start.trim_start_matches('/').to_string();
            let mut root_from = Isometry3::identity();
            for _ in 0..MAX_CHAIN_FRAMES {
                match self.edges.get(&frame) {
                    Some((parent, parent_from_child)) => {
                        root_from = parent_from_child * root_from;
                        frame = parent.clone();
                    }
                    None => return Some((frame, root_from)),
                }
            }
            None
        };
        let (ra, root_from_target) = chain(target)?;
        let (rb, root_from_source) = chain(source)?;
        if ra != rb {
            return None;
        }
        Some(root_from_target.inverse() * root_from_source)
    }
}

/// base_link in odom at `stamp_ns`: the VO poses bracketing it (within `tol_ns`) interpolated
/// (translation lerp, rotation slerp).
pub(crate) fn odom_from_base_at(
    vo: &StampBuffer<OdomSample>,
    stamp_ns: i64,
    tol_ns: i64,
) -> Option<Isometry3<f64>> {
    let ((sa, a), (sb, b)) = vo.bracket(stamp_ns, tol_ns)?;
    if sb == sa {
        return Some(a.odom_from_base);
    }
    let t = (stamp_ns - sa) as f64 / (sb - sa) as f64;
    let tr = a
        .odom_from_base
        .translation
        .vector
        .lerp(&b.odom_from_base.translation.vector, t);
    let rot = a
        .odom_from_base
        .rotation
        .try_slerp(&b.odom_from_base.rotation, t, 1e-9)
        .unwrap_or(a.odom_from_base.rotation);
    Some(Isometry3::from_parts(Translation3::from(tr), rot))
}
