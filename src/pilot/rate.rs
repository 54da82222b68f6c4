//! Measured message rates, in the vehicle's clock (so a SITL at 50x real time
//! reports the rate the vehicle thinks it sends).

/// Counts samples stamped in vehicle time over a sliding window.
#[derive(Debug, Clone)]
pub struct RateMeter {
    window_us: u64,
    stamps_us: std::collections::VecDeque<u64>,
}

impl RateMeter {
    /// A meter averaging over `window_s` seconds of vehicle time.
    pub fn new(window_s: f64) -> Self {
        Self {
            window_us: (window_s * 1e6) as u64,
            stamps_us: std::collections::VecDeque::with_capacity(512),
        }
    }

    /// Records one sample stamped `time_us`. A stamp that goes backwards
    /// (vehicle reboot, reset) restarts the window.
    pub fn record(&mut self, time_us: u64) {
        if let Some(&last) = self.stamps_us.back() {
            if time_us < last {
                self.stamps_us.clear();
            }
        }
        self.stamps_us.push_back(time_us);
        while let (Some(&first), Some(&last)) = (self.stamps_us.front(), self.stamps_us.back()) {
            if last - first > self.window_us {
                self.stamps_us.pop_front();
            } else {
                break;
            }
        }
    }

    /// Rate in Hz, or `None` until the window holds a span of at least a
    /// quarter of its length.
    pub fn rate_hz(&self) -> Option<f64> {
        let (first, last) = (*self.stamps_us.front()?, *self.stamps_us.back()?);
        let span = last.saturating_sub(first);
        if span * 4 < self.window_us || self.stamps_us.len() < 3 {
            return None;
        }
        Some((self.stamps_us.len() - 1) as f64 / (span as f64 * 1e-6))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn measures_a_100hz_stream() {
        let mut m = RateMeter::new(1.0);
        assert_eq!(m.rate_hz(), None);
        for i in 0..300u64 {
            m.record(i * 10_000);
        }
        let r = m.rate_hz().unwrap();
        assert!((r - 100.0).abs() < 1e-9, "{r}");
    }

    #[test]
    fn a_30hz_stream_is_not_mistaken_for_100() {
        let mut m = RateMeter::new(1.0);
        for i in 0..100u64 {
            m.record(i * 33_333);
        }
        let r = m.rate_hz().unwrap();
        assert!((r - 30.0).abs() < 0.1, "{r}");
    }

    #[test]
    fn a_clock_reset_restarts_the_window() {
        let mut m = RateMeter::new(1.0);
        for i in 0..100u64 {
            m.record(10_000_000 + i * 10_000);
        }
        m.record(0);
        assert_eq!(m.rate_hz(), None);
    }
}
