//! Orthogonal initialisation (gain 1), as `torch.nn.init.orthogonal_` defines it.

use rand::Rng;
use rand_distr::StandardNormal;

/// A `rows × cols` matrix (row-major) with orthonormal rows or columns, whichever are fewer.
///
/// As in PyTorch: draw a Gaussian matrix, QR-decompose the tall orientation, and make the
/// diagonal of R positive. Modified Gram-Schmidt yields that unique Q directly (its R has a
/// positive diagonal by construction); it runs in f64 for accuracy.
pub fn orthogonal(rows: usize, cols: usize, rng: &mut impl Rng) -> Vec<f32> {
    let draw: Vec<f64> = (0..rows * cols)
        .map(|_| rng.sample(StandardNormal))
        .collect();
    // Tall orientation m × n with m ≥ n, column-major columns for Gram-Schmidt.
    let transpose = rows < cols;
    let (m, n) = if transpose {
        (cols, rows)
    } else {
        (rows, cols)
    };
    let at = |i: usize, j: usize| -> f64 {
        // element (i, j) of the tall matrix
        if transpose {
            draw[j * cols + i]
        } else {
            draw[i * cols + j]
        }
    };
    let mut q: Vec<Vec<f64>> = (0..n).map(|j| (0..m).map(|i| at(i, j)).collect()).collect();
    for j in 0..n {
        let (done, rest) = q.split_at_mut(j);
        let qj = &mut rest[0];
        for qk in done.iter() {
            let dot: f64 = qj.iter().zip(qk).map(|(a, b)| a * b).sum();
            qj.iter_mut().zip(qk).for_each(|(a, b)| *a -= dot * b);
        }
        let norm = qj
            .iter()
            .map(|v| v * v)
            .sum::<f64>()
            .sqrt()
            .max(f64::MIN_POSITIVE);
        qj.iter_mut().for_each(|v| *v /= norm);
    }
    let mut out = vec![0f32; rows * cols];
    for r in 0..rows {
        for c in 0..cols {
            // tall (i, j) = q[j][i]; untranspose if needed
            out[r * cols + c] = if transpose { q[r][c] } else { q[c][r] } as f32;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn gram(m: &[f32], rows: usize, cols: usize, by_rows: bool) -> Vec<f64> {
        let k = if by_rows { rows } else { cols };
        let len = if by_rows { cols } else { rows };
        let get = |v: usize, i: usize| {
            if by_rows {
                m[v * cols + i]
            } else {
                m[i * cols + v]
            }
        };
        let mut g = vec![0.0; k * k];
        for a in 0..k {
            for b in 0..k {
                g[a * k + b] = (0..len).map(|i| get(a, i) as f64 * get(b, i) as f64).sum();
            }
        }
        g
    }

    #[test]
    fn rows_or_columns_are_orthonormal() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for (rows, cols) in [(5, 3), (3, 5), (4, 4), (1, 7)] {
            let m = orthogonal(rows, cols, &mut rng);
            let by_rows = rows <= cols;
            let k = rows.min(cols);
            let g = gram(&m, rows, cols, by_rows);
            for a in 0..k {
                for b in 0..k {
                    let want = if a == b { 1.0 } else { 0.0 };
                    assert!(
                        (g[a * k + b] - want).abs() < 1e-5,
                        "{rows}x{cols} gram[{a},{b}]"
                    );
                }
            }
        }
    }
}
