//! The reference (figure-8) tracking error per supervisor phase, from the
//! logged states: how well the behaviour policy, the switch and the
//! learned policy each followed the reference (paper observation 6: the
//! figure-8 alone barely separates them; the numbers say by how much).

use crate::record::FlightRecord;
use crate::supervisor::Phase;

/// The tracking error over one phase.
#[derive(Debug, Clone, PartialEq)]
pub struct PhaseError {
    /// The phase.
    pub phase: Phase,
    /// Logged states in it (with a reference).
    pub samples: usize,
    /// First and last state's time, s since boot.
    pub span_s: (f64, f64),
    /// RMS of the 3-D distance to the reference, m.
    pub rms_m: f64,
    /// Largest 3-D distance to the reference, m.
    pub max_m: f64,
}

/// Per phase, in the order the flight first entered it: RMS and maximum of
/// |position - reference| over the logged states that carry a reference
/// (equal weight per state: they are logged at `records.log_rate_hz`).
pub fn tracking_by_phase(recs: &[FlightRecord]) -> Vec<PhaseError> {
    let mut out: Vec<(PhaseError, f64)> = Vec::new();
    for r in recs {
        let FlightRecord::State {
            t_s,
            pos_ned_m,
            ref_ned_m: Some(rf),
            phase,
            ..
        } = r
        else {
            continue;
        };
        let e2: f64 = (0..3).map(|i| (pos_ned_m[i] - rf[i]).powi(2)).sum();
        if !e2.is_finite() {
            continue;
        }
        let i = match out.iter().position(|(p, _)| p.phase == *phase) {
            Some(i) => i,
            None => {
                out.push((
                    PhaseError {
                        phase: *phase,
                        samples: 0,
                        span_s: (*t_s, *t_s),
                        rms_m: 0.0,
                        max_m: 0.0,
                    },
                    0.0,
                ));
                out.len() - 1
            }
        };
        let (p, sum) = &mut out[i];
        p.samples += 1;
        p.span_s.1 = *t_s;
        p.max_m = p.max_m.max(e2.sqrt());
        *sum += e2;
    }
    out.into_iter()
        .map(|(mut p, sum)| {
            p.rms_m = (sum / p.samples as f64).sqrt();
            p
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(t_s: f64, err: f64, phase: Phase) -> FlightRecord {
        FlightRecord::State {
            t_s,
            pos_ned_m: [err, 0.0, 0.0],
            vel_ned_mps: [0.0; 3],
            ref_ned_m: Some([0.0; 3]),
            thrust_norm: 0.5,
            phase,
        }
    }

    #[test]
    fn rms_and_max_per_phase_in_order() {
        let recs = [
            state(1.0, 3.0, Phase::Learning),
            state(2.0, 4.0, Phase::Learning),
            state(3.0, 1.0, Phase::Learned),
        ];
        let p = tracking_by_phase(&recs);
        assert_eq!(p.len(), 2);
        assert_eq!(p[0].phase, Phase::Learning);
        assert!((p[0].rms_m - 12.5f64.sqrt()).abs() < 1e-12);
        assert_eq!(
            (p[0].max_m, p[0].samples, p[0].span_s),
            (4.0, 2, (1.0, 2.0))
        );
        assert_eq!(p[1].rms_m, 1.0);
    }
}
