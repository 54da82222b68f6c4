//! irl-range: the one way the core, the SITL and the daemon check a
//! configured number. A [`Range`] says which finite values are allowed;
//! [`Range::check`] refuses anything else with the key path and a message
//! that says the range and the unit, so every refused value in every config
//! file and scenario reads the same. A leaf crate (no other dependency of
//! the project's), so the SITL can use it without importing the daemon's
//! code and the daemon without importing the SITL's.

use std::fmt;

/// A value refused: where (the dotted key path) and why.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("invalid value at `{key}`: {reason}")]
pub struct RangeError {
    /// Dotted key path, e.g. `controller.cost.kappa_n`.
    pub key: String,
    /// Why it was refused, e.g. `must be a finite number in (0, 50] N, got -1`.
    pub reason: String,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Bound {
    Open,
    Inclusive(f64),
    Exclusive(f64),
}

/// The finite numbers between two bounds, each inclusive, exclusive or
/// absent. Built from a lower bound, then narrowed:
/// `Range::positive().at_most(50.0)` is (0, 50].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Range {
    lo: Bound,
    hi: Bound,
}

impl Range {
    /// Any finite number.
    pub const fn finite() -> Self {
        Self {
            lo: Bound::Open,
            hi: Bound::Open,
        }
    }

    /// (0, inf).
    pub const fn positive() -> Self {
        Self::above(0.0)
    }

    /// [0, inf).
    pub const fn non_negative() -> Self {
        Self::at_least(0.0)
    }

    /// [lo, inf).
    pub const fn at_least(lo: f64) -> Self {
        Self {
            lo: Bound::Inclusive(lo),
            hi: Bound::Open,
        }
    }

    /// (lo, inf).
    pub const fn above(lo: f64) -> Self {
        Self {
            lo: Bound::Exclusive(lo),
            hi: Bound::Open,
        }
    }

    /// [lo, hi].
    pub const fn closed(lo: f64, hi: f64) -> Self {
        Self::at_least(lo).at_most(hi)
    }

    /// [-max, max].
    pub const fn abs_at_most(max: f64) -> Self {
        Self::closed(-max, max)
    }

    /// The same lower bound, at most `hi`.
    pub const fn at_most(self, hi: f64) -> Self {
        Self {
            lo: self.lo,
            hi: Bound::Inclusive(hi),
        }
    }

    /// The same lower bound, below `hi`.
    pub const fn below(self, hi: f64) -> Self {
        Self {
            lo: self.lo,
            hi: Bound::Exclusive(hi),
        }
    }

    /// `x` is finite and within the bounds.
    pub fn contains(&self, x: f64) -> bool {
        let lo = match self.lo {
            Bound::Open => true,
            Bound::Inclusive(l) => x >= l,
            Bound::Exclusive(l) => x > l,
        };
        let hi = match self.hi {
            Bound::Open => true,
            Bound::Inclusive(h) => x <= h,
            Bound::Exclusive(h) => x < h,
        };
        x.is_finite() && lo && hi
    }

    /// `Ok` when `x` is in the range, else the key and why (`unit` for the
    /// message, may be empty).
    pub fn check(&self, key: &str, x: f64, unit: &str) -> Result<(), RangeError> {
        if self.contains(x) {
            Ok(())
        } else {
            let range = self.to_string();
            let mut reason = String::from("must be a finite number");
            if !range.is_empty() {
                reason.push(' ');
                reason.push_str(&range);
                if !unit.is_empty() {
                    reason.push(' ');
                    reason.push_str(unit);
                }
            }
            Err(RangeError {
                key: key.to_string(),
                reason: format!("{reason}, got {}", num(x)),
            })
        }
    }
}

/// A count in [min, max] (`Ok`), else the key and why.
pub fn check_count(key: &str, n: usize, min: usize, max: usize) -> Result<(), RangeError> {
    if (min..=max).contains(&n) {
        Ok(())
    } else {
        Err(RangeError {
            key: key.to_string(),
            reason: format!("must be in [{min}, {max}], got {n}"),
        })
    }
}

/// A number as a human reads it: `1e308`, not 309 digits.
pub fn num(x: f64) -> String {
    if x.is_finite() && x != 0.0 && !(1e-4..1e9).contains(&x.abs()) {
        format!("{x:e}")
    } else {
        format!("{x}")
    }
}

impl fmt::Display for Range {
    /// `> 0`, `>= 0`, `in (0, 50]`, `<= 3`, or nothing for any finite number.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match (self.lo, self.hi) {
            (Bound::Open, Bound::Open) => Ok(()),
            (Bound::Inclusive(l), Bound::Open) => write!(f, ">= {}", num(l)),
            (Bound::Exclusive(l), Bound::Open) => write!(f, "> {}", num(l)),
            (Bound::Open, Bound::Inclusive(h)) => write!(f, "<= {}", num(h)),
            (Bound::Open, Bound::Exclusive(h)) => write!(f, "< {}", num(h)),
            (lo, hi) => {
                let (lb, l) = match lo {
                    Bound::Inclusive(l) => ('[', l),
                    Bound::Exclusive(l) => ('(', l),
                    Bound::Open => unreachable!(),
                };
                let (hb, h) = match hi {
                    Bound::Inclusive(h) => (']', h),
                    Bound::Exclusive(h) => (')', h),
                    Bound::Open => unreachable!(),
                };
                write!(f, "in {lb}{}, {}{hb}", num(l), num(h))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bounds_are_inclusive_or_exclusive_as_built() {
        let r = Range::positive().at_most(50.0);
        assert!(!r.contains(0.0) && r.contains(1e-9) && r.contains(50.0) && !r.contains(50.1));
        let r = Range::at_least(0.0).below(1.0);
        assert!(r.contains(0.0) && r.contains(0.999) && !r.contains(1.0) && !r.contains(-1e-12));
        let r = Range::abs_at_most(2.0);
        assert!(r.contains(-2.0) && r.contains(2.0) && !r.contains(-2.01));
        for r in [Range::finite(), Range::positive(), Range::closed(-1.0, 1.0)] {
            assert!(!r.contains(f64::NAN) && !r.contains(f64::INFINITY));
        }
        assert!(!Range::finite().contains(f64::NEG_INFINITY) && Range::finite().contains(-1e300));
    }

    #[test]
    fn a_refusal_names_the_key_the_range_the_unit_and_the_value() {
        let e = Range::positive()
            .at_most(50.0)
            .check("controller.cost.kappa_n", -1.0, "N")
            .unwrap_err();
        assert_eq!(e.key, "controller.cost.kappa_n");
        assert_eq!(e.reason, "must be a finite number in (0, 50] N, got -1");
        let e = Range::at_least(0.0).check("a.b", f64::NAN, "").unwrap_err();
        assert_eq!(e.reason, "must be a finite number >= 0, got NaN");
        let e = Range::finite().check("x", f64::INFINITY, "m").unwrap_err();
        assert_eq!(e.reason, "must be a finite number, got inf");
        assert_eq!(
            Range::positive()
                .check("k", 1e308 * 10.0, "")
                .unwrap_err()
                .reason,
            "must be a finite number > 0, got inf"
        );
        assert_eq!(
            check_count("n", 0, 1, 50).unwrap_err().reason,
            "must be in [1, 50], got 0"
        );
    }
}
