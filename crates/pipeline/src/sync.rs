//! Bounded, stamp-ordered message buffers and nearest-stamp lookup (the pipeline's message sync).
//!
//! Every buffer keeps at most `capacity` entries ordered by stamp (ns). A message older than the
//! newest one already buffered is refused (counted as an out-of-order drop by the caller),
//! unless [`HEAL_AFTER`] messages in a row are refused: then the buffered values newer than the
//! message are the odd ones (a lone stamp far ahead, or the old run of a restarted source) and are
//! dropped, so one bad stamp cannot close a topic for good.

use std::collections::VecDeque;

/// Two stamped values around a stamp: (older stamp ns, value), (newer stamp ns, value).
pub type Bracket<'a, T> = ((i64, &'a T), (i64, &'a T));

/// Refused pushes in a row after which a buffer drops its values newer than the next push.
pub const HEAL_AFTER: u32 = 3;

/// A bounded buffer of stamped values in increasing stamp order.
#[derive(Debug, Clone)]
pub struct StampBuffer<T> {
    capacity: usize,
    items: VecDeque<(i64, T)>,
    refused_in_row: u32,
}

/// Why a value was refused by a [`StampBuffer`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PushError {
    /// The stamp (ns) is older than the newest buffered stamp (ns).
    OutOfOrder {
        /// Stamp of the refused value (ns).
        stamp_ns: i64,
        /// Newest buffered stamp (ns).
        newest_ns: i64,
    },
}

impl<T> StampBuffer<T> {
    /// An empty buffer holding at most `capacity` values (at least 1).
    pub fn new(capacity: usize) -> Self {
        Self {
            capacity: capacity.max(1),
            items: VecDeque::new(),
            refused_in_row: 0,
        }
    }

    /// Appends a value; refuses stamps older than the newest (equal stamps replace it), except
    /// after [`HEAL_AFTER`] refusals in a row, when the newer values are dropped instead.
    /// Returns how many newer values were dropped (0 but after such a run of refusals).
    pub fn push(&mut self, stamp_ns: i64, value: T) -> Result<usize, PushError> {
        let mut dropped = 0;
        if let Some((newest_ns, _)) = self.items.back() {
            let newest_ns = *newest_ns;
            if stamp_ns < newest_ns {
                if self.refused_in_row < HEAL_AFTER {
                    self.refused_in_row += 1;
                    return Err(PushError::OutOfOrder {
                        stamp_ns,
                        newest_ns,
                    });
                }
                while self.items.back().is_some_and(|(s, _)| *s > stamp_ns) {
                    self.items.pop_back();
                    dropped += 1;
                }
            }
        }
        self.refused_in_row = 0;
        if self.items.back().is_some_and(|(s, _)| *s == stamp_ns) {
            self.items.pop_back();
        }
        self.items.push_back((stamp_ns, value));
        while self.items.len() > self.capacity {
            self.items.pop_front();
        }
        Ok(dropped)
    }

    /// Number of buffered values.
    pub fn len(&self) -> usize {
        self.items.len()
    }

    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.items.is_empty()
    }

    /// Removes everything.
    pub fn clear(&mut self) {
        self.items.clear();
    }

    /// Newest stamp (ns), if any.
    pub fn newest_ns(&self) -> Option<i64> {
        self.items.back().map(|(s, _)| *s)
    }

    /// Newest value with its stamp (ns).
    pub fn newest(&self) -> Option<(i64, &T)> {
        self.items.back().map(|(s, v)| (*s, v))
    }

    /// The value whose stamp is nearest `stamp_ns`, if within `tolerance_ns`; ties go to the older.
    pub fn nearest(&self, stamp_ns: i64, tolerance_ns: i64) -> Option<(i64, &T)> {
        let idx = self.items.partition_point(|(s, _)| *s < stamp_ns);
        let mut best: Option<(i64, usize)> = None;
        for i in [idx.wrapping_sub(1), idx] {
            if let Some((s, _)) = self.items.get(i) {
                let d = (s - stamp_ns).abs();
                if d <= tolerance_ns && best.is_none_or(|(bd, _)| d < bd) {
                    best = Some((d, i));
                }
            }
        }
        best.and_then(|(_, i)| self.items.get(i))
            .map(|(s, v)| (*s, v))
    }

    /// The two values bracketing `stamp_ns` (older <= stamp <= newer), both within `tolerance_ns` of it.
    pub fn bracket(&self, stamp_ns: i64, tolerance_ns: i64) -> Option<Bracket<'_, T>> {
        let idx = self.items.partition_point(|(s, _)| *s <= stamp_ns);
        let a = self.items.get(idx.checked_sub(1)?)?;
        let b = self.items.get(idx).unwrap_or(a);
        if stamp_ns - a.0 > tolerance_ns || b.0 - stamp_ns > tolerance_ns {
            return None;
        }
        Some(((a.0, &a.1), (b.0, &b.1)))
    }

    /// Removes and returns every value with a stamp <= `stamp_ns`, oldest first.
    pub fn drain_until(&mut self, stamp_ns: i64) -> Vec<(i64, T)> {
        let n = self.items.partition_point(|(s, _)| *s <= stamp_ns);
        self.items.drain(..n).collect()
    }

    /// Removes and returns the value with exactly this stamp, if present.
    pub fn take_exact(&mut self, stamp_ns: i64) -> Option<T> {
        let i = self.items.iter().position(|(s, _)| *s == stamp_ns)?;
        self.items.remove(i).map(|(_, v)| v)
    }

    /// Drops every value older than `stamp_ns`.
    pub fn prune_before(&mut self, stamp_ns: i64) {
        while self.items.front().is_some_and(|(s, _)| *s < stamp_ns) {
            self.items.pop_front();
        }
    }

    /// Iterates (stamp ns, value) oldest first.
    pub fn iter(&self) -> impl Iterator<Item = (i64, &T)> {
        self.items.iter().map(|(s, v)| (*s, v))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bounded_and_ordered() {
        let mut b = StampBuffer::new(3);
        for s in [10, 20, 30, 40] {
            b.push(s, s * 2).unwrap();
        }
        assert_eq!(b.len(), 3);
        assert_eq!(
            b.iter().map(|(s, _)| s).collect::<Vec<_>>(),
            vec![20, 30, 40]
        );
        assert_eq!(
            b.push(35, 0),
            Err(PushError::OutOfOrder {
                stamp_ns: 35,
                newest_ns: 40
            })
        );
        b.push(40, 1).unwrap();
        assert_eq!(b.newest(), Some((40, &1)));
    }

    #[test]
    fn a_lone_stamp_far_ahead_is_dropped_after_three_refusals() {
        let mut b = StampBuffer::new(10);
        for s in [10, 20, 30] {
            b.push(s, s).unwrap();
        }
        b.push(3_600_000, 0).unwrap(); // an hour ahead
        for s in [40, 50, 60] {
            assert!(b.push(s, s).is_err());
        }
        assert_eq!(b.push(70, 70), Ok(1));
        assert_eq!(
            b.iter().map(|(s, _)| s).collect::<Vec<_>>(),
            vec![10, 20, 30, 70]
        );
        // A lone stamp back is refused once and the stream goes on.
        assert!(b.push(5, 5).is_err());
        b.push(80, 80).unwrap();
        assert!(b.push(75, 75).is_err());
        assert!(b.push(76, 76).is_err());
        assert_eq!(b.push(90, 90), Ok(0));
        assert_eq!(b.newest(), Some((90, &90)));
    }

    #[test]
    fn nearest_and_bracket() {
        let mut b = StampBuffer::new(10);
        for s in [100, 200, 300] {
            b.push(s, s).unwrap();
        }
        assert_eq!(b.nearest(240, 50).map(|x| x.0), Some(200));
        assert_eq!(b.nearest(260, 50).map(|x| x.0), Some(300));
        assert_eq!(b.nearest(250, 50).map(|x| x.0), Some(200));
        assert_eq!(b.nearest(400, 50), None);
        let ((a, _), (c, _)) = b.bracket(250, 60).unwrap();
        assert_eq!((a, c), (200, 300));
        assert!(b.bracket(50, 60).is_none());
        assert_eq!(b.drain_until(200).len(), 2);
        assert_eq!(b.len(), 1);
    }
}
