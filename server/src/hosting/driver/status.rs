//! A session's status as the API reports it, derived from the job in hand, the state at rest and
//! the remote brains; mirrored into [`Shared`] after every tick.

use super::{Driver, Job, Rest};
use crate::hosting::{SessionInfo, Status, Until};

impl Driver {
    pub(super) fn status(&self) -> Status {
        if self.replaying.is_some() {
            return Status::Paused;
        }
        if self.waiting().is_some() {
            return Status::WaitingForBrains;
        }
        match (&self.job, &self.rest) {
            (Some(_), _) => Status::Running,
            (None, Rest::Paused(_)) => Status::Paused,
            (None, Rest::Finished(..)) => Status::Finished,
            (None, Rest::Failed(_)) => Status::Failed,
        }
    }

    pub(super) fn reason(&self) -> String {
        if let Some(progress) = &self.replaying {
            return progress.clone();
        }
        if let Some(why) = self.waiting() {
            return why;
        }
        match (&self.job, &self.rest) {
            (Some(Job::Step { target, start, .. }), _) => {
                format!("stepping {} ticks, to tick {target}", target - start)
            }
            (
                Some(Job::Run {
                    until,
                    max_ticks: Some(m),
                    ..
                }),
                _,
            ) => format!("running until {until} or tick {m}"),
            (
                Some(Job::Run {
                    until,
                    max_ticks: None,
                    ..
                }),
                _,
            ) => format!("running until {until}"),
            (None, Rest::Paused(why) | Rest::Finished(_, why) | Rest::Failed(why)) => why.clone(),
        }
    }

    pub(super) fn info(&self) -> SessionInfo {
        let mut info = self.shared.info();
        self.fill(&mut info);
        info
    }

    pub(super) fn fill(&self, info: &mut SessionInfo) {
        info.status = self.status();
        info.reason = self.reason();
        info.tick = self.exp.tick();
        info.seed = self.exp.seed();
        info.rewards = self.exp.rewards();
        info.signals = self.exp.signals().len();
        if let Some(host) = &self.remote {
            host.set_tick(self.exp.tick());
            host.fill(info);
        }
        info.division_of_labour = self.exp.division_of_labour();
        (info.until, info.max_ticks) = match &self.job {
            Some(Job::Step { target, .. }) => (Some(Until::Ticks(*target)), None),
            Some(Job::Run {
                until, max_ticks, ..
            }) => (Some(*until), *max_ticks),
            None => (None, None),
        };
        info.pace = match &self.job {
            Some(Job::Run { pacer: Some(p), .. }) => Some(p.factor()),
            _ => None,
        };
        info.stopped_by = match &self.rest {
            _ if self.replaying.is_some() => None,
            Rest::Finished(by, _) if self.job.is_none() => Some(*by),
            _ => None,
        };
        info.error = match &self.rest {
            _ if self.replaying.is_some() => None,
            Rest::Failed(why) if self.job.is_none() => Some(why.clone()),
            _ => None,
        };
        info.not_durable = self.not_durable();
    }

    /// Bring the registry's mirror up to date (after every tick: cheap, a few fields).
    pub(super) fn mirror(&self) {
        let mut info = self.shared.info.lock().unwrap_or_else(|e| e.into_inner());
        self.fill(&mut info);
    }
}

pub(super) fn status_word(s: Status) -> &'static str {
    match s {
        Status::Paused => "paused",
        Status::Running => "running",
        Status::Finished => "finished",
        Status::Failed => "failed",
        Status::WaitingForBrains => "waiting for brains",
    }
}
