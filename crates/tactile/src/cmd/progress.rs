//! Progress on stderr for long work: a line that rewrites itself on a terminal, and a line
//! every few seconds otherwise (logs, CI).

use std::io::{IsTerminal, Write};
use std::sync::Mutex;
use std::time::{Duration, Instant};

pub struct Progress {
    what: String,
    unit: String,
    started: Instant,
    last: Mutex<Option<Instant>>,
    tty: bool,
}

impl Progress {
    pub fn new(what: &str, unit: &str) -> Progress {
        Progress {
            what: what.to_string(),
            unit: unit.to_string(),
            started: Instant::now(),
            last: Mutex::new(None),
            tty: std::io::stderr().is_terminal(),
        }
    }

    /// Reports `done` of `total`; prints at most every 0.2 s (terminal) or 5 s (otherwise),
    /// and always the last one.
    pub fn update(&self, done: usize, total: usize) {
        self.update_with(done, total, "");
    }

    /// As [`Progress::update`], with `detail` after the count (e.g. messages written).
    pub fn update_with(&self, done: usize, total: usize, detail: &str) {
        let every = if self.tty {
            Duration::from_millis(200)
        } else {
            Duration::from_secs(5)
        };
        let now = Instant::now();
        let Ok(mut last) = self.last.lock() else {
            return;
        };
        if done < total && last.is_some_and(|l| now - l < every) {
            return;
        }
        *last = Some(now);
        let secs = self.started.elapsed().as_secs_f64();
        let eta = if done > 0 && done < total {
            format!(
                ", about {:.0} s left",
                secs / done as f64 * (total - done) as f64
            )
        } else {
            String::new()
        };
        let line = format!(
            "{}: {done}/{total} {} ({:.0}%){detail} in {secs:.1} s{eta}",
            self.what,
            self.unit,
            100.0 * done as f64 / total.max(1) as f64
        );
        let mut err = std::io::stderr().lock();
        if self.tty {
            let _ = write!(err, "\r\x1b[2K{line}");
            if done >= total {
                let _ = writeln!(err);
            }
        } else {
            let _ = writeln!(err, "{line}");
        }
    }

    pub fn elapsed_s(&self) -> f64 {
        self.started.elapsed().as_secs_f64()
    }
}
