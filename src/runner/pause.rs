//! A test hook that meets a run at a known moment without racing it:
//! with `BACKLASH_TEST_PAUSE=POINT:GATE` in its environment, a run that
//! reaches POINT creates the file `GATE.reached` and waits there, writing
//! nothing, while the file GATE exists (and forever if GATE was never made,
//! for a test that kills it there). The points, in a run's order:
//! `started` (the folder locked and its record of parts written),
//! `part-N` (N chunks written by this process), `tables` (every chunk
//! written, the tables not yet finished) and `cases` (`cases.parquet`
//! renamed into place, the rest to come). Unset, a run reads the
//! variable once.

use std::path::PathBuf;
use std::time::Duration;

/// The environment variable of the hook.
pub const VAR: &str = "BACKLASH_TEST_PAUSE";

#[derive(Debug, Clone)]
pub struct Pause {
    point: String,
    gate: PathBuf,
}

impl Pause {
    /// The hook of this process, if its variable is set as `POINT:GATE`.
    pub fn from_env() -> Option<Pause> {
        let v = std::env::var(VAR).ok()?;
        let (point, gate) = v.split_once(':')?;
        Some(Pause { point: point.to_string(), gate: PathBuf::from(gate) })
    }

    /// Stops here if `point` is the hook's.
    pub fn at(this: &Option<Pause>, point: &str) {
        let Some(p) = this else { return };
        if p.point != point {
            return;
        }
        let mut reached = p.gate.clone().into_os_string();
        reached.push(".reached");
        let _ = std::fs::write(&reached, point);
        let forever = !p.gate.exists();
        while forever || p.gate.exists() {
            std::thread::sleep(Duration::from_millis(2));
        }
    }
}
