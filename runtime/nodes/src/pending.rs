//! Estimator updates a controller has received but not applied yet: each names the sample
//! boundary it takes effect at (`effective_seq`), so both controllers of a live swap apply
//! the same coefficients at the same boundary, and a same-kind handover can reproduce the
//! running controller bit for bit.
//!
//! Two things make that hold even when the candidate starts slowly or late:
//! - A full queue first applies the updates that are already due (what the sample's apply
//!   pass would do a moment later), so a backlog drained at once — a candidate's first
//!   samples after `mlockall` hold tens of them — keeps the newest updates, which are the ones
//!   still to come into effect, instead of dropping them.
//! - The running controller hands its queue over with its state ([`PendingUpdates::write_to`]),
//!   and the candidate merges it into its own ([`PendingUpdates::seed_from`], deduplicated by
//!   version and estimator instance), so an update the candidate never received (published
//!   before it subscribed, beyond the service's history of one) still takes effect in both.
//!
//! Every update carries the whole coefficient vector, so applying the due ones in version order
//! ends where applying only the newest would. Nothing here allocates.
//!
//! ```
//! use hysteron_nodes::pending::PendingUpdates;
//! use hysteron_base::samples::ParameterUpdate;
//! let mut q = PendingUpdates::new();
//! let mut p = ParameterUpdate::new();
//! (p.version, p.effective_seq, p.len, p.flags) = (1, 5, 1, 0);
//! p.coefficients[0] = 0.5;
//! let (mut version, mut applied) = (0u64, f64::NAN);
//! q.receive(&p, 3, &mut version, &mut |c: &[f64]| { applied = c[0]; true });
//! q.apply_due(4, &mut version, &mut |c: &[f64]| { applied = c[0]; true });
//! assert!(applied.is_nan() && version == 0);
//! q.apply_due(5, &mut version, &mut |c: &[f64]| { applied = c[0]; true });
//! assert_eq!((applied, version), (0.5, 1));
//! ```

use hysteron_base::samples::{parameter_flags, ParameterUpdate, MAX_COEFFICIENTS};

/// Updates kept for a future `effective_seq`.
pub const PENDING: usize = 8;
/// Values one update takes in a handover: version, effective_seq, source_seq, estimator
/// instance, len, then `len` coefficients.
pub const RECORD_HEADER: usize = 5;
/// Most values a handed-over queue takes.
pub const MAX_HANDOVER_VALUES: usize = PENDING * (RECORD_HEADER + MAX_COEFFICIENTS);

/// The queue, in version order.
pub struct PendingUpdates {
    q: [ParameterUpdate; PENDING],
    n: usize,
    /// Updates applied.
    pub applied: u64,
    /// Updates the law rejected (wrong length, invalid values).
    pub rejected: u64,
    /// Updates dropped because the queue was full of updates not due yet.
    pub dropped: u64,
}

impl Default for PendingUpdates {
    fn default() -> Self {
        Self::new()
    }
}

/// Integers travel as f64 in the handover (exact below 2^53).
fn int(x: f64) -> Option<u64> {
    (x.is_finite() && x >= 0.0 && x.fract() == 0.0 && x <= 9.007_199_254_740_992e15)
        .then_some(x as u64)
}

impl PendingUpdates {
    /// Empty.
    pub fn new() -> Self {
        PendingUpdates {
            q: [ParameterUpdate::new(); PENDING],
            n: 0,
            applied: 0,
            rejected: 0,
            dropped: 0,
        }
    }

    /// Updates queued.
    pub fn len(&self) -> usize {
        self.n
    }

    /// True when nothing is queued.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// The queued updates, in version order.
    pub fn updates(&self) -> &[ParameterUpdate] {
        &self.q[..self.n]
    }

    fn contains(&self, p: &ParameterUpdate) -> bool {
        self.updates()
            .iter()
            .any(|q| q.version == p.version && q.estimator_instance == p.estimator_instance)
    }

    /// Insert in version order (after equal versions: an estimator restarted in between).
    fn insert(&mut self, p: &ParameterUpdate) {
        let at = self.updates().partition_point(|q| q.version <= p.version);
        self.q.copy_within(at..self.n, at + 1);
        self.q[at] = *p;
        self.n += 1;
    }

    /// Queue `p`, received while handling sample `seq` with `version` in use (it follows when
    /// due updates are applied to make room). Acknowledgements (`ACK_ONLY`: lockstep pacing,
    /// the realtime heartbeat) carry no coefficients and are left out, as are stale and
    /// already queued updates; a new version whose coefficients are malformed (none, too
    /// many, not finite, a foreign layout) is left out and counted as rejected. A full queue
    /// first applies what is due at `seq` (see [`Self::apply_due`]); full of updates not due
    /// yet, `p` is dropped and counted.
    pub fn receive(
        &mut self,
        p: &ParameterUpdate,
        seq: u64,
        version: &mut u64,
        apply: &mut dyn FnMut(&[f64]) -> bool,
    ) {
        if p.flags & parameter_flags::ACK_ONLY != 0 || p.version <= *version || self.contains(p) {
            return;
        }
        if p.len == 0 || p.coefficients().is_none() {
            self.rejected += 1;
            return;
        }
        if self.n == PENDING {
            self.apply_due(seq, version, apply);
            if p.version <= *version {
                return;
            }
        }
        if self.n == PENDING {
            self.dropped += 1;
            return;
        }
        self.insert(p);
    }

    /// Apply, in order, the updates due at the boundary of sample `seq`; `version` is the
    /// version in use and follows. Versions at or below it (they came with an imported state)
    /// are dropped unapplied.
    pub fn apply_due(
        &mut self,
        seq: u64,
        version: &mut u64,
        apply: &mut dyn FnMut(&[f64]) -> bool,
    ) {
        let mut i = 0;
        while i < self.n {
            let p = self.q[i];
            if p.effective_seq <= seq || p.version <= *version {
                if let Some(c) = p.coefficients().filter(|_| p.version > *version) {
                    if apply(c) {
                        *version = p.version;
                        self.applied += 1;
                    } else {
                        self.rejected += 1;
                    }
                }
                self.q.copy_within(i + 1..self.n, i);
                self.n -= 1;
            } else {
                i += 1;
            }
        }
    }

    /// Write the queue for a handover; returns the values written, at most
    /// [`MAX_HANDOVER_VALUES`] (`out` must have room for that many).
    pub fn write_to(&self, out: &mut [f64]) -> usize {
        let mut at = 0;
        for p in self.updates() {
            let n = p.len as usize;
            out[at] = p.version as f64;
            out[at + 1] = p.effective_seq as f64;
            out[at + 2] = p.source_seq as f64;
            out[at + 3] = p.estimator_instance as f64;
            out[at + 4] = n as f64;
            out[at + RECORD_HEADER..at + RECORD_HEADER + n].copy_from_slice(&p.coefficients[..n]);
            at += RECORD_HEADER + n;
        }
        at
    }

    /// Merge a queue written by [`Self::write_to`] (the running controller's, at the sample
    /// whose state was imported) with `version` in use: updates at or below it, and those
    /// already queued, are left out. False when the values are malformed (then nothing is
    /// merged).
    pub fn seed_from(&mut self, vals: &[f64], version: u64) -> bool {
        // Validate the whole record list first: a half-merged queue would be worse than none.
        let mut at = 0;
        let mut records = 0;
        while at < vals.len() {
            let Some(n) = vals.get(at + 4).and_then(|&x| int(x)) else {
                return false;
            };
            let n = n as usize;
            let ok = n > 0
                && n <= MAX_COEFFICIENTS
                && at + RECORD_HEADER + n <= vals.len()
                && vals[at..at + 4].iter().all(|&x| int(x).is_some())
                && vals[at + RECORD_HEADER..at + RECORD_HEADER + n]
                    .iter()
                    .all(|x| x.is_finite());
            if !ok {
                return false;
            }
            at += RECORD_HEADER + n;
            records += 1;
        }
        if records > PENDING {
            return false;
        }
        // Stale entries of this queue would be dropped at the next boundary anyway.
        let mut i = 0;
        while i < self.n {
            if self.q[i].version <= version {
                self.q.copy_within(i + 1..self.n, i);
                self.n -= 1;
            } else {
                i += 1;
            }
        }
        let mut at = 0;
        while at < vals.len() {
            let n = vals[at + 4] as usize;
            let mut p = ParameterUpdate::new();
            p.flags = 0;
            p.version = vals[at] as u64;
            p.effective_seq = vals[at + 1] as u64;
            p.source_seq = vals[at + 2] as u64;
            p.estimator_instance = vals[at + 3] as u32;
            p.len = n as u32;
            p.coefficients[..n].copy_from_slice(&vals[at + RECORD_HEADER..at + RECORD_HEADER + n]);
            at += RECORD_HEADER + n;
            if p.version <= version || self.contains(&p) {
                continue;
            }
            if self.n == PENDING {
                self.dropped += 1;
                continue;
            }
            self.insert(&p);
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The update the estimator publishes after sample `source` (version `source`, the
    /// default apply delay of 2), with a coefficient that names it.
    fn update(source: u64) -> ParameterUpdate {
        let mut p = ParameterUpdate::new();
        p.flags = 0;
        p.version = source;
        p.source_seq = source;
        p.effective_seq = source + 2;
        p.estimator_instance = 1;
        p.len = 3;
        p.coefficients[..3].copy_from_slice(&[source as f64, 0.5, 1.0 / (1 + source) as f64]);
        p
    }

    /// A controller: its queue, the version and the coefficients in effect.
    struct Side {
        q: PendingUpdates,
        version: u64,
        coefficients: [f64; 3],
    }

    impl Side {
        fn new() -> Self {
            Side {
                q: PendingUpdates::new(),
                version: 0,
                coefficients: [f64::NAN; 3],
            }
        }

        /// Handle sample `seq`, having received the updates of `sources` since the last one.
        fn sample(&mut self, seq: u64, sources: impl IntoIterator<Item = u64>) -> [f64; 3] {
            let coefficients = &mut self.coefficients;
            let mut apply = |c: &[f64]| {
                coefficients.copy_from_slice(c);
                true
            };
            for k in sources {
                self.q
                    .receive(&update(k), seq, &mut self.version, &mut apply);
            }
            self.q.apply_due(seq, &mut self.version, &mut apply);
            self.coefficients
        }
    }

    #[test]
    fn a_backlog_drained_at_once_keeps_the_updates_still_to_come() {
        // A candidate's first drain, after a slow start, holds 30 updates (far more than the
        // queue): it must end with the coefficients of a controller that got them one by one.
        // Dropping the newest of the backlog (the queue's old rule) loses the two not due yet,
        // and the candidate runs the coefficients of version 8 from sample 31 on.
        let (mut timely, mut late) = (Side::new(), Side::new());
        for seq in 1..31 {
            timely.sample(seq, [seq - 1].into_iter().filter(|&k| k > 0));
        }
        late.version = 0;
        let first = late.sample(30, 1..30);
        assert_eq!(
            first, timely.coefficients,
            "the backlog applied what was due"
        );
        assert_eq!(late.version, timely.version);
        for seq in 31..40 {
            let a = timely.sample(seq, [seq - 1]);
            let b = late.sample(seq, [seq - 1]);
            assert_eq!(a, b, "sample {seq}");
            assert_eq!(a[0], (seq - 2) as f64, "version seq − 2 in effect at {seq}");
        }
        assert_eq!(late.q.dropped, 0);
    }

    #[test]
    fn a_handed_over_queue_gives_the_candidate_the_updates_it_never_received() {
        // The running controller exports after sample 20: versions 19 and 20 (effective at 21
        // and 22) are queued. The candidate got 20 but not 19 (say it came before its
        // subscription beyond the service's history), and still holds a stale 17.
        let mut running = Side::new();
        for seq in 1..21 {
            running.sample(seq, [seq - 1].into_iter().filter(|&k| k > 0));
        }
        running
            .q
            .receive(&update(20), 20, &mut running.version, &mut |_| true);
        assert_eq!(running.version, 18);
        assert_eq!(running.q.len(), 2);
        let mut handover = [0.0; MAX_HANDOVER_VALUES];
        let m = running.q.write_to(&mut handover);
        assert_eq!(m, 2 * (RECORD_HEADER + 3));

        let mut candidate = Side::new();
        candidate.q.insert(&update(17));
        candidate.q.insert(&update(20));
        // the import: coefficients and version of the running controller, then its queue
        candidate.coefficients = running.coefficients;
        candidate.version = running.version;
        assert!(candidate.q.seed_from(&handover[..m], candidate.version));
        let versions: Vec<u64> = candidate.q.updates().iter().map(|p| p.version).collect();
        assert_eq!(
            versions,
            [19, 20],
            "stale dropped, missing merged, duplicate once"
        );
        for seq in 21..30 {
            // both get what the estimator publishes from now on (20 again: the candidate's
            // copy of it is the same update and is queued once)
            let sources = [seq - 1, 20];
            let a = running.sample(seq, sources);
            let b = candidate.sample(seq, sources);
            assert_eq!(a, b, "sample {seq}");
        }
        assert_eq!(candidate.version, running.version);
    }

    #[test]
    fn a_malformed_handover_merges_nothing() {
        let mut q = PendingUpdates::new();
        let mut vals = [0.0; 2 * (RECORD_HEADER + 3)];
        let mut src = PendingUpdates::new();
        src.insert(&update(5));
        src.insert(&update(6));
        let m = src.write_to(&mut vals);
        assert_eq!(m, vals.len());
        assert!(q.seed_from(&vals, 0) && q.len() == 2);
        for (at, bad) in [
            (RECORD_HEADER + 3 + 4, 0.0),  // second record: no coefficients
            (4, 1e9),                      // length beyond the values
            (0, 1.5),                      // a version that is not an integer
            (RECORD_HEADER + 1, f64::NAN), // a coefficient that is not finite
        ] {
            let mut v = vals;
            v[at] = bad;
            let mut q = PendingUpdates::new();
            assert!(!q.seed_from(&v, 0), "value {bad} at {at}");
            assert!(q.is_empty());
        }
        assert!(!q.seed_from(&vals[..m - 1], 0), "cut short");
    }

    #[test]
    fn acknowledgements_stale_and_repeated_updates_are_not_queued() {
        let mut q = PendingUpdates::new();
        let mut version = 4;
        let mut never = |_: &[f64]| -> bool { panic!("nothing is due") };
        q.receive(&ParameterUpdate::new(), 1, &mut version, &mut never);
        q.receive(&update(4), 1, &mut version, &mut never);
        q.receive(&update(5), 1, &mut version, &mut never);
        q.receive(&update(5), 1, &mut version, &mut never);
        let mut restarted = update(5);
        restarted.estimator_instance = 2;
        q.receive(&restarted, 1, &mut version, &mut never);
        assert_eq!(q.len(), 2, "5 once per estimator instance");
        // full of updates not due yet: the newest is dropped and counted
        for k in 6..20 {
            q.receive(&update(k), 1, &mut version, &mut never);
        }
        assert_eq!((q.len(), q.dropped), (PENDING, 8));
        assert_eq!(q.rejected, 0);
    }

    #[test]
    fn a_heartbeat_is_ignored_and_malformed_coefficients_are_counted_as_rejected() {
        let mut q = PendingUpdates::new();
        let mut version = 4;
        let mut never = |_: &[f64]| -> bool { panic!("nothing is due") };
        // an acknowledgement with a version and coefficients still carries none to apply
        let mut ack = update(9);
        ack.flags = parameter_flags::ACK_ONLY;
        q.receive(&ack, 1, &mut version, &mut never);
        assert!(q.is_empty());
        for k in 5..9 {
            let mut p = update(k);
            match k {
                5 => p.coefficients[1] = f64::NAN,
                6 => p.coefficients[0] = f64::INFINITY,
                7 => p.len = 0,
                _ => p.len = MAX_COEFFICIENTS as u32 + 1,
            }
            q.receive(&p, 1, &mut version, &mut never);
        }
        assert_eq!((q.len(), q.rejected, q.dropped, version), (0, 4, 0, 4));
        let mut stale = update(3);
        stale.coefficients[0] = f64::NAN;
        q.receive(&stale, 1, &mut version, &mut never);
        assert_eq!(q.rejected, 4, "a stale version is not judged");
    }
}
