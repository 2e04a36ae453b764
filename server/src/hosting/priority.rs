//! The scheduling priority of the threads that step sessions: below the HTTP workers', so that a
//! query is answered promptly however many sessions free-run on however few cores.
//!
//! A free-running session's thread is always runnable, and so are the rayon workers that step
//! its brains. With more sessions than cores, the tokio workers that serve HTTP would otherwise
//! wait for a time slice behind every one of them. Raising the nice value of those threads
//! (Linux: per thread) lets the kernel run a woken worker at once; the sessions still share
//! whatever the API leaves, in equal parts, and their results do not depend on when they run.

/// How many nice levels session threads sit below the server unless `swarmstep serve
/// --session-nice` says otherwise ([`Limits::session_nice`](super::Limits::session_nice)).
pub const DEFAULT_SESSION_NICE: i32 = 10;

/// Raise the calling thread's nice value by `by` (at most to 19; 0 leaves it as it is). Off
/// Linux, and where the kernel refuses, the thread keeps its priority (logged at debug level).
pub fn lower_current_thread(by: i32) {
    if by <= 0 {
        return;
    }
    #[cfg(target_os = "linux")]
    {
        let tid = Some(rustix::thread::gettid());
        let set = rustix::process::getpriority_process(tid)
            .and_then(|now| rustix::process::setpriority_process(tid, (now + by).min(19)));
        if let Err(e) = set {
            tracing::debug!("cannot lower the priority of a session thread by {by}: {e}");
        }
    }
}

/// Build rayon's global pool (which steps the brains of every session in parallel) with its
/// threads `by` nice levels lower, as [`lower_current_thread`] does for session threads. Call
/// before anything uses rayon; if the pool exists already it is left as it is (logged).
pub fn lower_rayon_pool(by: i32) {
    if by <= 0 {
        return;
    }
    let built = rayon::ThreadPoolBuilder::new()
        .start_handler(move |_| lower_current_thread(by))
        .build_global();
    if let Err(e) = built {
        tracing::debug!("rayon's pool keeps its priority: {e}");
    }
}
