//! The limits of one server, each declared once: its value, its `swarmstep serve` flag and that
//! flag's help are the field's attribute and doc comment here (clap), `Limits::default()` is
//! what the flags give when none is passed, and `GET /v1/server` shows [`Limits::view`].

use std::time::Duration;
use swarmstep_proto::api::LimitsView;

/// Limits of one server, each with a clear error when reached.
#[derive(Debug, Clone, clap::Args)]
pub struct Limits {
    /// Most sessions hosted at once.
    #[arg(long, default_value_t = 64)]
    pub max_sessions: usize,
    /// Most robots in one session.
    #[arg(long, default_value_t = 4096)]
    pub max_robots: usize,
    /// Most neurons in one robot's brain (it grows with the number of colours).
    #[arg(long = "max-neurons", default_value_t = 4096)]
    pub max_neurons_per_brain: usize,
    /// Most remote brains across every session at once (robots whose config says `"remote"`).
    #[arg(long, default_value_t = 256)]
    pub max_remote_brains: usize,
    /// Most live streams open at once on one session.
    #[arg(long, default_value_t = 64)]
    pub max_subscribers: usize,
    /// Most ticks one step request may ask for (longer runs use `run`).
    #[arg(long, default_value_t = 100_000)]
    pub max_step_ticks: u64,
    /// Largest request body, in bytes.
    #[arg(long, default_value_t = 1 << 20)]
    pub max_body_bytes: usize,
    /// How long a request waits for a session's thread to answer between two ticks before it
    /// gives up with 503 (a tick normally takes milliseconds). Not a flag.
    #[arg(skip = Duration::from_secs(10))]
    pub reply_timeout: Duration,
    /// Nice levels (Linux) the threads that step sessions sit below the server, 0 to 19: above 0
    /// the HTTP API answers first when sessions keep every core busy (other busy processes on
    /// the machine then come first too); 0 leaves them at the server's priority. Results never
    /// depend on it.
    #[arg(long, default_value_t = super::priority::DEFAULT_SESSION_NICE,
          value_parser = clap::value_parser!(i32).range(0..=19))]
    pub session_nice: i32,
    /// Values each recorded series of a session keeps at most (biases per reward, reaches,
    /// cycle lengths, pose points): past it the series are decimated and the poses keep the
    /// first half and the latest, so a session left running for days stays within bounded
    /// memory (docs/API.md, Limits).
    #[arg(long, default_value_t = crate::session::DEFAULT_HISTORY_LIMIT,
          value_parser = at_least_16)]
    pub history_limit: usize,
    /// Milliseconds a client may take to send a request's line and headers (also how long an
    /// idle keep-alive connection stays open) before the server drops the connection.
    #[arg(long = "header-timeout-ms", value_name = "MS", default_value = "30000", value_parser = millis)]
    pub header_timeout: Duration,
    /// Milliseconds a request body may pause before the server answers 408 and drops the
    /// connection.
    #[arg(long = "body-timeout-ms", value_name = "MS", default_value = "30000", value_parser = millis)]
    pub body_timeout: Duration,
}

impl Default for Limits {
    /// What `swarmstep serve` runs with when no limit flag is given.
    fn default() -> Self {
        #[derive(clap::Parser)]
        struct Flags {
            #[command(flatten)]
            limits: Limits,
        }
        <Flags as clap::Parser>::parse_from(["swarmstep"]).limits
    }
}

impl Limits {
    /// The limits a client may run into, as `GET /v1/server` shows them.
    pub fn view(&self) -> LimitsView {
        LimitsView {
            max_sessions: self.max_sessions,
            max_robots: self.max_robots,
            max_neurons_per_brain: self.max_neurons_per_brain,
            max_remote_brains: self.max_remote_brains,
            max_subscribers: self.max_subscribers,
            max_step_ticks: self.max_step_ticks,
            max_body_bytes: self.max_body_bytes,
        }
    }
}

/// A positive number of milliseconds.
fn millis(text: &str) -> Result<Duration, String> {
    match text.parse::<u64>() {
        Ok(0) => Err("must be at least 1".into()),
        Ok(ms) => Ok(Duration::from_millis(ms)),
        Err(e) => Err(format!("{e}")),
    }
}

fn at_least_16(text: &str) -> Result<usize, String> {
    match text.parse::<usize>() {
        Ok(n) if n >= 16 => Ok(n),
        Ok(n) => Err(format!(
            "{n} is not in 16.. (a series needs room to decimate)"
        )),
        Err(e) => Err(format!("{e}")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Flags {
        #[command(flatten)]
        limits: Limits,
    }

    #[test]
    fn the_defaults_are_the_flags_with_none_given() {
        let l = Limits::default();
        assert_eq!(l.max_sessions, 64);
        assert_eq!(l.max_body_bytes, 1 << 20);
        assert_eq!(l.header_timeout, Duration::from_secs(30));
        assert_eq!(l.reply_timeout, Duration::from_secs(10));
        assert_eq!(l.history_limit, crate::session::DEFAULT_HISTORY_LIMIT);
        assert_eq!(l.view().max_step_ticks, 100_000);
    }

    #[test]
    fn flags_set_limits_and_refuse_what_is_out_of_range() {
        let f = Flags::try_parse_from([
            "swarmstep",
            "--max-neurons",
            "12",
            "--header-timeout-ms",
            "250",
            "--history-limit",
            "16",
        ])
        .expect("parses");
        assert_eq!(f.limits.max_neurons_per_brain, 12);
        assert_eq!(f.limits.header_timeout, Duration::from_millis(250));
        assert_eq!(f.limits.history_limit, 16);
        for bad in [
            ["--history-limit", "15"],
            ["--header-timeout-ms", "0"],
            ["--session-nice", "20"],
        ] {
            let e = Flags::try_parse_from(["swarmstep", bad[0], bad[1]])
                .err()
                .unwrap_or_else(|| panic!("{bad:?} is refused"));
            assert!(e.to_string().contains(bad[0]), "{bad:?}: {e}");
        }
    }
}
