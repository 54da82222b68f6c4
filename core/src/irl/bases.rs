//! The paper's activation functions (54)-(57) on xi = [p~; v~] (ENU, m and m/s).
//! Per axis i the critic uses [p_i^2, v_i^2, p_i v_i] (three of the nine
//! entries of (54)) and the actor uses (55)-(57): [p_i, v_i, p_i^2, p_i v_i, v_i^2].

/// Critic basis (54): [xi1^2..xi6^2, xi1 xi4, xi2 xi5, xi3 xi6].
pub fn phi1(xi: &[f64; 6]) -> [f64; 9] {
    [
        xi[0] * xi[0],
        xi[1] * xi[1],
        xi[2] * xi[2],
        xi[3] * xi[3],
        xi[4] * xi[4],
        xi[5] * xi[5],
        xi[0] * xi[3],
        xi[1] * xi[4],
        xi[2] * xi[5],
    ]
}

/// The part of (54) that belongs to one axis: [p^2, v^2, p v].
#[inline]
pub fn critic_axis(p: f64, v: f64) -> [f64; 3] {
    [p * p, v * v, p * v]
}

/// Actor basis (55)-(57) of one axis: [p, v, p^2, p v, v^2].
#[inline]
pub fn actor_axis(p: f64, v: f64) -> [f64; 5] {
    [p, v, p * p, p * v, v * v]
}

/// phi_2i of (55)-(57) for axis `i` (0 = x, 1 = y, 2 = z).
pub fn phi2(xi: &[f64; 6], i: usize) -> [f64; 5] {
    actor_axis(xi[i], xi[3 + i])
}

/// Indices in the nine-entry critic (54) that belong to axis `i`:
/// (p^2, v^2, p v).
#[inline]
pub fn critic_indices(i: usize) -> [usize; 3] {
    [i, 3 + i, 6 + i]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bases_hand_values() {
        let xi = [1.0, 2.0, 3.0, -4.0, 5.0, -6.0];
        assert_eq!(
            phi1(&xi),
            [1.0, 4.0, 9.0, 16.0, 25.0, 36.0, -4.0, 10.0, -18.0]
        );
        assert_eq!(phi2(&xi, 0), [1.0, -4.0, 1.0, -4.0, 16.0]);
        assert_eq!(phi2(&xi, 1), [2.0, 5.0, 4.0, 10.0, 25.0]);
        assert_eq!(phi2(&xi, 2), [3.0, -6.0, 9.0, -18.0, 36.0]);
        // The per-axis critic picks the matching entries of (54).
        for i in 0..3 {
            let c = critic_axis(xi[i], xi[3 + i]);
            let full = phi1(&xi);
            let idx = critic_indices(i);
            assert_eq!(c, [full[idx[0]], full[idx[1]], full[idx[2]]]);
        }
    }
}
