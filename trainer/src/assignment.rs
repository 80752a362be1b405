//! Minimum-cost bipartite assignment (the Hungarian matching of the detection set loss).
//!
//! A thin wrapper over `pathfinding`'s Kuhn–Munkres, which wants integer weights, a matrix with
//! no more rows than columns, and finite values (it may loop forever on NaN). Here costs are
//! `f64`, fixed-point scaled to `i64`, clamped, and either side may be the larger.

use pathfinding::kuhn_munkres::kuhn_munkres_min;
use pathfinding::matrix::Matrix;

/// Costs are rounded to multiples of 1/COST_SCALE.
const COST_SCALE: f64 = 1.0e6;
/// |cost| is clamped here (and NaN taken as the clamp), so that sums of up to ~10⁶ rows stay in
/// `i64` after scaling.
const COST_CLAMP: f64 = 1.0e6;

fn scaled(cost: f64) -> i64 {
    let c = if cost.is_nan() {
        COST_CLAMP
    } else {
        cost.clamp(-COST_CLAMP, COST_CLAMP)
    };
    (c * COST_SCALE).round() as i64
}

/// The assignment of `rows` × `cols` `costs` (row-major) that matches min(rows, cols) pairs at
/// the least total cost: `(row, col)` pairs, sorted by row. Each row and each column appears at
/// most once.
pub fn min_cost_assignment(costs: &[f64], rows: usize, cols: usize) -> Vec<(usize, usize)> {
    assert_eq!(costs.len(), rows * cols, "cost matrix is not {rows}×{cols}");
    if rows == 0 || cols == 0 {
        return Vec::new();
    }
    // Kuhn–Munkres assigns every row, so the smaller side goes in the rows.
    let transpose = rows > cols;
    let (r, c) = if transpose { (cols, rows) } else { (rows, cols) };
    let values: Vec<i64> = (0..r * c)
        .map(|i| {
            let (a, b) = (i / c, i % c);
            let at = if transpose { b * cols + a } else { a * cols + b };
            scaled(costs[at])
        })
        .collect();
    // The shape is right by construction, so this cannot fail.
    let Ok(matrix) = Matrix::from_vec(r, c, values) else {
        return Vec::new();
    };
    let (_, assigned) = kuhn_munkres_min(&matrix);
    let mut pairs: Vec<(usize, usize)> = assigned
        .into_iter()
        .enumerate()
        .map(|(a, b)| if transpose { (b, a) } else { (a, b) })
        .collect();
    pairs.sort_unstable();
    pairs
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn total(costs: &[f64], cols: usize, pairs: &[(usize, usize)]) -> f64 {
        pairs.iter().map(|&(r, c)| costs[r * cols + c]).sum()
    }

    /// The least total cost over every injective map of the smaller side into the larger.
    fn brute_force(costs: &[f64], rows: usize, cols: usize) -> f64 {
        fn go(costs: &[f64], rows: usize, cols: usize, row: usize, used: &mut Vec<bool>, transpose: bool) -> f64 {
            let (n, m) = if transpose { (cols, rows) } else { (rows, cols) };
            if row == n {
                return 0.0;
            }
            let mut best = f64::INFINITY;
            for col in 0..m {
                if !used[col] {
                    used[col] = true;
                    let c = if transpose {
                        costs[col * cols + row]
                    } else {
                        costs[row * cols + col]
                    };
                    best = best.min(c + go(costs, rows, cols, row + 1, used, transpose));
                    used[col] = false;
                }
            }
            best
        }
        let transpose = rows > cols;
        let mut used = vec![false; rows.max(cols)];
        go(costs, rows, cols, 0, &mut used, transpose)
    }

    fn is_matching(pairs: &[(usize, usize)], rows: usize, cols: usize) -> bool {
        let mut r: Vec<usize> = pairs.iter().map(|p| p.0).collect();
        let mut c: Vec<usize> = pairs.iter().map(|p| p.1).collect();
        r.sort_unstable();
        c.sort_unstable();
        r.dedup();
        c.dedup();
        pairs.len() == rows.min(cols)
            && r.len() == pairs.len()
            && c.len() == pairs.len()
            && pairs.iter().all(|&(a, b)| a < rows && b < cols)
    }

    #[test]
    fn hand_cases_are_optimal() {
        // The greedy choice (row 0 takes its 1) forces row 1 onto 100: optimal is 2 + 3.
        let costs = [1.0, 2.0, 3.0, 100.0];
        assert_eq!(min_cost_assignment(&costs, 2, 2), vec![(0, 1), (1, 0)]);
        // The identity is best.
        #[rustfmt::skip]
        let costs = [
            0.0, 5.0, 5.0,
            5.0, 0.0, 5.0,
            5.0, 5.0, 0.0,
        ];
        assert_eq!(min_cost_assignment(&costs, 3, 3), vec![(0, 0), (1, 1), (2, 2)]);
        // Wide: two rows pick the cheapest distinct columns of four.
        let costs = [9.0, 1.0, 8.0, 2.0, 9.0, 1.5, 8.0, 9.0];
        assert_eq!(min_cost_assignment(&costs, 2, 4), vec![(0, 3), (1, 1)]);
        // Tall: four rows, two columns; only two rows are matched.
        let costs = [5.0, 5.0, 0.5, 7.0, 6.0, 0.2, 4.0, 4.0];
        assert_eq!(min_cost_assignment(&costs, 4, 2), vec![(1, 0), (2, 1)]);
        // Negative costs (the class term of the set loss is −p).
        let costs = [-0.9, -0.1, -0.8, -0.7];
        assert_eq!(min_cost_assignment(&costs, 2, 2), vec![(0, 0), (1, 1)]);
    }

    #[test]
    fn empty_sides_match_nothing() {
        assert!(min_cost_assignment(&[], 0, 5).is_empty());
        assert!(min_cost_assignment(&[], 3, 0).is_empty());
        assert!(min_cost_assignment(&[], 0, 0).is_empty());
    }

    #[test]
    fn non_finite_costs_do_not_hang() {
        let costs = [f64::NAN, 1.0, f64::INFINITY, 2.0];
        let pairs = min_cost_assignment(&costs, 2, 2);
        assert!(is_matching(&pairs, 2, 2));
        assert_eq!(pairs, vec![(0, 1), (1, 0)]);
    }

    #[test]
    fn matches_brute_force_on_random_matrices() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for case in 0..300 {
            let rows = rng.random_range(1..=6);
            let cols = rng.random_range(1..=6);
            let costs: Vec<f64> = (0..rows * cols).map(|_| rng.random_range(-3.0..10.0)).collect();
            let pairs = min_cost_assignment(&costs, rows, cols);
            assert!(is_matching(&pairs, rows, cols), "case {case}: {pairs:?}");
            let got = total(&costs, cols, &pairs);
            let best = brute_force(&costs, rows, cols);
            assert!(
                (got - best).abs() < 1e-4,
                "case {case} ({rows}×{cols}): {got} vs brute force {best}"
            );
        }
    }
}
