//! Injected estimator faults (a test aid of `hysteron chaos`): an estimator that floods the
//! controller with coefficient versions, and one that publishes coefficients no model may
//! take. No I/O, no allocation after [`EstimatorFault::decode`].
//!
//! The faults come from the estimator process's environment ([`ENV_FAULT`]): the launcher
//! starts its nodes with its own environment, so the suite sets the variable on the
//! `hysteron up` it starts and nothing else (no config key, no launcher code) knows of it.
//! Each fault names a window of sample sequences `[from, to)`, so it starts at a plant time
//! the suite chooses and a restarted estimator instance keeps to the same windows.
//!
//! ```
//! use hysteron_nodes::estimator::fault::{EstimatorFault, FaultWindow};
//! let f = EstimatorFault::decode("flood:2000:3000,bad_coefficients:5000:6000").unwrap();
//! assert_eq!(f.at(2500), Some(FaultWindow::Flood));
//! assert_eq!(f.at(5000), Some(FaultWindow::BadCoefficients));
//! assert_eq!(f.at(3000), None);
//! ```

/// Environment of the estimator process: `kind:from:to[,kind:from:to…]`, kinds `flood` and
/// `bad_coefficients`.
pub const ENV_FAULT: &str = "HYSTERON_ESTIMATOR_FAULT";

/// Updates a flooding estimator publishes per sample on top of its own: four times the
/// controller's pending queue (`pending::PENDING`), below its subscriber buffer (64), so the
/// queue overflows and the drops are the controller's to count.
pub const FLOOD_PER_SAMPLE: usize = 32;

/// A coefficient far beyond any density weight (the configured ones are O(1), the
/// estimator's bounds O(10)).
pub const ABSURD_COEFFICIENT: f64 = 1.0e12;

/// What the estimator does in a window.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FaultWindow {
    /// [`FLOOD_PER_SAMPLE`] extra versions per sample, each with the coefficients in use.
    Flood,
    /// One extra version per sample with invalid coefficients, in turn: a negative one,
    /// NaN, +∞, and every coefficient [`ABSURD_COEFFICIENT`].
    BadCoefficients,
}

/// The windows of one estimator process.
#[derive(Debug, Clone, Default)]
pub struct EstimatorFault {
    windows: Vec<(FaultWindow, u64, u64)>,
}

impl EstimatorFault {
    /// From the environment; `None` without the variable. A value that does not decode is
    /// said on stderr (once, at start-up) and ignored.
    pub fn from_env() -> Option<Self> {
        let v = std::env::var(ENV_FAULT).ok()?;
        let f = EstimatorFault::decode(&v);
        if f.is_none() {
            eprintln!("hysteron node estimator: ignoring {ENV_FAULT}={v:?} (give kind:from:to,…)");
        }
        f
    }

    /// `kind:from:to[,…]`.
    pub fn decode(s: &str) -> Option<Self> {
        let mut windows = Vec::new();
        for w in s.split(',').filter(|w| !w.is_empty()) {
            let mut p = w.split(':');
            let kind = match p.next()? {
                "flood" => FaultWindow::Flood,
                "bad_coefficients" => FaultWindow::BadCoefficients,
                _ => return None,
            };
            let from = p.next()?.parse().ok()?;
            let to = p.next()?.parse().ok()?;
            if p.next().is_some() || to <= from {
                return None;
            }
            windows.push((kind, from, to));
        }
        (!windows.is_empty()).then_some(EstimatorFault { windows })
    }

    /// The inverse of [`Self::decode`].
    pub fn encode(windows: &[(FaultWindow, u64, u64)]) -> String {
        windows
            .iter()
            .map(|(k, a, b)| {
                let k = match k {
                    FaultWindow::Flood => "flood",
                    FaultWindow::BadCoefficients => "bad_coefficients",
                };
                format!("{k}:{a}:{b}")
            })
            .collect::<Vec<_>>()
            .join(",")
    }

    /// The fault at sample `seq`, if any.
    pub fn at(&self, seq: u64) -> Option<FaultWindow> {
        self.windows
            .iter()
            .find(|(_, a, b)| (*a..*b).contains(&seq))
            .map(|(k, _, _)| *k)
    }

    /// Extra updates at sample `seq`.
    pub fn extra_updates(&self, seq: u64) -> usize {
        match self.at(seq) {
            Some(FaultWindow::Flood) => FLOOD_PER_SAMPLE,
            Some(FaultWindow::BadCoefficients) => 1,
            None => 0,
        }
    }

    /// Write the `i`-th bad vector (in turn: negative, NaN, +∞, absurd) over `c`, which holds
    /// the coefficients in use.
    pub fn spoil(i: u64, c: &mut [f64]) {
        match i % 4 {
            0 => {
                if let Some(x) = c.first_mut() {
                    *x = -1.0;
                }
            }
            1 => {
                if let Some(x) = c.last_mut() {
                    *x = f64::NAN;
                }
            }
            2 => {
                if let Some(x) = c.first_mut() {
                    *x = f64::INFINITY;
                }
            }
            _ => c.fill(ABSURD_COEFFICIENT),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn windows_decode_encode_and_refuse_nonsense() {
        let w = [
            (FaultWindow::Flood, 10, 20),
            (FaultWindow::BadCoefficients, 30, 31),
        ];
        let s = EstimatorFault::encode(&w);
        assert_eq!(s, "flood:10:20,bad_coefficients:30:31");
        let f = EstimatorFault::decode(&s).unwrap();
        assert_eq!(f.windows, w);
        assert_eq!(
            (f.extra_updates(9), f.extra_updates(10), f.extra_updates(30)),
            (0, FLOOD_PER_SAMPLE, 1)
        );
        for bad in [
            "",
            "flood:5:5",
            "flood:1",
            "boom:1:2",
            "flood:1:2:3",
            "flood:a:2",
        ] {
            assert!(EstimatorFault::decode(bad).is_none(), "{bad}");
        }
    }

    #[test]
    fn the_bad_vectors_are_each_invalid_in_their_own_way() {
        let mut seen = [false; 4];
        for i in 0..4 {
            let mut c = [0.6, 0.1, 0.3];
            EstimatorFault::spoil(i, &mut c);
            let k = if c.iter().any(|x| x.is_nan()) {
                1
            } else if c.iter().any(|x| x.is_infinite()) {
                2
            } else if c.iter().any(|&x| x < 0.0) {
                0
            } else {
                assert!(c.iter().all(|&x| x == ABSURD_COEFFICIENT));
                3
            };
            assert_eq!(k, i as usize);
            seen[k] = true;
        }
        assert!(seen.iter().all(|&s| s));
    }
}
