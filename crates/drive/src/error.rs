//! Errors of the closed-loop drive.

/// Everything that can go wrong in a drive.
#[derive(Debug, thiserror::Error)]
pub enum DriveError {
    /// A drive or planner setting breaks a rule.
    #[error("invalid drive parameter `{field}` = {value}: must be {rule}")]
    Param {
        /// Setting name.
        field: &'static str,
        /// Offending value, formatted.
        value: String,
        /// The rule it breaks.
        rule: &'static str,
    },
    /// A point outside the world's map.
    #[error("point ({:.2}, {:.2}) m is outside the world's map", point_m[0], point_m[1])]
    OffMap {
        /// The point (world frame, m).
        point_m: [f64; 2],
    },
    /// No passable path joins two points.
    #[error(
        "no passable path from ({:.2}, {:.2}) to ({:.2}, {:.2}) m (slope limit or map edge)",
        from_m[0], from_m[1], to_m[0], to_m[1]
    )]
    NoPath {
        /// Start (world frame, m).
        from_m: [f64; 2],
        /// Goal (world frame, m).
        to_m: [f64; 2],
    },
    /// Not enough goals could be drawn in the world.
    #[error(
        "drew {drawn} of {wanted} goals: the world has too few passable cells far enough apart"
    )]
    TooFewGoals {
        /// Goals drawn.
        drawn: usize,
        /// Goals asked for.
        wanted: usize,
    },
    /// A costmap message the planner cannot read.
    #[error("unreadable costmap: {reason}")]
    BadCostmap {
        /// What is wrong with it.
        reason: &'static str,
    },
    /// The simulator failed.
    #[error(transparent)]
    Sim(#[from] slipmap_sim::SimError),
    /// The slipmap pipeline failed.
    #[error(transparent)]
    Pipeline(#[from] slipmap_pipeline::PipelineError),
    /// Writing the drive bag failed.
    #[error(transparent)]
    Bag(#[from] slipmap_bag::BagError),
    /// Encoding a message for the drive bag failed.
    #[error("encoding a message on {topic} for the drive bag")]
    Encode {
        /// Topic of the message.
        topic: String,
        /// The encoder's error.
        #[source]
        source: slipmap_msgs::MsgError,
    },
}

/// Result alias of the drive.
pub type Result<T> = std::result::Result<T, DriveError>;

/// Ok when `ok`, else a [`DriveError::Param`].
pub(crate) fn check(
    field: &'static str,
    value: impl std::fmt::Display,
    ok: bool,
    rule: &'static str,
) -> Result<()> {
    if ok {
        Ok(())
    } else {
        Err(DriveError::Param {
            field,
            value: value.to_string(),
            rule,
        })
    }
}
