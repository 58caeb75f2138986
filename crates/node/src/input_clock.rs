//! The time (ns) the node hands the pipeline with each input, made from the inputs' header
//! stamps.
//!
//! DDS delivers topics independently: a reliable queue catching up (odometry under load) arrives
//! behind a keep-last-1 `/clock`, which the pipeline would take for a clock jump backwards and
//! reset its map. So the clock is the newest stamp seen on any topic, and goes backwards only
//! when a topic goes back by more than the jump threshold (a restarted bag or simulator), which
//! still resets the pipeline as intended.
//!
//! A jump, forwards past the newest stamp or backwards on a topic, by more than the threshold is
//! taken only once a second message confirms it (lands within the threshold of the first): a
//! lone message stamped an hour ahead would otherwise freeze the clock there, and a lone one
//! stamped 30 s back would reset the map. The lone message itself is still handed on (with the
//! unchanged clock); the pipeline's stamp buffers refuse or outlive it.

/// The node's input clock (see the module docs).
#[derive(Debug, Clone)]
pub(crate) struct InputClock {
    newest_ns: i64,
    last_per_topic_ns: Vec<i64>,
    jump_ns: i64,
    /// A stamp (ns) more than `jump_ns` from the clock, waiting for a second one near it.
    pending_ns: Option<i64>,
    /// Jumps not (yet) confirmed: lone outlier stamps.
    unconfirmed: u64,
}

impl InputClock {
    /// A clock for `n_topics` topics that takes jumps of more than `jump_ns` as real only when
    /// confirmed.
    pub(crate) fn new(n_topics: usize, jump_ns: i64) -> Self {
        InputClock {
            newest_ns: 0,
            last_per_topic_ns: vec![i64::MIN; n_topics],
            jump_ns: jump_ns.max(0),
            pending_ns: None,
            unconfirmed: 0,
        }
    }

    /// Jumps seen that no second message has confirmed (so far): lone outlier stamps.
    pub(crate) fn unconfirmed_jumps(&self) -> u64 {
        self.unconfirmed
    }

    /// True when `stamp_ns` confirms the pending jump; otherwise it becomes the pending one.
    fn confirms(&mut self, stamp_ns: i64) -> bool {
        if self
            .pending_ns
            .is_some_and(|p| stamp_ns.abs_diff(p) <= self.jump_ns.unsigned_abs())
        {
            self.pending_ns = None;
            self.unconfirmed = self.unconfirmed.saturating_sub(1);
            return true;
        }
        self.pending_ns = Some(stamp_ns);
        self.unconfirmed += 1;
        false
    }

    /// The time to pass with a message of topic `topic` stamped `stamp_ns` (<= 0: no stamp).
    pub(crate) fn time_for(&mut self, topic: usize, stamp_ns: i64) -> i64 {
        if stamp_ns <= 0 {
            return self.newest_ns;
        }
        let Some(last) = self.last_per_topic_ns.get(topic).copied() else {
            return self.newest_ns.max(stamp_ns);
        };
        let back = last != i64::MIN && stamp_ns < last.saturating_sub(self.jump_ns);
        let ahead = self.newest_ns > 0 && stamp_ns > self.newest_ns.saturating_add(self.jump_ns);
        if back || ahead {
            if !self.confirms(stamp_ns) {
                return self.newest_ns;
            }
            if back {
                // A source went back in time: a genuine restart.
                self.last_per_topic_ns.fill(i64::MIN);
                self.last_per_topic_ns[topic] = stamp_ns;
                self.newest_ns = stamp_ns;
                return stamp_ns;
            }
        } else {
            self.pending_ns = None;
        }
        self.last_per_topic_ns[topic] = last.max(stamp_ns);
        self.newest_ns = self.newest_ns.max(stamp_ns);
        self.newest_ns
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: i64 = 1_000_000_000;

    #[test]
    fn late_topics_do_not_look_like_a_clock_jump() {
        let mut c = InputClock::new(2, S);
        assert_eq!(c.time_for(0, 3 * S), 3 * S); // /clock ahead
        assert_eq!(c.time_for(1, S), 3 * S); // odometry 2 s behind: the newest time is kept
        assert_eq!(c.time_for(1, S + 1), 3 * S);
        assert_eq!(c.time_for(0, 0), 3 * S); // no stamp
        assert_eq!(c.time_for(0, 4 * S), 4 * S);
        assert_eq!(c.unconfirmed_jumps(), 0);
    }

    #[test]
    fn a_restart_confirmed_by_a_second_message_goes_back() {
        let mut c = InputClock::new(2, S);
        c.time_for(0, 10 * S);
        c.time_for(1, 10 * S);
        // Small reordering on one topic: kept monotone.
        assert_eq!(c.time_for(0, 10 * S - S / 2), 10 * S);
        // The source restarted: more than the threshold back, then a second message agrees.
        assert_eq!(c.time_for(0, 2 * S), 10 * S);
        assert_eq!(c.time_for(1, 2 * S + 5), 2 * S + 5);
        assert_eq!(c.time_for(0, 3 * S), 3 * S);
        assert_eq!(c.unconfirmed_jumps(), 0);
    }

    #[test]
    fn lone_stamps_far_ahead_or_back_do_not_move_the_clock() {
        let mut c = InputClock::new(2, S);
        c.time_for(0, 10 * S);
        c.time_for(1, 10 * S);
        // One IMU message an hour ahead: the clock stays, the next message is normal.
        assert_eq!(c.time_for(1, 3610 * S), 10 * S);
        assert_eq!(c.time_for(0, 10 * S + 10), 10 * S + 10);
        assert_eq!(c.time_for(1, 10 * S + 20), 10 * S + 20);
        // One message 30 s back: no restart.
        assert_eq!(c.time_for(0, S / 2), 10 * S + 20);
        assert_eq!(c.time_for(0, 10 * S + 30), 10 * S + 30);
        assert_eq!(c.unconfirmed_jumps(), 2);
        // Two far-apart outliers do not confirm each other.
        assert_eq!(c.time_for(1, 3610 * S), 10 * S + 30);
        assert_eq!(c.time_for(1, 7210 * S), 10 * S + 30);
        assert_eq!(c.unconfirmed_jumps(), 4);
        // A real step ahead (every topic after a pause) is taken at its second message.
        assert_eq!(c.time_for(0, 7211 * S), 7211 * S);
        assert_eq!(c.time_for(1, 7211 * S + 1), 7211 * S + 1);
        assert_eq!(c.unconfirmed_jumps(), 3);
    }
}
