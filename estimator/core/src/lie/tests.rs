//! One generic suite run over SO(3) and SE(3) (in the manner of sophus-rs),
//! then group-specific checks of the numerics near 0 and near pi.
//!
//! Samples are drawn from a ChaCha8 RNG with the fixed seed [`SEED`]; each
//! generic check first asserts it has at least [`MIN_SAMPLES`] inputs, so an
//! empty sample cannot pass. Every check states its tolerance.

use std::f64::consts::PI;

use nalgebra::{
    Const, DimMin, Matrix3, Point3, Quaternion, Rotation3, SMatrix, SVector, Translation3,
    UnitQuaternion, Vector3, Vector4, Vector6,
};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::so3::{LOG_SERIES_SIN_HALF_ANGLE, SERIES_ANGLE_RAD};
use super::{LieGroup, SE3, SO3, se3, so3};

const SEED: u64 = 0x4d55_5345_4c49_4533;
/// Random draws per sample, on top of the special angles.
const RANDOM_COUNT: usize = 400;
/// Every generic check refuses to run on fewer inputs than this.
const MIN_SAMPLES: usize = 300;
/// Angles (rad) every sample contains, about several axes: exactly 0, tiny,
/// both sides of the series threshold, and close to pi.
const SPECIAL_ANGLES: [f64; 12] = [
    0.0,
    1e-12,
    1e-8,
    1e-5,
    1e-3,
    0.1,
    0.5 - 1e-9,
    0.5,
    1.0,
    PI - 1e-3,
    PI - 1e-6,
    PI - 1e-9,
];
/// Tolerance (max abs entry) of the exact identities: round trips, axioms,
/// cross-checks against nalgebra's matrix exponential.
const TOL: f64 = 1e-9;
/// Central finite-difference step and tolerance (max abs entry).
const FD_STEP: f64 = 1e-6;
const FD_TOL: f64 = 1e-6;

fn rng() -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(SEED)
}

fn random_unit_axis(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    loop {
        let v = Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        let n = v.norm();
        if n > 0.1 && n <= 1.0 {
            return v / n;
        }
    }
}

/// The coordinate axes both ways and two diagonals, then `random` random axes.
fn axes(rng: &mut ChaCha8Rng, random: usize) -> Vec<Vector3<f64>> {
    let mut axes = vec![
        Vector3::x(),
        -Vector3::x(),
        Vector3::y(),
        -Vector3::y(),
        Vector3::z(),
        -Vector3::z(),
        Vector3::new(1.0, 1.0, 1.0).normalize(),
        Vector3::new(-1.0, 2.0, -3.0).normalize(),
    ];
    axes.extend((0..random).map(|_| random_unit_axis(rng)));
    axes
}

/// Rotation vectors with angle in `[0, pi)`: the special angles about many
/// axes, then uniform random angles about random axes.
fn so3_tangents(rng: &mut ChaCha8Rng) -> Vec<Vector3<f64>> {
    let axes = axes(rng, 4);
    let mut tangents: Vec<_> = SPECIAL_ANGLES
        .iter()
        .flat_map(|&angle| axes.iter().map(move |axis| axis * angle))
        .collect();
    for _ in 0..RANDOM_COUNT {
        let angle = rng.random_range(0.0..PI);
        tangents.push(random_unit_axis(rng) * angle);
    }
    tangents
}

/// `[rho; phi]` with the SO(3) tangents as `phi` and `rho` random in a 2 m
/// cube, zero for every fifth and tiny for every seventh.
fn se3_tangents(rng: &mut ChaCha8Rng) -> Vec<Vector6<f64>> {
    so3_tangents(rng)
        .into_iter()
        .enumerate()
        .map(|(i, phi)| {
            let rho = match (i % 5, i % 7) {
                (0, _) => Vector3::zeros(),
                (_, 0) => random_unit_axis(rng) * 1e-9,
                _ => Vector3::new(
                    rng.random_range(-2.0..2.0),
                    rng.random_range(-2.0..2.0),
                    rng.random_range(-2.0..2.0),
                ),
            };
            Vector6::new(rho.x, rho.y, rho.z, phi.x, phi.y, phi.z)
        })
        .collect()
}

/// Rotations: exp of the tangents, exp of angles in `(pi, 2 pi)` (quaternion
/// `w < 0`), both signs of the same quaternions, and uniform random unit
/// quaternions.
fn so3_elements(rng: &mut ChaCha8Rng) -> Vec<SO3> {
    let mut elements: Vec<SO3> = so3_tangents(rng).iter().map(so3::exp).collect();
    for _ in 0..RANDOM_COUNT / 4 {
        let angle = rng.random_range(PI..2.0 * PI);
        elements.push(so3::exp(&(random_unit_axis(rng) * angle)));
    }
    let negated: Vec<SO3> = elements
        .iter()
        .step_by(3)
        .map(|q| UnitQuaternion::new_unchecked(-q.into_inner()))
        .collect();
    elements.extend(negated);
    while elements.len() < 2 * RANDOM_COUNT {
        let q = Vector4::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        let n = q.norm();
        if n > 0.1 && n <= 1.0 {
            elements.push(UnitQuaternion::from_quaternion(Quaternion::from(q / n)));
        }
    }
    elements
}

/// Rigid transforms: the rotations with random translations in a 10 m cube
/// (zero for every fifth).
fn se3_elements(rng: &mut ChaCha8Rng) -> Vec<SE3> {
    so3_elements(rng)
        .into_iter()
        .enumerate()
        .map(|(i, rotation)| {
            let t = if i % 5 == 0 {
                Vector3::zeros()
            } else {
                Vector3::new(
                    rng.random_range(-5.0..5.0),
                    rng.random_range(-5.0..5.0),
                    rng.random_range(-5.0..5.0),
                )
            };
            SE3::from_parts(Translation3::from(t), rotation)
        })
        .collect()
}

fn assert_enough<T>(samples: &[T], what: &str) {
    assert!(
        samples.len() >= MIN_SAMPLES,
        "{what}: only {} samples, need at least {MIN_SAMPLES}",
        samples.len()
    );
}

/// Max abs entry of the difference of the two elements' matrices.
fn distance<G: LieGroup<DOF, DIM>, const DOF: usize, const DIM: usize>(a: &G, b: &G) -> f64 {
    (a.to_matrix() - b.to_matrix()).amax()
}

fn unit<const DOF: usize>(i: usize) -> SVector<f64, DOF> {
    let mut e = SVector::zeros();
    e[i] = 1.0;
    e
}

/// The rotation part `phi` of a tangent: the whole so(3) vector, or the last
/// three entries of `[rho; phi]`.
fn rotation_part<const DOF: usize>(v: &SVector<f64, DOF>) -> Vector3<f64> {
    Vector3::new(v[DOF - 3], v[DOF - 2], v[DOF - 1])
}

/// The matrix of `w -> vee([hat(v), hat(w)])`, built from `hat` and `vee`
/// alone (so for SE(3) it is `[[phi^, rho^], [0, phi^]]` in `[rho; phi]` order).
fn ad_matrix<G: LieGroup<DOF, DIM>, const DOF: usize, const DIM: usize>(
    v: &SVector<f64, DOF>,
) -> SMatrix<f64, DOF, DOF> {
    let hv = G::hat(v);
    let mut ad = SMatrix::<f64, DOF, DOF>::zeros();
    for i in 0..DOF {
        let he = G::hat(&unit(i));
        ad.set_column(i, &G::vee(&(hv * he - he * hv)));
    }
    ad
}

fn check_exp_of_log<G: LieGroup<DOF, DIM>, const DOF: usize, const DIM: usize>(
    elements: &[G],
    name: &str,
) -> f64 {
    assert_enough(elements, name);
    let mut worst: f64 = 0.0;
    for g in elements {
        let err = distance(&G::exp(&g.log()), g);
        assert!(err < TOL, "{name}: |exp(log(g)) - g| = {err:e}");
        worst = worst.max(err);
    }
    worst
}

fn check_log_of_exp<G: LieGroup<DOF, DIM>, const DOF: usize, const DIM: usize>(
    tangents: &[SVector<f64, DOF>],
    name: &str,
) -> f64 {
    assert_enough(tangents, name);
    let mut worst: f64 = 0.0;
    for v in tangents {
        assert!(rotation_part(v).norm() < PI);
        let err = (G::exp(v).log() - v).amax();
        assert!(
            err < TOL,
            "{name}: |log(exp(v)) - v| = {err:e} at v = {v:?}"
        );
        worst = worst.max(err);
    }
    worst
}

fn check_group_axioms<G: LieGroup<DOF, DIM>, const DOF: usize, const DIM: usize>(
    elements: &[G],
    name: &str,
) {
    assert_enough(elements, name);
    let id = G::identity();
    assert_eq!(id.to_matrix(), SMatrix::<f64, DIM, DIM>::identity());
    for (i, a) in elements.iter().enumerate() {
        let b = &elements[(i + 1) % elements.len()];
        let c = &elements[(i + 7) % elements.len()];
        assert!(distance(&id.compose(a), a) < TOL, "{name}: identity * g");
        assert!(distance(&a.compose(&id), a) < TOL, "{name}: g * identity");
        assert!(
            distance(&a.compose(&a.inverse()), &id) < TOL,
            "{name}: g * g^-1"
        );
        assert!(
            distance(&a.inverse().compose(a), &id) < TOL,
            "{name}: g^-1 * g"
        );
        assert!(
            distance(&a.compose(b).compose(c), &a.compose(&b.compose(c))) < TOL,
            "{name}: associativity"
        );
        let product_err = (a.compose(b).to_matrix() - a.to_matrix() * b.to_matrix()).amax();
        assert!(product_err < TOL, "{name}: compose is the matrix product");
    }
}

fn check_hat_vee<G: LieGroup<DOF, DIM>, const DOF: usize, const DIM: usize>(
    tangents: &[SVector<f64, DOF>],
    name: &str,
) {
    assert_enough(tangents, name);
    for v in tangents {
        assert_eq!(G::vee(&G::hat(v)), *v, "{name}: vee(hat(v))");
        let m = G::hat(v);
        assert_eq!(G::hat(&G::vee(&m)), m, "{name}: hat(vee(m))");
    }
}

fn check_exp_is_matrix_exponential<G: LieGroup<DOF, DIM>, const DOF: usize, const DIM: usize>(
    tangents: &[SVector<f64, DOF>],
    name: &str,
) -> f64
where
    Const<DIM>: DimMin<Const<DIM>, Output = Const<DIM>>,
{
    assert_enough(tangents, name);
    let mut worst: f64 = 0.0;
    for v in tangents {
        let err = (G::exp(v).to_matrix() - G::hat(v).exp()).amax();
        assert!(err < TOL, "{name}: |exp(v) - expm(hat(v))| = {err:e}");
        worst = worst.max(err);
    }
    worst
}

fn check_adjoint<G: LieGroup<DOF, DIM>, const DOF: usize, const DIM: usize>(
    elements: &[G],
    tangents: &[SVector<f64, DOF>],
    name: &str,
) {
    assert_enough(elements, name);
    assert_enough(tangents, name);
    for (g, v) in elements.iter().zip(tangents.iter().cycle()) {
        let conjugated = g.compose(&G::exp(v)).compose(&g.inverse());
        let err = distance(&conjugated, &G::exp(&(g.adjoint() * v)));
        assert!(err < TOL, "{name}: |g exp(v) g^-1 - exp(Ad_g v)| = {err:e}");
        let hat_err = (g.to_matrix() * G::hat(v) * g.inverse().to_matrix()
            - G::hat(&(g.adjoint() * v)))
        .amax();
        assert!(hat_err < TOL, "{name}: g hat(v) g^-1 = hat(Ad_g v)");
    }
}

/// Central differences of `d -> log(exp(v + d) * exp(v)^-1)`, which is
/// `J_l(v) d` to first order.
fn numeric_left_jacobian<G: LieGroup<DOF, DIM>, const DOF: usize, const DIM: usize>(
    v: &SVector<f64, DOF>,
) -> SMatrix<f64, DOF, DOF> {
    let exp_v_inv = G::exp(v).inverse();
    let mut jac = SMatrix::<f64, DOF, DOF>::zeros();
    for i in 0..DOF {
        let step = unit::<DOF>(i) * FD_STEP;
        let plus = G::exp(&(v + step)).compose(&exp_v_inv).log();
        let minus = G::exp(&(v - step)).compose(&exp_v_inv).log();
        jac.set_column(i, &((plus - minus) / (2.0 * FD_STEP)));
    }
    jac
}

/// Central differences of `d -> log(exp(d) * exp(v))`, which is
/// `v + J_l^-1(v) d` to first order (away from the cut at angle pi).
fn numeric_left_jacobian_inverse<G: LieGroup<DOF, DIM>, const DOF: usize, const DIM: usize>(
    v: &SVector<f64, DOF>,
) -> SMatrix<f64, DOF, DOF> {
    let exp_v = G::exp(v);
    let mut jac = SMatrix::<f64, DOF, DOF>::zeros();
    for i in 0..DOF {
        let step = unit::<DOF>(i) * FD_STEP;
        let plus = G::exp(&step).compose(&exp_v).log();
        let minus = G::exp(&(-step)).compose(&exp_v).log();
        jac.set_column(i, &((plus - minus) / (2.0 * FD_STEP)));
    }
    jac
}

/// Returns the worst errors of `J_l` and of `J_l^-1` against finite differences.
fn check_jacobians_by_finite_differences<
    G: LieGroup<DOF, DIM>,
    const DOF: usize,
    const DIM: usize,
>(
    tangents: &[SVector<f64, DOF>],
    name: &str,
) -> (f64, f64) {
    assert_enough(tangents, name);
    let (mut worst, mut worst_inv): (f64, f64) = (0.0, 0.0);
    for v in tangents {
        let err = (G::left_jacobian(v) - numeric_left_jacobian::<G, DOF, DIM>(v)).amax();
        assert!(
            err < FD_TOL,
            "{name}: J_l vs finite differences {err:e} at {v:?}"
        );
        worst = worst.max(err);
        if rotation_part(v).norm() < PI - 1e-4 {
            let err_inv = (G::left_jacobian_inverse(v)
                - numeric_left_jacobian_inverse::<G, DOF, DIM>(v))
            .amax();
            assert!(
                err_inv < FD_TOL,
                "{name}: J_l^-1 vs finite differences {err_inv:e} at {v:?}"
            );
            worst_inv = worst_inv.max(err_inv);
        }
    }
    (worst, worst_inv)
}

/// `J_l(v) = sum_n ad(v)^n / (n + 1)!`, summed to 100 terms, against the closed
/// form. Returns the worst error.
fn check_left_jacobian_is_ad_series<G: LieGroup<DOF, DIM>, const DOF: usize, const DIM: usize>(
    tangents: &[SVector<f64, DOF>],
    name: &str,
) -> f64 {
    assert_enough(tangents, name);
    let mut worst: f64 = 0.0;
    for v in tangents {
        let ad = ad_matrix::<G, DOF, DIM>(v);
        let mut term = SMatrix::<f64, DOF, DOF>::identity();
        let mut sum = term;
        for n in 1..100 {
            term = ad * term / (n as f64 + 1.0);
            sum += term;
        }
        let err = (G::left_jacobian(v) - sum).amax();
        assert!(err < TOL, "{name}: J_l vs ad series {err:e} at {v:?}");
        worst = worst.max(err);
        let adj_err =
            (G::exp(v).adjoint() - (SMatrix::identity() + ad * G::left_jacobian(v))).amax();
        assert!(adj_err < TOL, "{name}: Ad(exp v) = I + ad(v) J_l(v)");
    }
    worst
}

fn check_jacobian_times_inverse<G: LieGroup<DOF, DIM>, const DOF: usize, const DIM: usize>(
    tangents: &[SVector<f64, DOF>],
    name: &str,
) -> f64 {
    assert_enough(tangents, name);
    let mut worst: f64 = 0.0;
    for v in tangents {
        let j = G::left_jacobian(v);
        let j_inv = G::left_jacobian_inverse(v);
        let err = (j * j_inv - SMatrix::<f64, DOF, DOF>::identity())
            .amax()
            .max((j_inv * j - SMatrix::<f64, DOF, DOF>::identity()).amax());
        assert!(err < TOL, "{name}: J_l J_l^-1 - I = {err:e} at {v:?}");
        worst = worst.max(err);
    }
    worst
}

/// Tangents whose rotation angle spans `[0, 2 pi - 0.1]`, the valid range of
/// `J_l^-1` beyond the log's `[0, pi]`.
fn wide_angle<const DOF: usize>(
    tangents: &[SVector<f64, DOF>],
    rng: &mut ChaCha8Rng,
) -> Vec<SVector<f64, DOF>> {
    let mut wide = tangents.to_vec();
    for v in tangents.iter().take(RANDOM_COUNT) {
        let mut w = *v;
        let phi = random_unit_axis(rng) * rng.random_range(PI..2.0 * PI - 0.1);
        for k in 0..3 {
            w[DOF - 3 + k] = phi[k];
        }
        wide.push(w);
    }
    wide
}

#[test]
fn samples_contain_special_and_random_elements() {
    let mut rng = rng();
    let so3 = so3_tangents(&mut rng);
    assert_enough(&so3, "so3 tangents");
    assert_enough(&so3_elements(&mut rng), "so3 elements");
    assert_enough(&se3_tangents(&mut rng), "se3 tangents");
    assert_enough(&se3_elements(&mut rng), "se3 elements");
    for angle in SPECIAL_ANGLES {
        assert!(
            so3.iter().any(|v| v.norm() == angle),
            "missing angle {angle}"
        );
    }
}

#[test]
fn exp_log_round_trip_over_random_elements() {
    let mut rng = rng();
    let so3_err = check_exp_of_log(&so3_elements(&mut rng), "SO3");
    let se3_err = check_exp_of_log(&se3_elements(&mut rng), "SE3");
    eprintln!("exp(log(g)) - g: SO3 {so3_err:.2e}, SE3 {se3_err:.2e}");
}

#[test]
fn log_exp_round_trip_over_tangents_below_pi() {
    let mut rng = rng();
    let so3_err = check_log_of_exp::<SO3, 3, 3>(&so3_tangents(&mut rng), "SO3");
    let se3_err = check_log_of_exp::<SE3, 6, 4>(&se3_tangents(&mut rng), "SE3");
    eprintln!("log(exp(v)) - v: SO3 {so3_err:.2e}, SE3 {se3_err:.2e}");
}

#[test]
fn group_axioms_hold_over_random_elements() {
    let mut rng = rng();
    check_group_axioms(&so3_elements(&mut rng), "SO3");
    check_group_axioms(&se3_elements(&mut rng), "SE3");
}

#[test]
fn hat_vee_round_trip_over_random_tangents() {
    let mut rng = rng();
    check_hat_vee::<SO3, 3, 3>(&so3_tangents(&mut rng), "SO3");
    check_hat_vee::<SE3, 6, 4>(&se3_tangents(&mut rng), "SE3");
}

#[test]
fn exp_matches_matrix_exponential_of_hat() {
    let mut rng = rng();
    let so3_err = check_exp_is_matrix_exponential::<SO3, 3, 3>(&so3_tangents(&mut rng), "SO3");
    let se3_err = check_exp_is_matrix_exponential::<SE3, 6, 4>(&se3_tangents(&mut rng), "SE3");
    eprintln!("exp vs expm(hat): SO3 {so3_err:.2e}, SE3 {se3_err:.2e}");
}

#[test]
fn adjoint_conjugates_exp_over_random_elements() {
    let mut rng = rng();
    let tangents = so3_tangents(&mut rng);
    check_adjoint(&so3_elements(&mut rng), &tangents, "SO3");
    let tangents = se3_tangents(&mut rng);
    check_adjoint(&se3_elements(&mut rng), &tangents, "SE3");
}

#[test]
fn left_jacobians_match_central_finite_differences() {
    let mut rng = rng();
    let (so3_err, so3_inv_err) =
        check_jacobians_by_finite_differences::<SO3, 3, 3>(&so3_tangents(&mut rng), "SO3");
    let (se3_err, se3_inv_err) =
        check_jacobians_by_finite_differences::<SE3, 6, 4>(&se3_tangents(&mut rng), "SE3");
    eprintln!(
        "finite differences (step {FD_STEP:e}): SO3 J_l {so3_err:.2e}, J_l^-1 {so3_inv_err:.2e}; \
         SE3 J_l {se3_err:.2e}, J_l^-1 {se3_inv_err:.2e}"
    );
}

#[test]
fn left_jacobians_match_power_series_of_ad() {
    let mut rng = rng();
    let so3_err = check_left_jacobian_is_ad_series::<SO3, 3, 3>(&so3_tangents(&mut rng), "SO3");
    let se3_err = check_left_jacobian_is_ad_series::<SE3, 6, 4>(&se3_tangents(&mut rng), "SE3");
    eprintln!("J_l vs sum ad^n / (n+1)!: SO3 {so3_err:.2e}, SE3 {se3_err:.2e}");
}

#[test]
fn left_jacobian_times_inverse_is_identity_below_two_pi() {
    let mut rng = rng();
    let so3 = so3_tangents(&mut rng);
    let so3_err = check_jacobian_times_inverse::<SO3, 3, 3>(&wide_angle(&so3, &mut rng), "SO3");
    let se3 = se3_tangents(&mut rng);
    let se3_err = check_jacobian_times_inverse::<SE3, 6, 4>(&wide_angle(&se3, &mut rng), "SE3");
    eprintln!("J_l J_l^-1 - I: SO3 {so3_err:.2e}, SE3 {se3_err:.2e}");
}

#[test]
fn so3_log_angle_is_in_zero_pi_and_accurate_near_pi_for_all_axes() {
    let mut rng = rng();
    let axes = axes(&mut rng, 300);
    assert_enough(&axes, "axes");
    let mut worst: f64 = 0.0;
    for axis in &axes {
        for offset in [1e-3, 1e-6, 1e-7, 1e-9, 1e-12] {
            let angle = PI - offset;
            let expected = axis * angle;
            // Built by nalgebra, independently of `so3::exp`, from the
            // quaternion and from the rotation matrix.
            let from_axis =
                UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_unchecked(*axis), angle);
            let from_matrix = UnitQuaternion::from_rotation_matrix(
                &Rotation3::from_matrix_unchecked(so3::hat(&expected).exp()),
            );
            for r in [from_axis, from_matrix, so3::exp(&expected)] {
                let phi = so3::log(&r);
                assert!(phi.norm() <= PI, "angle {} above pi", phi.norm());
                let err = (phi - expected).amax();
                assert!(
                    err < TOL,
                    "log at pi - {offset:e} about {axis:?}: error {err:e}"
                );
                worst = worst.max(err);
            }
            // Past pi the log wraps to the short way round, about the opposite axis.
            let phi = so3::log(&so3::exp(&(axis * (PI + offset))));
            assert!(phi.norm() <= PI);
            assert!((phi + axis * (PI - offset)).amax() < TOL, "wrap past pi");
        }
        let at_pi = so3::log(&so3::exp(&(axis * PI)));
        assert!((at_pi.norm() - PI).abs() < 1e-12, "exactly pi");
        assert!(at_pi.cross(axis).amax() < 1e-12, "axis at exactly pi");
    }
    eprintln!("log near pi: worst error {worst:.2e}");
}

#[test]
fn so3_log_of_half_turn_quaternion_has_angle_pi_for_both_signs_of_zero_w() {
    for v in [Vector3::x(), Vector3::y(), -Vector3::z()] {
        for w in [0.0, -0.0] {
            let q = UnitQuaternion::new_unchecked(Quaternion::from_parts(w, v));
            let phi = so3::log(&q);
            assert!((phi.norm() - PI).abs() < 1e-15, "angle {}", phi.norm());
            assert!(phi.cross(&v).amax() < 1e-15);
        }
    }
}

#[test]
fn so3_log_ignores_quaternion_sign() {
    let mut rng = rng();
    let elements = so3_elements(&mut rng);
    assert_enough(&elements, "SO3");
    for q in elements.iter().filter(|q| q.angle() < PI - 1e-6) {
        let negated = UnitQuaternion::new_unchecked(-q.into_inner());
        assert!((so3::log(q) - so3::log(&negated)).amax() < 1e-15);
    }
}

#[test]
fn so3_exp_and_log_match_nalgebra_scaled_axis() {
    let mut rng = rng();
    let tangents = so3_tangents(&mut rng);
    assert_enough(&tangents, "SO3");
    for phi in &tangents {
        let theirs = UnitQuaternion::from_scaled_axis(*phi);
        assert!(so3::exp(phi).angle_to(&theirs) < 1e-12);
        assert!((so3::log(&theirs) - phi).amax() < TOL);
    }
}

#[test]
fn maps_are_exact_at_zero() {
    assert_eq!(so3::exp(&Vector3::zeros()), SO3::identity());
    assert_eq!(so3::log(&SO3::identity()), Vector3::zeros());
    assert_eq!(so3::left_jacobian(&Vector3::zeros()), Matrix3::identity());
    assert_eq!(
        so3::left_jacobian_inverse(&Vector3::zeros()),
        Matrix3::identity()
    );
    assert_eq!(
        se3::exp(&Vector6::zeros()).to_homogeneous(),
        SE3::identity().to_homogeneous()
    );
    assert_eq!(se3::log(&SE3::identity()), Vector6::zeros());
    assert_eq!(
        se3::left_jacobian(&Vector6::zeros()),
        nalgebra::Matrix6::identity()
    );
    assert_eq!(
        se3::left_jacobian_inverse(&Vector6::zeros()),
        nalgebra::Matrix6::identity()
    );
}

#[test]
fn series_branches_meet_closed_forms_at_threshold() {
    let below = SERIES_ANGLE_RAD.next_down();
    type Coefficient = fn(f64) -> f64;
    let checks: [(&str, Coefficient); 6] = [
        ("sin(theta / 2) / theta", so3::sin_half_over_angle),
        ("(1 - cos) / theta^2", so3::one_minus_cos_over_angle_sq),
        (
            "(theta - sin) / theta^3",
            so3::angle_minus_sin_over_angle_cubed,
        ),
        ("J_l^-1 coefficient", so3::inverse_jacobian_coeff),
        ("Q second coefficient", se3::q_second_coeff),
        ("Q third coefficient", se3::q_third_coeff),
    ];
    for (name, f) in checks {
        let err = ((f(below) - f(SERIES_ANGLE_RAD)) / f(SERIES_ANGLE_RAD)).abs();
        eprintln!("{name}: series vs closed form at {SERIES_ANGLE_RAD} rad: {err:.1e}");
        assert!(
            err < 1e-13,
            "{name}: series and closed form differ by {err:e}"
        );
    }
    let log_scale = |n: f64| so3::angle_over_vector_norm(n, (1.0 - n * n).sqrt());
    let n = LOG_SERIES_SIN_HALF_ANGLE;
    let err = ((log_scale(n.next_down()) - log_scale(n)) / log_scale(n)).abs();
    eprintln!("log scale: series vs closed form at |v| = {n}: {err:.1e}");
    assert!(
        err < 1e-13,
        "log scale: series and closed form differ by {err:e}"
    );
}

#[test]
fn so3_exp_rotates_x_to_y_about_z() {
    let r = so3::exp(&(Vector3::z() * (PI / 2.0)));
    assert!((r * Vector3::x() - Vector3::y()).amax() < 1e-15);
    assert!((r.to_matrix() * Vector3::x() - Vector3::y()).amax() < 1e-15);
}

#[test]
fn se3_exp_of_pure_translation_is_that_translation() {
    let xi = Vector6::new(1.0, -2.0, 3.0, 0.0, 0.0, 0.0);
    let t = se3::exp(&xi);
    assert_eq!(t.translation.vector, Vector3::new(1.0, -2.0, 3.0));
    assert_eq!(t.rotation, SO3::identity());
}

#[test]
fn se3_to_matrix_acts_like_the_transform_on_points() {
    let mut rng = rng();
    let elements = se3_elements(&mut rng);
    assert_enough(&elements, "SE3");
    let point_in_b = Point3::new(0.4, -1.3, 2.2);
    for a_from_b in &elements {
        let point_in_a = a_from_b * point_in_b;
        let homogeneous = a_from_b.to_matrix() * point_in_b.to_homogeneous();
        assert!((homogeneous - point_in_a.to_homogeneous()).amax() < 1e-12);
    }
}
