//! The Savitzky–Golay filter as `scipy.signal.savgol_filter(..., mode="interp")` computes it,
//! which is what NAVSIM's comfort metrics call: the interior by convolution with least-squares
//! coefficients, the first and last `window / 2` samples by a polynomial fitted to the first and
//! last full window. Even windows are allowed and, as in SciPy, evaluate the interior fit half
//! a sample after the window's middle.

#![allow(clippy::needless_range_loop)] // dense linear algebra reads clearest with indices

/// Solves the small dense system `m · x = b` (Gaussian elimination with partial pivoting).
fn solve(mut m: Vec<Vec<f64>>, mut b: Vec<f64>) -> Vec<f64> {
    let n = b.len();
    for col in 0..n {
        let piv = (col..n)
            .max_by(|&i, &j| m[i][col].abs().total_cmp(&m[j][col].abs()))
            .unwrap_or(col);
        m.swap(col, piv);
        b.swap(col, piv);
        let d = m[col][col];
        if d.abs() < 1e-300 {
            continue;
        }
        for row in (col + 1)..n {
            let f = m[row][col] / d;
            for k in col..n {
                m[row][k] -= f * m[col][k];
            }
            b[row] -= f * b[col];
        }
    }
    let mut x = vec![0.0; n];
    for row in (0..n).rev() {
        let s: f64 = ((row + 1)..n).map(|k| m[row][k] * x[k]).sum();
        x[row] = if m[row][row].abs() < 1e-300 {
            0.0
        } else {
            (b[row] - s) / m[row][row]
        };
    }
    x
}

/// Least-squares polynomial of degree `order` through (t_i, y_i), as coefficients of
/// powers of u = (t − centre) / scale.
fn polyfit(t: &[f64], y: &[f64], order: usize, centre: f64, scale: f64) -> Vec<f64> {
    let k = order + 1;
    let mut ata = vec![vec![0.0; k]; k];
    let mut aty = vec![0.0; k];
    for (&ti, &yi) in t.iter().zip(y) {
        let u = (ti - centre) / scale;
        let mut pow = vec![1.0; k];
        for j in 1..k {
            pow[j] = pow[j - 1] * u;
        }
        for r in 0..k {
            aty[r] += pow[r] * yi;
            for c in 0..k {
                ata[r][c] += pow[r] * pow[c];
            }
        }
    }
    solve(ata, aty)
}

/// The `deriv`-th derivative (in t) of the polynomial of [`polyfit`] at t.
fn polyval_deriv(coeffs: &[f64], t: f64, centre: f64, scale: f64, deriv: usize) -> f64 {
    let u = (t - centre) / scale;
    let mut v = 0.0;
    for (j, &c) in coeffs.iter().enumerate().skip(deriv) {
        let falling: f64 = (0..deriv).map(|q| (j - q) as f64).product();
        v += c * falling * u.powi((j - deriv) as i32);
    }
    v / scale.powi(deriv as i32)
}

fn factorial(n: usize) -> f64 {
    (1..=n).map(|k| k as f64).product()
}

/// `scipy.signal.savgol_filter(y, window, order, deriv, delta, mode="interp")`. Requires
/// `order < window <= y.len()`; otherwise the input is returned unchanged for deriv 0 and zeros
/// for derivatives (callers clamp the window to the length as NAVSIM does).
pub fn savgol_filter(y: &[f64], window: usize, order: usize, deriv: usize, delta: f64) -> Vec<f64> {
    let n = y.len();
    if window == 0 || order >= window || window > n {
        return if deriv == 0 { y.to_vec() } else { vec![0.0; n] };
    }
    let half = window / 2;
    // Sample m of the window sits at offset m − pos from the evaluation point.
    let pos = if window.is_multiple_of(2) {
        half as f64 - 0.5
    } else {
        half as f64
    };
    let offsets: Vec<f64> = (0..window).map(|m| m as f64 - pos).collect();
    // Coefficients: the deriv-th row of the least-squares solution operator, times deriv!/δ^deriv.
    let k = order + 1;
    let mut ata = vec![vec![0.0; k]; k];
    for &o in &offsets {
        for r in 0..k {
            for c in 0..k {
                ata[r][c] += o.powi(r as i32) * o.powi(c as i32);
            }
        }
    }
    let mut e = vec![0.0; k];
    e[deriv.min(order)] = if deriv <= order {
        factorial(deriv) / delta.powi(deriv as i32)
    } else {
        0.0
    };
    let lam = solve(ata, e);
    let weights: Vec<f64> = offsets
        .iter()
        .map(|&o| (0..k).map(|r| lam[r] * o.powi(r as i32)).sum())
        .collect();
    // Window of output i starts at i − (window − 1) / 2 (SciPy's convolve1d centring).
    let start_shift = (window - 1) / 2;
    let mut out = vec![0.0; n];
    for (i, o) in out.iter_mut().enumerate() {
        let mut acc = 0.0;
        for (m, w) in weights.iter().enumerate() {
            let j = i as i64 + m as i64 - start_shift as i64;
            if j >= 0 && (j as usize) < n {
                acc += w * y[j as usize];
            }
        }
        *o = acc;
    }
    // Edges: a polynomial through the first / last full window.
    let t: Vec<f64> = (0..window).map(|m| m as f64).collect();
    let centre = (window - 1) as f64 / 2.0;
    let scale = centre.max(1.0);
    for (w0, range) in [(0usize, 0..half), (n - window, (n - half)..n)] {
        let c = polyfit(&t, &y[w0..w0 + window], order, centre, scale);
        for i in range {
            out[i] = polyval_deriv(&c, (i - w0) as f64, centre, scale, deriv) / delta.powi(deriv as i32);
        }
    }
    out
}

/// NumPy's `round(v, 8)`, as NAVSIM rounds its comfort signals.
pub fn round8(v: f64) -> f64 {
    (v * 1e8).round_ties_even() / 1e8
}

#[cfg(test)]
mod tests {
    use super::*;

    const X: [f64; 12] = [0.0, 1.0, 4.0, 2.0, -1.0, 3.0, 5.0, 8.0, 7.0, 6.0, 2.0, 0.5];

    fn close(a: &[f64], b: &[f64]) {
        for (i, (x, y)) in a.iter().zip(b).enumerate() {
            assert!(
                (x - y).abs() < 1e-9 * (1.0 + y.abs()),
                "index {i}: {x} vs scipy {y}\n{a:?}"
            );
        }
    }

    // Reference values from scipy 1.17 savgol_filter(X, w, p, deriv=d, delta=0.1).
    #[test]
    fn matches_scipy() {
        close(
            &savgol_filter(&X, 8, 2, 0, 0.1),
            &[
                1.333333333333333,
                0.8809523809523816,
                0.8571428571428584,
                1.2619047619047636,
                2.4687499999999982,
                3.6874999999999973,
                5.937499999999997,
                7.140624999999997,
                7.026785714285708,
                5.848214285714279,
                3.4017857142857078,
                -0.3125000000000058,
            ],
        );
        close(
            &savgol_filter(&X, 5, 2, 1, 0.1),
            &[
                36.14285714285717,
                17.57142857142858,
                -0.9999999999999893,
                -0.9999999999999957,
                2.999999999999998,
                18.000000000000007,
                21.00000000000002,
                8.000000000000023,
                -7.9999999999999805,
                -19.999999999999993,
                -25.71428571428574,
                -31.428571428571463,
            ],
        );
        close(
            &savgol_filter(&X, 5, 3, 2, 0.1),
            &[
                114.28571428571455,
                -35.71428571428578,
                -185.71428571428584,
                14.28571428571425,
                214.28571428571425,
                142.85714285714275,
                -128.5714285714288,
                -142.85714285714312,
                -200.0000000000003,
                -57.142857142857395,
                67.85714285714238,
                192.85714285714155,
            ],
        );
        close(
            &savgol_filter(&X, 12, 2, 1, 0.1),
            &[
                17.26648351648351,
                14.651598401598397,
                12.036713286713283,
                9.421828171828167,
                6.806943056943053,
                4.1920579420579385,
                1.5771728271728236,
                -1.0377122877122913,
                -3.652597402597406,
                -6.267482517482521,
                -8.882367632367636,
                -11.49725274725275,
            ],
        );
        close(
            &savgol_filter(&X, 7, 2, 0, 0.1),
            &[
                0.9761904761904775,
                0.9999999999999997,
                1.2142857142857129,
                1.6190476190476206,
                1.5238095238095257,
                2.5238095238095264,
                4.9047619047619095,
                7.285714285714292,
                7.000000000000006,
                5.821428571428573,
                3.3928571428571423,
                -0.2857142857142927,
            ],
        );
    }
}
