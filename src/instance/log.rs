//! Logging: the categories the importer switched on, and the sink the FMI
//! adapter provides (the importer's callback, behind its own types).

use super::Status;
use crate::variables::LOG_CATEGORIES;

/// Where messages go: the adapter's call of the importer's logger.
pub type Sink = Box<dyn Fn(Status, &str, &str)>;

pub struct Log {
    sink: Option<Sink>,
    /// Bit i: log category LOG_CATEGORIES[i] is on.
    categories: u32,
}

fn category_bit(name: &str) -> Option<u32> {
    LOG_CATEGORIES
        .iter()
        .position(|c| *c == name)
        .map(|i| 1 << i)
}

/// A time for an event message: nine decimals where they read well, else
/// the shortest exact form (a start time of 1e300 is not 310 characters).
pub fn time(t: f64) -> String {
    if t.abs() < 1e9 {
        format!("{t:.9}")
    } else {
        format!("{t:?}")
    }
}

/// The category a status is reported under.
pub fn status_category(status: Status) -> &'static str {
    match status {
        Status::Warning => "logStatusWarning",
        Status::Discard => "logStatusDiscard",
        Status::Error | Status::Fatal => "logStatusError",
        Status::Ok => "logEvents",
    }
}

impl Log {
    pub fn new(sink: Option<Sink>, logging_on: bool) -> Self {
        Log {
            sink,
            categories: if logging_on { u32::MAX } else { 0 },
        }
    }

    fn on(&self, category: &str) -> bool {
        category_bit(category).is_some_and(|b| self.categories & b != 0)
    }

    /// Warnings, discards and errors are always reported (they explain a
    /// status); debug messages only for the categories switched on.
    pub fn log(&self, status: Status, category: &str, message: &str) {
        if status == Status::Ok && !self.on(category) {
            return;
        }
        if let Some(sink) = &self.sink {
            sink(status, category, message);
        }
    }

    /// Reports `message` under the status's category; returns the status.
    pub fn fail(&self, status: Status, message: &str) -> Status {
        self.log(status, status_category(status), message);
        status
    }

    pub fn events_enabled(&self) -> bool {
        self.on("logEvents")
    }

    /// fmi2SetDebugLogging: no categories means all of them, and so does
    /// "logAll": it stands for the others' bits rather than gating them, so
    /// that one category switched off after all were switched on stays off.
    pub fn set_debug_logging(&mut self, on: bool, categories: &[String]) -> Result<(), String> {
        if categories.is_empty() {
            self.categories = if on { u32::MAX } else { 0 };
            return Ok(());
        }
        let mut mask = 0;
        for c in categories {
            mask |= category_bit(c).ok_or_else(|| {
                format!(
                    "unknown log category \"{c}\"; known: {}",
                    LOG_CATEGORIES.join(", ")
                )
            })?;
        }
        if category_bit("logAll").is_some_and(|b| mask & b != 0) {
            mask = u32::MAX;
        }
        if on {
            self.categories |= mask;
        } else {
            self.categories &= !mask;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(c: &[&str]) -> Vec<String> {
        c.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn a_category_switched_off_after_all_were_switched_on_stays_off() {
        // On at instantiation, by "logAll", or by no categories: switching
        // one off silences it and no other.
        let starts: [&dyn Fn(&mut Log); 3] = [
            &|l| *l = Log::new(None, true),
            &|l| l.set_debug_logging(true, &names(&["logAll"])).unwrap(),
            &|l| l.set_debug_logging(true, &[]).unwrap(),
        ];
        for start in starts {
            let mut log = Log::new(None, false);
            start(&mut log);
            assert!(log.events_enabled());
            log.set_debug_logging(false, &names(&["logEvents"]))
                .unwrap();
            assert!(!log.events_enabled());
            assert!(log.on("logStatusWarning"));
            log.set_debug_logging(false, &names(&["logAll"])).unwrap();
            assert!(!log.on("logStatusWarning"));
            log.set_debug_logging(true, &names(&["logEvents"])).unwrap();
            assert!(log.events_enabled() && !log.on("logStatusWarning"));
        }
    }

    #[test]
    fn an_unknown_category_is_refused_and_changes_nothing() {
        let mut log = Log::new(None, false);
        log.set_debug_logging(true, &names(&["logEvents"])).unwrap();
        assert!(log
            .set_debug_logging(false, &names(&["logEvents", "nonsense"]))
            .is_err());
        assert!(log.events_enabled());
    }
}
