//! The raw data of a learning flight: one sample per state update. Keeping
//! raw samples (not pre-integrated rows) lets the regression (36)-(37) be
//! rebuilt for every policy iteration j from the same data.

use serde::{Deserialize, Serialize};

/// One state update.
///
/// The applied virtual control is piecewise continuous: a new command takes
/// effect at the sample, so both one-sided values are stored. `u_left_n` is
/// the control just before this sample (the previous command, with the
/// attitude measured now); `u_right_n` the control just after it (the new
/// command). A step k -> k+1 is integrated with Simpson's rule: its ends use
/// `u_right_n` of k and `u_left_n` of k+1, its midpoint comes from cubic
/// Hermite interpolation with the stored derivatives (`du_*`, and v~' = u/m
/// for the error state).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Sample {
    /// Time, s (vehicle time since the controller started).
    pub t_s: f64,
    /// Error state xi = [p~; v~], ENU, m and m/s.
    pub xi: [f64; 6],
    /// Applied virtual control just before the sample, ENU, N.
    pub u_left_n: [f64; 3],
    /// Applied virtual control just after the sample, ENU, N.
    pub u_right_n: [f64; 3],
    /// Time derivative of the applied control just before the sample
    /// (thrust axis turning at the measured body rate), ENU, N/s.
    pub du_left_nps: [f64; 3],
    /// Time derivative of the applied control just after the sample, N/s.
    pub du_right_nps: [f64; 3],
    /// Mass estimate at the sample, kg (v~' = u / m for the midpoint of a step).
    pub mass_kg: f64,
    /// False when this sample does not continue the previous one (a gap:
    /// landed, dropped states, a phase change). Integration never spans it.
    pub contiguous: bool,
}

/// Samples of the current learning episode, bounded by `capacity`.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct SampleBuffer {
    samples: Vec<Sample>,
    capacity: usize,
    span_s: f64,
}

impl SampleBuffer {
    /// A buffer holding at most `capacity` samples.
    pub fn new(capacity: usize) -> Self {
        Self {
            samples: Vec::with_capacity(capacity),
            capacity,
            span_s: 0.0,
        }
    }

    /// Append a sample; returns false (and drops it) when full.
    pub fn push(&mut self, s: Sample) -> bool {
        if self.samples.len() >= self.capacity {
            return false;
        }
        if s.contiguous {
            if let Some(last) = self.samples.last() {
                self.span_s += (s.t_s - last.t_s).max(0.0);
            }
        }
        self.samples.push(s);
        true
    }

    /// Keep only the samples of the last `window_s` seconds (a rolling
    /// window for monitoring); the oldest kept sample starts a new segment.
    pub fn keep_last_s(&mut self, window_s: f64) {
        let Some(last) = self.samples.last() else {
            return;
        };
        let t_end = last.t_s;
        let first = self.samples.partition_point(|s| t_end - s.t_s > window_s);
        if first == 0 {
            return;
        }
        self.samples.drain(..first);
        self.samples[0].contiguous = false;
        self.span_s = self
            .samples
            .windows(2)
            .filter(|w| w[1].contiguous)
            .map(|w| (w[1].t_s - w[0].t_s).max(0.0))
            .sum();
    }

    /// Drop all samples (a new learning episode).
    pub fn clear(&mut self) {
        self.samples.clear();
        self.span_s = 0.0;
    }

    /// The samples, in time order.
    pub fn samples(&self) -> &[Sample] {
        &self.samples
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.samples.len()
    }

    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// Seconds of contiguous data (sum of the integrable steps).
    pub fn span_s(&self) -> f64 {
        self.span_s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s(t: f64, contiguous: bool) -> Sample {
        Sample {
            t_s: t,
            xi: [0.0; 6],
            u_left_n: [0.0; 3],
            u_right_n: [0.0; 3],
            du_left_nps: [0.0; 3],
            du_right_nps: [0.0; 3],
            mass_kg: 1.0,
            contiguous,
        }
    }

    #[test]
    fn span_counts_only_contiguous_steps_and_capacity_holds() {
        let mut b = SampleBuffer::new(4);
        assert!(b.push(s(0.0, false)));
        assert!(b.push(s(0.02, true)));
        assert!(b.push(s(5.0, false)));
        assert!(b.push(s(5.02, true)));
        assert!(!b.push(s(5.04, true)));
        assert!((b.span_s() - 0.04).abs() < 1e-12);
        b.clear();
        assert!(b.is_empty() && b.span_s() == 0.0);
    }

    #[test]
    fn rolling_window_keeps_the_last_seconds() {
        let mut b = SampleBuffer::new(1000);
        for k in 0..500 {
            b.push(s(k as f64 * 0.02, k > 0));
        }
        b.keep_last_s(2.0);
        assert_eq!(b.len(), 101);
        assert!(!b.samples()[0].contiguous);
        assert!((b.span_s() - 2.0).abs() < 1e-9, "{}", b.span_s());
    }
}
