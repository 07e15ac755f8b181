//! Packing a controller's state into a flat `[f64]` and back.

use crate::{ControllerKind, StateError};

/// Sequential writer; writes what fits.
pub(crate) struct Writer<'a> {
    out: &'a mut [f64],
    pos: usize,
}

impl<'a> Writer<'a> {
    pub fn new(out: &'a mut [f64], kind: ControllerKind) -> Self {
        let mut w = Writer { out, pos: 0 };
        w.put(kind.state_tag());
        w
    }
    pub fn put(&mut self, v: f64) {
        if let Some(slot) = self.out.get_mut(self.pos) {
            *slot = v;
        }
        self.pos += 1;
    }
    pub fn put_all(&mut self, v: &[f64]) {
        for x in v {
            self.put(*x);
        }
    }
    /// The next `n` slots (for a nested exporter), clipped to what is left.
    pub fn slots(&mut self, n: usize) -> &mut [f64] {
        let start = self.pos.min(self.out.len());
        let end = (self.pos + n).min(self.out.len());
        self.pos += n;
        &mut self.out[start..end]
    }
}

/// Sequential reader over a state already checked by [`check`].
pub(crate) struct Reader<'a> {
    src: &'a [f64],
    pos: usize,
}

impl<'a> Reader<'a> {
    pub fn new(src: &'a [f64]) -> Self {
        Reader { src, pos: 1 }
    }
    pub fn get(&mut self) -> f64 {
        let v = self.src[self.pos];
        self.pos += 1;
        v
    }
    pub fn take(&mut self, n: usize) -> &'a [f64] {
        let s = &self.src[self.pos..self.pos + n];
        self.pos += n;
        s
    }
}

/// Length, kind tag and finiteness.
pub(crate) fn check(
    state: &[f64],
    kind: ControllerKind,
    expected: usize,
) -> Result<(), StateError> {
    if state.len() != expected {
        return Err(StateError::Length {
            kind,
            expected,
            got: state.len(),
        });
    }
    if state[0] != kind.state_tag() {
        return Err(StateError::Kind {
            kind,
            got: state[0],
        });
    }
    if let Some((index, value)) = state.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(StateError::NonFinite {
            index,
            value: *value,
        });
    }
    Ok(())
}
