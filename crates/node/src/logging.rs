//! Logging set-up shared by the `slipmap` and `slipmap_node` binaries: one filter (the DDS
//! stack's chatter quieted unless asked for) and a rate limit on repeated identical warnings.
//!
//! RustDDS logs about 100 lines a second at INFO/WARN in a normal run (`PollEventSender.send:
//! Resource temporarily unavailable`, `No locators for RtpsReaderProxy`); [`filter_directives`]
//! keeps its errors only, unless the filter names `rustdds` (or `ros2_client`) itself. A warning
//! or error repeated with the same text is shown once, then at most once per
//! [`REPEAT_WINDOW`] with the number of repeats left out since (see [`RateLimiter`]).

use std::collections::BTreeMap;
use std::fmt;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use tracing::field::{Field, Visit};
use tracing::{Event, Level, Subscriber};
use tracing_subscriber::fmt::format::{Format, Writer};
use tracing_subscriber::fmt::{FmtContext, FormatEvent, FormatFields};
use tracing_subscriber::registry::LookupSpan;
use tracing_subscriber::EnvFilter;

/// Directives added for the DDS stack when the filter does not name these targets.
pub const DDS_DIRECTIVES: [(&str, &str); 2] = [("rustdds", "error"), ("ros2_client", "warn")];

/// How often a repeated identical warning is shown at most (with its repeat count).
pub const REPEAT_WINDOW: Duration = Duration::from_secs(10);

/// Distinct messages remembered by the rate limiter before old ones are forgotten.
const MAX_REMEMBERED: usize = 1024;

/// The filter directives for `user` (EnvFilter syntax, e.g. `info` or `RUST_LOG`): `user` plus
/// [`DDS_DIRECTIVES`] for the DDS targets it does not mention.
pub fn filter_directives(user: &str) -> String {
    let user = user.trim();
    let mut out = String::from(user);
    for (target, level) in DDS_DIRECTIVES {
        let named = user
            .split(',')
            .any(|d| d.trim().split(['=', '[']).next() == Some(target));
        if !named {
            if !out.is_empty() {
                out.push(',');
            }
            out.push_str(&format!("{target}={level}"));
        }
    }
    out
}

/// The `EnvFilter` of [`filter_directives`]`(user)`; an invalid `user` falls back to `info`
/// (with the DDS directives) and the error is returned for the caller to report.
pub fn env_filter(user: &str) -> (EnvFilter, Option<String>) {
    match EnvFilter::try_new(filter_directives(user)) {
        Ok(f) => (f, None),
        Err(e) => (
            EnvFilter::new(filter_directives("info")),
            Some(format!("bad log filter `{user}` ({e}); using `info`")),
        ),
    }
}

/// Installs the global subscriber of a binary: stderr, `RUST_LOG` if set (else `default`),
/// filtered by [`env_filter`] and rate-limited by [`RateLimited`]. A second call is a no-op.
pub fn init(default: &str) {
    let user = std::env::var("RUST_LOG")
        .ok()
        .filter(|s| !s.trim().is_empty())
        .unwrap_or_else(|| default.to_string());
    let (filter, bad) = env_filter(&user);
    let installed = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .event_format(RateLimited::new(Format::default(), REPEAT_WINDOW))
        .try_init()
        .is_ok();
    if let (true, Some(msg)) = (installed, bad) {
        tracing::warn!("{msg}");
    }
}

/// What to do with one occurrence of a message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Show it; `suppressed` identical ones were left out since it was last shown.
    Show {
        /// Repeats left out since the message was last shown.
        suppressed: u64,
    },
    /// Leave it out (counted).
    Suppress,
}

#[derive(Debug, Clone, Copy)]
struct Seen {
    shown_at: Instant,
    suppressed: u64,
}

/// Rate limit per message: the first occurrence is shown, repeats within `window` of the last
/// shown one are counted and left out, the first repeat after the window is shown with that
/// count (so a message repeated forever shows once per window). Time is given by the caller.
#[derive(Debug)]
pub struct RateLimiter {
    window: Duration,
    seen: BTreeMap<String, Seen>,
}

impl RateLimiter {
    /// A limiter showing each message at most once per `window`.
    pub fn new(window: Duration) -> Self {
        Self {
            window,
            seen: BTreeMap::new(),
        }
    }

    /// The verdict for message `key` occurring at `now`.
    pub fn check(&mut self, key: &str, now: Instant) -> Verdict {
        if let Some(s) = self.seen.get_mut(key) {
            if now.saturating_duration_since(s.shown_at) < self.window {
                s.suppressed += 1;
                return Verdict::Suppress;
            }
            let suppressed = s.suppressed;
            *s = Seen {
                shown_at: now,
                suppressed: 0,
            };
            return Verdict::Show { suppressed };
        }
        if self.seen.len() >= MAX_REMEMBERED {
            let window = self.window;
            self.seen
                .retain(|_, s| now.saturating_duration_since(s.shown_at) < window);
            if self.seen.len() >= MAX_REMEMBERED {
                self.seen.clear();
            }
        }
        self.seen.insert(
            key.to_string(),
            Seen {
                shown_at: now,
                suppressed: 0,
            },
        );
        Verdict::Show { suppressed: 0 }
    }

    /// Messages currently remembered.
    pub fn len(&self) -> usize {
        self.seen.len()
    }

    /// Whether no message is remembered.
    pub fn is_empty(&self) -> bool {
        self.seen.is_empty()
    }
}

/// Renders every field of an event (`message` first as is, others as `name=value`).
#[derive(Default)]
struct Text(String);

impl Visit for Text {
    fn record_debug(&mut self, field: &Field, value: &dyn fmt::Debug) {
        use std::fmt::Write;
        if field.name() == "message" {
            let _ = write!(self.0, "{value:?};");
        } else {
            let _ = write!(self.0, "{}={value:?};", field.name());
        }
    }
}

/// An event formatter that rate-limits WARN and ERROR events (per level, target and text, see
/// [`RateLimiter`]) and formats the rest with `inner`; a warning shown after repeats says how
/// many were left out.
pub struct RateLimited<E> {
    inner: E,
    window: Duration,
    limiter: Mutex<RateLimiter>,
}

impl<E> RateLimited<E> {
    /// Wraps `inner`, showing a repeated warning at most once per `window`.
    pub fn new(inner: E, window: Duration) -> Self {
        Self {
            inner,
            window,
            limiter: Mutex::new(RateLimiter::new(window)),
        }
    }
}

impl<S, N, E> FormatEvent<S, N> for RateLimited<E>
where
    S: Subscriber + for<'a> LookupSpan<'a>,
    N: for<'a> FormatFields<'a> + 'static,
    E: FormatEvent<S, N>,
{
    fn format_event(
        &self,
        ctx: &FmtContext<'_, S, N>,
        mut writer: Writer<'_>,
        event: &Event<'_>,
    ) -> fmt::Result {
        let meta = event.metadata();
        if *meta.level() > Level::WARN {
            return self.inner.format_event(ctx, writer, event);
        }
        let mut text = Text::default();
        event.record(&mut text);
        let key = format!("{} {} {}", meta.level(), meta.target(), text.0);
        let verdict = self
            .limiter
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .check(&key, Instant::now());
        match verdict {
            Verdict::Suppress => Ok(()),
            Verdict::Show { suppressed: 0 } => self.inner.format_event(ctx, writer, event),
            Verdict::Show { suppressed } => {
                let mut line = String::new();
                self.inner
                    .format_event(ctx, Writer::new(&mut line), event)?;
                let line = line.trim_end_matches('\n');
                let secs = self.window.as_secs_f64();
                writeln!(
                    writer,
                    "{line} (and {suppressed} more like it in the last {secs} s)"
                )
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;

    #[test]
    fn dds_targets_are_quieted_unless_named() {
        assert_eq!(
            filter_directives("info"),
            "info,rustdds=error,ros2_client=warn"
        );
        assert_eq!(filter_directives(""), "rustdds=error,ros2_client=warn");
        assert_eq!(
            filter_directives("debug,rustdds=info"),
            "debug,rustdds=info,ros2_client=warn"
        );
        assert_eq!(
            filter_directives("warn, ros2_client[x]=debug ,rustdds=off"),
            "warn, ros2_client[x]=debug ,rustdds=off"
        );
        // a target that only starts with the name is another target
        assert_eq!(
            filter_directives("rustdds_extra=info"),
            "rustdds_extra=info,rustdds=error,ros2_client=warn"
        );
        assert!(env_filter("info").1.is_none());
        assert!(env_filter("info,slipmap=loud").1.is_some());
    }

    #[test]
    fn repeats_are_shown_once_per_window_with_a_count() {
        let t0 = Instant::now();
        let s = Duration::from_secs;
        let mut r = RateLimiter::new(s(10));
        assert_eq!(r.check("a", t0), Verdict::Show { suppressed: 0 });
        // 100 a second for 10 s: all left out
        for k in 1..1000 {
            assert_eq!(
                r.check("a", t0 + Duration::from_millis(10 * k)),
                Verdict::Suppress
            );
        }
        // another message is not affected
        assert_eq!(r.check("b", t0 + s(5)), Verdict::Show { suppressed: 0 });
        // after the window: shown with the count, and a new window starts
        assert_eq!(r.check("a", t0 + s(10)), Verdict::Show { suppressed: 999 });
        assert_eq!(r.check("a", t0 + s(11)), Verdict::Suppress);
        assert_eq!(r.check("a", t0 + s(20)), Verdict::Show { suppressed: 1 });
        assert_eq!(r.check("a", t0 + s(60)), Verdict::Show { suppressed: 0 });
        assert_eq!(r.len(), 2);
    }

    #[test]
    fn the_limiter_memory_is_bounded() {
        let t0 = Instant::now();
        let mut r = RateLimiter::new(Duration::from_secs(10));
        for k in 0..10 * MAX_REMEMBERED {
            assert_eq!(
                r.check(&format!("m{k}"), t0),
                Verdict::Show { suppressed: 0 }
            );
            assert!(r.len() <= MAX_REMEMBERED);
        }
        assert!(!r.is_empty());
    }

    /// A writer into a shared buffer.
    #[derive(Clone, Default)]
    struct Buf(Arc<Mutex<Vec<u8>>>);

    impl std::io::Write for Buf {
        fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
            self.0.lock().unwrap_or_else(|e| e.into_inner()).extend(b);
            Ok(b.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    /// What the shared filter and a rate limiter of `window` print while `f` logs.
    fn capture(window: Duration, f: impl FnOnce()) -> String {
        let buf = Buf::default();
        let out = buf.clone();
        let sub = tracing_subscriber::fmt()
            .with_env_filter(env_filter("info").0)
            .with_writer(move || out.clone())
            .with_ansi(false)
            .event_format(RateLimited::new(Format::default(), window))
            .finish();
        tracing::subscriber::with_default(sub, f);
        let bytes = buf.0.lock().unwrap_or_else(|e| e.into_inner()).clone();
        String::from_utf8(bytes).unwrap_or_default()
    }

    #[test]
    fn the_shared_subscriber_drops_dds_chatter_and_limits_repeats() {
        let text = capture(REPEAT_WINDOW, || {
            for _ in 0..100 {
                tracing::warn!(
                    target: "rustdds::mio_source",
                    "PollEventSender.send: Resource temporarily unavailable"
                );
                tracing::info!(target: "rustdds::rtps", "No locators for RtpsReaderProxy");
                tracing::warn!(target: "slipmap_node::runtime", "camera stopped");
            }
            tracing::error!(target: "rustdds::rtps", "a real DDS error");
            tracing::info!(target: "slipmap_node::runtime", "status");
            tracing::info!(target: "slipmap_node::runtime", "status");
        });
        assert!(!text.contains("PollEventSender"), "{text}");
        assert!(!text.contains("No locators"), "{text}");
        assert_eq!(text.matches("camera stopped").count(), 1, "{text}");
        assert_eq!(text.matches("a real DDS error").count(), 1, "{text}");
        // INFO is never rate-limited
        assert_eq!(text.matches("status").count(), 2, "{text}");
    }

    #[test]
    fn a_warning_shown_after_repeats_says_how_many_were_left_out() {
        let text = capture(Duration::from_millis(50), || {
            for _ in 0..5 {
                tracing::warn!(peer = 3, "stamp in the future");
            }
            tracing::warn!(peer = 4, "stamp in the future");
            std::thread::sleep(Duration::from_millis(80));
            tracing::warn!(peer = 3, "stamp in the future");
        });
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 3, "{text}");
        assert!(lines[0].ends_with("stamp in the future peer=3"), "{text}");
        assert!(lines[1].ends_with("stamp in the future peer=4"), "{text}");
        assert!(
            lines[2]
                .ends_with("stamp in the future peer=3 (and 4 more like it in the last 0.05 s)"),
            "{text}"
        );
    }
}
