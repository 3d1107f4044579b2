//! Rotation conversions for the action layout: unit quaternions (x, y, z, w) and the 6-D rotation of the
//! policy's actions, which keeps the first two ROWS of R flattened row-major (pytorch3d's convention, as the
//! reference code uses; `docs/spec/policy.md` section 8).

/// Row-major 3x3 rotation matrix acting on column vectors.
pub type Matrix3 = [[f64; 3]; 3];

/// R from a quaternion (x, y, z, w); normalised first, so any non-zero quaternion works.
pub fn quaternion_to_matrix(q: [f64; 4]) -> Matrix3 {
    let n = (q.iter().map(|v| v * v).sum::<f64>()).sqrt();
    let [x, y, z, w] = q.map(|v| v / n);
    [
        [
            1.0 - 2.0 * (y * y + z * z),
            2.0 * (x * y - z * w),
            2.0 * (x * z + y * w),
        ],
        [
            2.0 * (x * y + z * w),
            1.0 - 2.0 * (x * x + z * z),
            2.0 * (y * z - x * w),
        ],
        [
            2.0 * (x * z - y * w),
            2.0 * (y * z + x * w),
            1.0 - 2.0 * (x * x + y * y),
        ],
    ]
}

/// The quaternion (x, y, z, w), w >= 0, of a rotation matrix (Shepperd's method: the largest diagonal term
/// picks the branch, so it stays accurate near 180 degrees).
pub fn matrix_to_quaternion(r: &Matrix3) -> [f64; 4] {
    let trace = r[0][0] + r[1][1] + r[2][2];
    let q = if trace > 0.0 {
        let s = (trace + 1.0).sqrt() * 2.0;
        [
            (r[2][1] - r[1][2]) / s,
            (r[0][2] - r[2][0]) / s,
            (r[1][0] - r[0][1]) / s,
            0.25 * s,
        ]
    } else if r[0][0] > r[1][1] && r[0][0] > r[2][2] {
        let s = (1.0 + r[0][0] - r[1][1] - r[2][2]).sqrt() * 2.0;
        [
            0.25 * s,
            (r[0][1] + r[1][0]) / s,
            (r[0][2] + r[2][0]) / s,
            (r[2][1] - r[1][2]) / s,
        ]
    } else if r[1][1] > r[2][2] {
        let s = (1.0 + r[1][1] - r[0][0] - r[2][2]).sqrt() * 2.0;
        [
            (r[0][1] + r[1][0]) / s,
            0.25 * s,
            (r[1][2] + r[2][1]) / s,
            (r[0][2] - r[2][0]) / s,
        ]
    } else {
        let s = (1.0 + r[2][2] - r[0][0] - r[1][1]).sqrt() * 2.0;
        [
            (r[0][2] + r[2][0]) / s,
            (r[1][2] + r[2][1]) / s,
            0.25 * s,
            (r[1][0] - r[0][1]) / s,
        ]
    };
    canonical_quaternion(q)
}

/// q normalised with w >= 0 (q and -q are the same rotation).
pub fn canonical_quaternion(q: [f64; 4]) -> [f64; 4] {
    let n = (q.iter().map(|v| v * v).sum::<f64>()).sqrt();
    let sign = if q[3] < 0.0 { -1.0 } else { 1.0 };
    q.map(|v| sign * v / n)
}

/// The first two rows of R, row-major: [R00, R01, R02, R10, R11, R12].
pub fn matrix_to_rotation_6d(r: &Matrix3) -> [f64; 6] {
    [r[0][0], r[0][1], r[0][2], r[1][0], r[1][1], r[1][2]]
}

fn normalize(v: [f64; 3]) -> [f64; 3] {
    // F.normalize's eps: a zero vector stays zero instead of becoming NaN.
    let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt().max(1e-12);
    v.map(|x| x / n)
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// Gram-Schmidt on the two rows, third row their cross product: any 6 numbers (not both rows parallel) give
/// a proper rotation, which is what makes the 6-D form a good regression target.
pub fn rotation_6d_to_matrix(r6: &[f64; 6]) -> Matrix3 {
    let a1 = [r6[0], r6[1], r6[2]];
    let a2 = [r6[3], r6[4], r6[5]];
    let b1 = normalize(a1);
    let d = dot(b1, a2);
    let b2 = normalize([a2[0] - d * b1[0], a2[1] - d * b1[1], a2[2] - d * b1[2]]);
    let b3 = cross(b1, b2);
    [b1, b2, b3]
}

pub fn quaternion_to_rotation_6d(q: [f64; 4]) -> [f64; 6] {
    matrix_to_rotation_6d(&quaternion_to_matrix(q))
}

pub fn rotation_6d_to_quaternion(r6: &[f64; 6]) -> [f64; 4] {
    matrix_to_quaternion(&rotation_6d_to_matrix(r6))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: &[f64], b: &[f64], tol: f64) -> bool {
        a.iter().zip(b).all(|(x, y)| (x - y).abs() < tol)
    }

    fn test_quaternions() -> Vec<[f64; 4]> {
        let mut qs = vec![
            [0.0, 0.0, 0.0, 1.0],
            [1.0, 0.0, 0.0, 0.0], // 180 deg about x
            [0.0, 1.0, 0.0, 0.0],
            [0.0, 0.0, 1.0, 0.0],
            [0.5, 0.5, 0.5, 0.5],
            [-0.265317, 0.034597, -0.764589, 0.586356],
            [0.706264, 0.706772, 0.028680, 0.028999],
        ];
        // a deterministic spread over the sphere
        for i in 0..50 {
            let f = i as f64;
            qs.push(canonical_quaternion([
                (f * 0.37).sin(),
                (f * 1.13).cos(),
                (f * 0.71 + 0.3).sin(),
                (f * 0.53).cos() + 0.01,
            ]));
        }
        qs
    }

    #[test]
    fn rotation_6d_keeps_rows_not_columns() {
        // 90 deg about z: R = [[0,-1,0],[1,0,0],[0,0,1]]; rows give (0,-1,0 | 1,0,0).
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let r6 = quaternion_to_rotation_6d([0.0, 0.0, h, h]);
        assert!(
            close(&r6, &[0.0, -1.0, 0.0, 1.0, 0.0, 0.0], 1e-12),
            "{r6:?}"
        );
    }

    #[test]
    fn quaternion_6d_round_trips() {
        for q in test_quaternions() {
            let q = canonical_quaternion(q);
            let back = rotation_6d_to_quaternion(&quaternion_to_rotation_6d(q));
            assert!(close(&back, &q, 1e-9), "{q:?} -> {back:?}");
        }
    }

    #[test]
    fn matrix_round_trips_and_is_orthonormal() {
        for q in test_quaternions() {
            let r = quaternion_to_matrix(q);
            let r2 = rotation_6d_to_matrix(&matrix_to_rotation_6d(&r));
            for i in 0..3 {
                assert!(close(&r[i], &r2[i], 1e-9));
                for j in 0..3 {
                    let d = dot(r2[i], r2[j]);
                    assert!((d - if i == j { 1.0 } else { 0.0 }).abs() < 1e-9);
                }
            }
        }
    }

    #[test]
    fn noisy_6d_still_gives_a_rotation() {
        let r = rotation_6d_to_matrix(&[2.0, 0.1, -0.3, 0.2, 1.5, 0.4]);
        let det = dot(r[0], cross(r[1], r[2]));
        assert!((det - 1.0).abs() < 1e-12);
        let zero = rotation_6d_to_matrix(&[0.0; 6]);
        assert!(zero.iter().flatten().all(|v| v.is_finite()));
    }
}
