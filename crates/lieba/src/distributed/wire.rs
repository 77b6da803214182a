//! What goes between the driver and the shards: requests and replies are
//! flat arrays of f64 (indices and counts are exact in f64 below 2⁵³), so
//! that the transport (Ray, through the Python package) moves plain bytes.

use crate::error::{Error, Result};

/// The requests a shard answers; the first number of a request.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum Op {
    /// Counts, cameras, the cameras and camera pairs the shard's points see.
    Info = 1,
    /// Normalise with the driver's gauge inputs and build the blocks.
    Prepare = 2,
    Evaluate = 3,
    Eliminate = 4,
    /// The matrix-free product Σ Wᵀ E⁻¹ W v.
    Product = 5,
    BackSubstitute = 6,
    Candidate = 7,
    AccelerationRhs = 8,
    AccelerationBackSubstitute = 9,
    KeepAcceleration = 10,
    Accept = 11,
    NonFinite = 12,
    /// Move the points back to the caller's frame (the end of a solve).
    Restore = 13,
    /// The current cameras and points (normalised), for a restart.
    State = 14,
    SetState = 15,
}

impl Op {
    pub const ALL: [Op; 15] = [
        Op::Info,
        Op::Prepare,
        Op::Evaluate,
        Op::Eliminate,
        Op::Product,
        Op::BackSubstitute,
        Op::Candidate,
        Op::AccelerationRhs,
        Op::AccelerationBackSubstitute,
        Op::KeepAcceleration,
        Op::Accept,
        Op::NonFinite,
        Op::Restore,
        Op::State,
        Op::SetState,
    ];

    pub fn from_code(code: f64) -> Option<Op> {
        Op::ALL.into_iter().find(|&op| op as u8 as f64 == code)
    }

    /// Whether the request changes the shard's state (a restarted shard
    /// replays these; the others are queries).
    pub fn changes_state(self) -> bool {
        !matches!(self, Op::Info | Op::NonFinite | Op::State)
    }
}

/// Reply status: the first number of every reply.
pub(crate) const OK: f64 = 0.0;
pub(crate) const BEHIND: f64 = 1.0;
pub(crate) const INDEFINITE: f64 = 2.0;
pub(crate) const UNDERDETERMINED: f64 = 3.0;
/// An error given as its message (UTF-8 bytes, one per number).
pub(crate) const MESSAGE: f64 = 9.0;

/// Reads a reply or request front to back, failing (not panicking) when it
/// is shorter than its header says.
pub(crate) struct Cursor<'a> {
    v: &'a [f64],
    at: usize,
    what: &'static str,
}

impl<'a> Cursor<'a> {
    pub fn new(v: &'a [f64], what: &'static str) -> Self {
        Cursor { v, at: 0, what }
    }

    pub fn take(&mut self, n: usize) -> Result<&'a [f64]> {
        if self.v.len() - self.at < n {
            return Err(Error::Distributed(format!(
                "a {} of {} numbers is shorter than its content ({} more wanted)",
                self.what,
                self.v.len(),
                n - (self.v.len() - self.at)
            )));
        }
        let s = &self.v[self.at..self.at + n];
        self.at += n;
        Ok(s)
    }

    pub fn one(&mut self) -> Result<f64> {
        Ok(self.take(1)?[0])
    }

    /// A count or index: a non-negative integer below 2⁵³.
    pub fn index(&mut self) -> Result<usize> {
        let v = self.one()?;
        if !(v >= 0.0 && v < 9.007_199_254_740_992e15 && v.fract() == 0.0) {
            return Err(Error::Distributed(format!(
                "a {} holds {v} where a count or index belongs",
                self.what
            )));
        }
        Ok(v as usize)
    }

    pub fn rest(&mut self) -> &'a [f64] {
        let s = &self.v[self.at..];
        self.at = self.v.len();
        s
    }
}

/// An error as a reply: its message, one byte per number.
pub(crate) fn message_reply(e: &Error) -> Vec<f64> {
    let text = e.to_string();
    let mut out = Vec::with_capacity(text.len() + 1);
    out.push(MESSAGE);
    out.extend(text.bytes().map(f64::from));
    out
}

/// The error a reply of status `MESSAGE` carries.
pub(crate) fn message_of(v: &[f64]) -> String {
    let bytes: Vec<u8> = v.iter().map(|&b| b as u8).collect();
    String::from_utf8_lossy(&bytes).into_owned()
}
