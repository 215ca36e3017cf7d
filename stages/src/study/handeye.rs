//! Robot-world/hand-eye calibration, AᵢX = ZBᵢ, in closed form (Li, Wang and Wu 2010: the
//! Kronecker form for the rotations, then linear least squares for the translations).
//!
//! In the study Aᵢ is the board markers' pose from motion capture (T_world_boardmarkers),
//! Bᵢ the board's pose from PnP (T_camera_board), X the board in its marker frame
//! (T_boardmarkers_board) and Z the camera in the world (T_world_camera): both sides are
//! T_world_board. The result seeds the joint refinement in [`super::refine`].

use nalgebra::{Isometry3, Matrix3, Rotation3, SMatrix, SVector, Translation3, UnitQuaternion, Vector3};

/// The nearest rotation to `m` (in Frobenius norm), with a positive determinant.
fn nearest_rotation(m: &Matrix3<f64>) -> Matrix3<f64> {
    let svd = m.svd(true, true);
    let (u, v_t) = (svd.u.unwrap(), svd.v_t.unwrap());
    let d = (u * v_t).determinant().signum();
    u * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d)) * v_t
}

/// X and Z from pairs (Aᵢ, Bᵢ); at least three pairs with rotations about different axes.
pub fn solve(a: &[Isometry3<f64>], b: &[Isometry3<f64>]) -> Result<(Isometry3<f64>, Isometry3<f64>), String> {
    if a.len() != b.len() || a.len() < 3 {
        return Err(format!(
            "{} and {} poses: AX = ZB needs the same number on both sides, at least 3",
            a.len(),
            b.len()
        ));
    }
    // vec(R_A·R_X) = (I ⊗ R_A)·vec(R_X) and vec(R_Z·R_B) = (R_Bᵀ ⊗ I)·vec(R_Z): each pair
    // gives nine rows of M·[vec R_X; vec R_Z] = 0, so the solution is the null vector of MᵀM.
    let mut mtm = SMatrix::<f64, 18, 18>::zeros();
    for (ai, bi) in a.iter().zip(b) {
        let (ra, rb) = (ai.rotation.to_rotation_matrix().into_inner(), bi.rotation.to_rotation_matrix().into_inner());
        let mut m = SMatrix::<f64, 9, 18>::zeros();
        let rbt = rb.transpose();
        for blk in 0..3 {
            for r in 0..3 {
                for c in 0..3 {
                    m[(3 * blk + r, 3 * blk + c)] = ra[(r, c)];
                    for bc in 0..3 {
                        // (R_Bᵀ ⊗ I): block (blk, bc) is R_Bᵀ[blk, bc]·I.
                        if r == c {
                            m[(3 * blk + r, 9 + 3 * bc + c)] -= rbt[(blk, bc)];
                        }
                    }
                }
            }
        }
        mtm += m.transpose() * m;
    }
    let eig = mtm.symmetric_eigen();
    let (k, _) = eig.eigenvalues.iter().enumerate().min_by(|x, y| x.1.total_cmp(y.1)).unwrap();
    let v: SVector<f64, 18> = eig.eigenvectors.column(k).into_owned();
    let mut rx = Matrix3::from_column_slice(&v.as_slice()[0..9]);
    let mut rz = Matrix3::from_column_slice(&v.as_slice()[9..18]);
    // The null vector has an arbitrary scale and sign: a rotation has determinant +1.
    let scale = rx.determinant().signum() * rx.determinant().abs().cbrt();
    if scale == 0.0 || !scale.is_finite() {
        return Err(
            "the rotations of A and B are degenerate: the board must turn about at least two different axes".into()
        );
    }
    rx /= scale;
    rz /= scale;
    let (rx, rz) = (nearest_rotation(&rx), nearest_rotation(&rz));
    // R_A·t_X − t_Z = R_Z·t_B − t_A, by normal equations over all pairs.
    let mut ata = SMatrix::<f64, 6, 6>::zeros();
    let mut atb = SVector::<f64, 6>::zeros();
    for (ai, bi) in a.iter().zip(b) {
        let mut m = SMatrix::<f64, 3, 6>::zeros();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&ai.rotation.to_rotation_matrix().into_inner());
        m.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-Matrix3::identity()));
        let rhs = rz * bi.translation.vector - ai.translation.vector;
        ata += m.transpose() * m;
        atb += m.transpose() * rhs;
    }
    let t = ata
        .cholesky()
        .ok_or("the translations of AX = ZB are degenerate: the board must turn about at least two different axes")?
        .solve(&atb);
    let iso = |r: Matrix3<f64>, t: Vector3<f64>| {
        Isometry3::from_parts(
            Translation3::from(t),
            UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r)),
        )
    };
    Ok((iso(rx, t.fixed_rows::<3>(0).into_owned()), iso(rz, t.fixed_rows::<3>(3).into_owned())))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Exact data gives X and Z back to 1e-9; with 0.5 mm and 0.05° of noise on B (PnP-like)
    /// over 200 varied poses, to 2 mm and 0.1°.
    #[test]
    fn recovers_known_transforms() {
        let x = Isometry3::new(Vector3::new(0.01, -0.02, 0.005), Vector3::new(0.02, -0.03, 0.05));
        let z = Isometry3::new(Vector3::new(0.5, -2.0, 1.0), Vector3::new(-1.4, 0.1, 0.2));
        let mut rng = crate::maths::rng::Rng::new(3, 0);
        for (noise_m, noise_rad, tol_m, tol_rad) in
            [(0.0, 0.0, 1e-9, 1e-9), (5e-4, 0.05f64.to_radians(), 2e-3, 0.1f64.to_radians())]
        {
            let (mut a, mut b) = (Vec::new(), Vec::new());
            for _ in 0..200 {
                let bi = Isometry3::new(
                    Vector3::new(0.3 * rng.signed(), 0.2 * rng.signed(), 1.5 + 0.4 * rng.signed()),
                    Vector3::new(0.5 * rng.signed(), 0.5 * rng.signed(), 0.8 * rng.signed()),
                );
                let ai = z * bi * x.inverse();
                let noise = Isometry3::new(
                    Vector3::new(rng.normal(), rng.normal(), rng.normal()) * noise_m,
                    Vector3::new(rng.normal(), rng.normal(), rng.normal()) * noise_rad,
                );
                a.push(ai);
                b.push(bi * noise);
            }
            let (xs, zs) = solve(&a, &b).unwrap();
            for (got, want) in [(xs, x), (zs, z)] {
                let d = got.inverse() * want;
                assert!(
                    d.translation.vector.norm() < tol_m && d.rotation.angle() < tol_rad,
                    "off by {} m, {} rad",
                    d.translation.vector.norm(),
                    d.rotation.angle()
                );
            }
        }
    }
}
