//! Real-time scheduling of the inference thread (`inference_priority`).
//!
//! On a machine whose cores are shared (the replay, the DDS threads, a build), the normal
//! scheduler can hold the inference thread off for tens of milliseconds, long enough for the
//! frame queue to fill and drop frames. Under `SCHED_FIFO` the thread runs as soon as a frame
//! is waiting; it sleeps on the queue otherwise, so it takes no more CPU than before. The
//! kernel's real-time throttling (`sched_rt_runtime_us`, by default 95 % of each second)
//! still bounds it.

/// Highest `SCHED_FIFO` priority Linux has.
pub const MAX_PRIORITY: u8 = 99;

/// How the inference thread is scheduled, for `/diagnostics` and the log.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Scheduling {
    /// The normal scheduler, as asked (`inference_priority = 0`).
    Normal,
    /// `SCHED_FIFO` at this priority.
    Fifo(u8),
    /// `SCHED_FIFO` was asked for and refused: the thread runs on the normal scheduler.
    Refused { priority: u8, reason: String },
}

impl std::fmt::Display for Scheduling {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Scheduling::Normal => f.write_str("normal"),
            Scheduling::Fifo(p) => write!(f, "SCHED_FIFO {p}"),
            Scheduling::Refused { priority, reason } => {
                write!(f, "normal (SCHED_FIFO {priority} refused: {reason})")
            }
        }
    }
}

/// Puts the calling thread under `SCHED_FIFO` at `priority` (1 ..= [`MAX_PRIORITY`]); 0
/// leaves it alone. Never fails: a refusal is returned as [`Scheduling::Refused`].
pub fn set_current_thread(priority: u8) -> Scheduling {
    if priority == 0 {
        return Scheduling::Normal;
    }
    if priority > MAX_PRIORITY {
        return Scheduling::Refused {
            priority,
            reason: format!("priorities go from 1 to {MAX_PRIORITY}"),
        };
    }
    match fifo(priority) {
        Ok(()) => Scheduling::Fifo(priority),
        Err(e) => Scheduling::Refused {
            priority,
            reason: match e.kind() {
                std::io::ErrorKind::PermissionDenied => {
                    format!("{e}; it needs CAP_SYS_NICE or an rtprio limit (ulimit -r)")
                }
                _ => e.to_string(),
            },
        },
    }
}

#[cfg(target_os = "linux")]
fn fifo(priority: u8) -> std::io::Result<()> {
    let param = libc::sched_param {
        sched_priority: i32::from(priority),
    };
    // SAFETY: pid 0 is the calling thread; `param` is a valid sched_param for the call.
    let r = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
    if r == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

#[cfg(not(target_os = "linux"))]
fn fifo(_priority: u8) -> std::io::Result<()> {
    Err(std::io::Error::new(
        std::io::ErrorKind::Unsupported,
        "SCHED_FIFO is set only on Linux",
    ))
}

/// The calling thread's scheduling policy (`libc::SCHED_*`), for tests.
#[cfg(target_os = "linux")]
pub fn current_policy() -> i32 {
    // SAFETY: pid 0 is the calling thread.
    unsafe { libc::sched_getscheduler(0) }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// In a thread of its own (the policy sticks to the thread): either the kernel grants
    /// `SCHED_FIFO` and the thread has it, or it refuses for lack of privilege and the thread
    /// keeps the normal policy; 0 and out-of-range priorities change nothing.
    #[cfg(target_os = "linux")]
    #[test]
    fn fifo_is_set_on_the_calling_thread_or_refused_with_the_reason() {
        std::thread::spawn(|| {
            assert_eq!(set_current_thread(0), Scheduling::Normal);
            assert_eq!(current_policy(), libc::SCHED_OTHER);
            assert!(matches!(
                set_current_thread(100),
                Scheduling::Refused { priority: 100, .. }
            ));
            assert_eq!(current_policy(), libc::SCHED_OTHER);
            match set_current_thread(5) {
                Scheduling::Fifo(5) => assert_eq!(current_policy(), libc::SCHED_FIFO),
                Scheduling::Refused { reason, .. } => {
                    assert!(reason.contains("CAP_SYS_NICE"), "{reason}");
                    assert_eq!(current_policy(), libc::SCHED_OTHER);
                }
                other => panic!("{other:?}"),
            }
        })
        .join()
        .expect("thread");
        // The spawning thread is untouched.
        assert_eq!(current_policy(), libc::SCHED_OTHER);
    }

    #[test]
    fn scheduling_reads_as_one_line() {
        assert_eq!(Scheduling::Fifo(10).to_string(), "SCHED_FIFO 10");
        assert_eq!(
            Scheduling::Refused {
                priority: 10,
                reason: "Operation not permitted".into()
            }
            .to_string(),
            "normal (SCHED_FIFO 10 refused: Operation not permitted)"
        );
    }
}
