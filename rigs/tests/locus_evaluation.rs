//! The ring shear evaluation (Schulze; ASTM D6773) against independently derived values, and the
//! series post-processing on synthetic series.

use demcal_rigs::ring_shear::evaluation::*;

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs().max(1e-300)
}

fn assert_rel(what: &str, got: f64, want: f64, tol: f64) {
    assert!(rel(got, want) <= tol, "{what}: got {got:.17e}, want {want:.17e} (relative {:.3e} > {tol:.0e})", rel(got, want));
}

/// Shear points exactly on `tau = c + sigma tan(phi)` at 40, 60 and 80% of sigma_pre.
fn locus_points(phi_deg: f64, c: f64, sigma_pre: f64) -> Vec<StressPoint> {
    let t = phi_deg.to_radians().tan();
    [0.4, 0.6, 0.8].iter().map(|f| StressPoint::new(f * sigma_pre, c + f * sigma_pre * t)).collect()
}

/// The consolidation circle by geometry, independent of the closed form: parameterize the circle
/// by its tangent point T = (s_t, tau_t) on the locus; its centre is where the normal to the locus
/// at T meets the sigma axis, s_m = s_t + tau_t tan(phi), and its radius is the length of that
/// normal, r = tau_t / cos(phi). Bisect on s_t for the circle through P; the tangent point of the
/// smaller circle lies between the locus's sigma intercept (r = 0, P outside) and sigma_pre (P
/// inside when it is below the locus). Returns (centre, radius).
fn tangent_circle_by_bisection(phi_deg: f64, c: f64, p: StressPoint) -> (f64, f64) {
    let phi = phi_deg.to_radians();
    let t = phi.tan();
    let h = |s_t: f64| {
        let tau_t = c + s_t * t;
        let s_m = s_t + tau_t * t;
        let r = tau_t / phi.cos();
        (p.sigma_pa - s_m).powi(2) + p.tau_pa.powi(2) - r * r
    };
    let (mut lo, mut hi) = (-c / t, p.sigma_pa);
    assert!(h(lo) > 0.0 && h(hi) < 0.0, "bracket");
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if mid <= lo || mid >= hi {
            break;
        }
        if h(mid) > 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let s_t = 0.5 * (lo + hi);
    let tau_t = c + s_t * t;
    (s_t + tau_t * t, tau_t / phi.cos())
}

/// f_c by geometry: the circle through the origin with centre R on the sigma axis whose distance
/// to the locus, (c + R tan phi) cos phi, equals R, bisected on R.
fn unconfined_by_bisection(phi_deg: f64, c: f64) -> f64 {
    let phi = phi_deg.to_radians();
    let g = |r: f64| (c + r * phi.tan()) * phi.cos() - r;
    let (mut lo, mut hi) = (0.0, 1.0);
    while g(hi) > 0.0 {
        hi *= 2.0;
    }
    for _ in 0..300 {
        let mid = 0.5 * (lo + hi);
        if mid <= lo || mid >= hi {
            break;
        }
        if g(mid) > 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    lo + hi
}

#[test]
fn known_locus_matches_independent_geometry() {
    // Lactose at 2 kPa (thesis Table 6.2) and two other loci, pre-shear points below them.
    let cases = [
        (34.7, 461.0, 2000.0, 2000.0 * 40.8f64.to_radians().tan()),
        (31.7, 164.0, 400.0, 400.0 * 43.7f64.to_radians().tan()),
        (20.0, 50.0, 10_000.0, 2500.0),
        (45.0, 1000.0, 3000.0, 3990.0),
    ];
    for (phi, c, sigma_pre, tau_pre) in cases {
        let pre = StressPoint::new(sigma_pre, tau_pre);
        let pts = locus_points(phi, c, sigma_pre);
        let e = evaluate_locus(pre, &pts, LocusFit::ShearPointsOnly, Some(600.0)).unwrap();
        assert_rel("phi_lin", e.phi_lin_deg, phi, 1e-12);
        assert_rel("cohesion", e.cohesion_pa, c, 1e-11);
        assert_rel("r_squared", e.r_squared, 1.0, 1e-12);
        let f_c = unconfined_by_bisection(phi, c);
        let p = phi.to_radians();
        assert_rel("f_c (bisection)", e.f_c_pa, f_c, 1e-9);
        assert_rel("f_c (2c cos/(1-sin))", e.f_c_pa, 2.0 * c * p.cos() / (1.0 - p.sin()), 1e-12);
        let (centre, radius) = tangent_circle_by_bisection(phi, c, pre);
        // The bisected circle does pass through P and touch the locus.
        assert_rel("through P", (pre.sigma_pa - centre).hypot(pre.tau_pa), radius, 1e-12);
        assert_rel("tangent", (c + centre * p.tan()) * p.cos(), radius, 1e-12);
        assert_rel("sigma_1", e.sigma_1_pa, centre + radius, 1e-9);
        assert_rel("sigma_2", e.sigma_2_pa, centre - radius, 1e-9);
        assert_rel("ff_c", e.ff_c, (centre + radius) / f_c, 1e-9);
        assert_rel("phi_e", e.phi_e_deg, (radius / centre).asin().to_degrees(), 1e-9);
        assert_rel("phi_sf", e.phi_sf_deg, (tau_pre / sigma_pre).atan().to_degrees(), 1e-14);
        assert_rel("ff_rho", e.ff_rho.unwrap(), e.ff_c * 0.6, 1e-15);
        assert!(!e.discriminant_clamped);
        assert_eq!(e.flow_class, FlowClass::from_ff_c(e.ff_c));
        // The published closed form (contact-models.md), in the shifted axis, agrees too.
        let s = sigma_pre + c / p.tan();
        let c2 = p.cos().powi(2);
        let cp = (s - (s * s - c2 * (s * s + tau_pre * tau_pre)).sqrt()) / c2;
        assert_rel("sigma_1 (closed form)", e.sigma_1_pa, cp * (1.0 + p.sin()) - c / p.tan(), 1e-9);
    }
    // Lactose at 2 kPa: a cohesive powder, sigma_1 about 4.27 kPa, f_c about 1.76 kPa.
    let pre = StressPoint::new(2000.0, 2000.0 * 40.8f64.to_radians().tan());
    let e = evaluate_locus(pre, &locus_points(34.7, 461.0, 2000.0), LocusFit::default(), None).unwrap();
    assert!((e.sigma_1_pa - 4274.0).abs() < 5.0 && (e.f_c_pa - 1760.0).abs() < 5.0, "{e:?}");
    assert_eq!(e.flow_class, FlowClass::Cohesive);
    assert_eq!(e.ff_rho, None);
}

#[test]
fn the_fit_through_the_pre_shear_point_uses_it() {
    let pre = StressPoint::new(2000.0, 1700.0);
    let pts = locus_points(34.7, 461.0, 2000.0);
    let mut all = pts.clone();
    all.push(pre);
    let line = fit_line(&all).unwrap();
    let e = evaluate_locus(pre, &pts, LocusFit::WithPreShear, None).unwrap();
    assert_eq!(e.n_fit_points, 4);
    assert_rel("slope", e.phi_lin_deg, line.phi_deg, 1e-14);
    assert_rel("intercept", e.cohesion_pa, line.intercept_pa, 1e-14);
    assert!(e.r_squared < 1.0 && e.r_squared > 0.9);
    assert!(e.phi_lin_deg < 34.7, "the point below the line lowers the slope");
    let (centre, radius) = tangent_circle_by_bisection(e.phi_lin_deg, e.cohesion_pa, pre);
    assert_rel("sigma_1", e.sigma_1_pa, centre + radius, 1e-9);
}

#[test]
fn pre_shear_point_above_the_locus_is_a_named_error() {
    let pts = locus_points(30.0, 300.0, 2000.0);
    let tau_l = 300.0 + 2000.0 * 30f64.to_radians().tan();
    let pre = StressPoint::new(2000.0, tau_l * 1.01);
    let err = evaluate_locus(pre, &pts, LocusFit::ShearPointsOnly, None).unwrap_err();
    match &err {
        LocusError::PreShearAboveLocus { tau_locus_pa, phi_lin_deg, cohesion_pa, .. } => {
            assert_rel("tau_locus", *tau_locus_pa, tau_l, 1e-12);
            assert_rel("phi", *phi_lin_deg, 30.0, 1e-12);
            assert_rel("c", *cohesion_pa, 300.0, 1e-11);
        }
        other => panic!("wrong error {other:?}"),
    }
    let msg = err.to_string();
    assert!(msg.contains("above the extended yield locus") && msg.contains("steady-state"), "{msg}");
    assert!(!msg.contains("--with-preshear"), "{msg}");
    // A point just above the line beyond rounding (1e-9 relative) is refused too.
    let pre = StressPoint::new(2000.0, tau_l * (1.0 + 1e-9));
    assert!(matches!(evaluate_locus(pre, &pts, LocusFit::ShearPointsOnly, None), Err(LocusError::PreShearAboveLocus { .. })));
    // With the thesis's fit the message names the Schulze fit as the fix.
    let curved = [StressPoint::new(800.0, 900.0), StressPoint::new(1200.0, 1100.0), StressPoint::new(1600.0, 1250.0)];
    let err = evaluate_locus(StressPoint::new(2000.0, 1500.0), &curved, LocusFit::WithPreShear, None).unwrap_err();
    assert!(err.to_string().contains("--with-preshear"), "{err}");
    // The line alone is still available for the caller.
    let line = fit_locus(StressPoint::new(2000.0, 1500.0), &curved, LocusFit::WithPreShear).unwrap();
    assert_eq!(line.n, 4);
}

#[test]
fn rounding_level_negative_discriminant_is_clamped() {
    let (phi, c, sp) = (30.0f64, 300.0, 2000.0);
    let pts = locus_points(phi, c, sp);
    let tau_l = c + sp * phi.to_radians().tan();
    // On the locus up to rounding: 1e-14 above it.
    let pre = StressPoint::new(sp, tau_l * (1.0 + 1e-14));
    let e = evaluate_locus(pre, &pts, LocusFit::ShearPointsOnly, None).unwrap();
    assert!(e.discriminant_clamped);
    // D = 0: the circle touches the locus at the pre-shear point; its centre is where the normal
    // to the locus at P meets the sigma axis.
    let p = phi.to_radians();
    let centre = sp + tau_l * p.tan();
    let radius = tau_l / p.cos();
    assert_rel("sigma_1", e.sigma_1_pa, centre + radius, 1e-9);
    assert_rel("sigma_2", e.sigma_2_pa, centre - radius, 1e-9);
    assert_rel("phi_e", e.phi_e_deg, (radius / centre).asin().to_degrees(), 1e-9);
    // Exactly on the line is not clamped (D >= 0) and gives the same circle.
    let on = evaluate_locus(StressPoint::new(sp, tau_l), &pts, LocusFit::ShearPointsOnly, None).unwrap();
    assert_rel("sigma_1 on the line", on.sigma_1_pa, centre + radius, 1e-9);
    // The public circle helper agrees and flags the clamp.
    let (circle, clamped) = consolidation_circle(pre, phi, c).unwrap();
    assert!(clamped);
    assert_rel("helper sigma_1", circle.sigma_1_pa(), centre + radius, 1e-9);
}

#[test]
fn bad_inputs_are_named_errors() {
    let pre = StressPoint::new(2000.0, 1700.0);
    let pts = locus_points(34.7, 461.0, 2000.0);
    let e = |pre, pts: &[StressPoint]| evaluate_locus(pre, pts, LocusFit::ShearPointsOnly, None).unwrap_err();
    assert!(matches!(e(pre, &pts[..1]), LocusError::TooFewShearPoints { n: 1 }));
    assert!(matches!(e(pre, &[]), LocusError::TooFewShearPoints { n: 0 }));
    let mut nan = pts.clone();
    nan[1].tau_pa = f64::NAN;
    assert!(matches!(e(pre, &nan), LocusError::NonFinite { .. }));
    assert!(matches!(e(StressPoint::new(f64::INFINITY, 1.0), &pts), LocusError::NonFinite { .. }));
    assert!(matches!(e(StressPoint::new(-2000.0, 1700.0), &pts), LocusError::NonPositive { .. }));
    let falling = [StressPoint::new(800.0, 1200.0), StressPoint::new(1600.0, 1000.0)];
    let err = e(pre, &falling);
    assert!(matches!(err, LocusError::NegativeSlope { .. }) && err.to_string().contains("swapped"), "{err}");
    let same = [StressPoint::new(800.0, 900.0), StressPoint::new(800.0, 950.0)];
    assert!(matches!(e(pre, &same), LocusError::DegenerateNormalStresses { .. }));
    let beyond = [StressPoint::new(800.0, 900.0), StressPoint::new(2500.0, 2000.0)];
    assert!(matches!(e(pre, &beyond), LocusError::ShearNotBelowPreShear { index: 1, .. }));
    assert!(matches!(evaluate_locus(pre, &pts, LocusFit::ShearPointsOnly, Some(-1.0)), Err(LocusError::NonPositive { .. })));
    // Huge cohesion against the pre-shear stress: the circle reaches into tension.
    let big_c = locus_points(30.0, 5000.0, 1000.0);
    assert!(matches!(
        evaluate_locus(StressPoint::new(1000.0, 1000.0), &big_c, LocusFit::ShearPointsOnly, None),
        Err(LocusError::MinorStressNotCompressive { .. })
    ));
    // Every message is non-empty and names a fix-like hint.
    for err in [e(pre, &pts[..1]), e(pre, &nan), e(pre, &same), e(pre, &beyond)] {
        assert!(err.to_string().len() > 30, "{err}");
    }
}

#[test]
fn no_cohesion_gives_an_infinite_flow_function() {
    let pre = StressPoint::new(2000.0, 1000.0);
    let pts = locus_points(30.0, 0.0, 2000.0);
    let e = evaluate_locus(pre, &pts, LocusFit::ShearPointsOnly, Some(1500.0)).unwrap();
    assert!(e.f_c_pa.abs() < 1e-9 || e.ff_c.is_infinite());
    assert_eq!(e.flow_class, FlowClass::FreeFlowing);
    // Cohesionless: sigma_1 of the circle tangent to tau = sigma tan(phi) is centre (1 + sin phi).
    let json = serde_json::to_value(&e).unwrap();
    assert!(json["sigma_1_pa"].is_f64());
    // A slightly negative cohesion (a cohesionless DEM bed's noise): f_c < 0, ff_c infinite,
    // written as null in JSON.
    let pts = locus_points(30.0, -10.0, 2000.0);
    let e = evaluate_locus(pre, &pts, LocusFit::ShearPointsOnly, None).unwrap();
    assert!(e.f_c_pa < 0.0 && e.ff_c.is_infinite() && e.flow_class == FlowClass::FreeFlowing);
    assert!(serde_json::to_value(&e).unwrap()["ff_c"].is_null());
}

#[test]
fn jenike_class_boundaries() {
    use FlowClass::*;
    let cases = [
        (0.5, NotFlowing),
        (0.999_999, NotFlowing),
        (1.0, VeryCohesive),
        (1.999_999, VeryCohesive),
        (2.0, Cohesive),
        (3.999_999, Cohesive),
        (4.0, EasyFlowing),
        (9.999_999, EasyFlowing),
        (10.0, FreeFlowing),
        (1e6, FreeFlowing),
        (f64::INFINITY, FreeFlowing),
    ];
    for (ff, class) in cases {
        assert_eq!(FlowClass::from_ff_c(ff), class, "ff_c = {ff}");
    }
    assert_eq!(VeryCohesive.to_string(), "very cohesive");
    assert_eq!(EasyFlowing.to_string(), "easy-flowing");
    assert_eq!(FreeFlowing.to_string(), "free-flowing");
    assert_eq!(NotFlowing.to_string(), "not flowing");
    assert_eq!(Cohesive.to_string(), "cohesive");
    assert_eq!(serde_json::to_string(&VeryCohesive).unwrap(), "\"very_cohesive\"");
}

#[test]
fn serialized_keys_carry_units() {
    let pre = StressPoint::new(2000.0, 1726.0);
    let e = evaluate_locus(pre, &locus_points(34.7, 461.0, 2000.0), LocusFit::ShearPointsOnly, Some(600.0)).unwrap();
    let v = serde_json::to_value(&e).unwrap();
    for key in [
        "phi_lin_deg",
        "cohesion_pa",
        "f_c_pa",
        "sigma_1_pa",
        "sigma_2_pa",
        "ff_c",
        "flow_class",
        "phi_e_deg",
        "phi_sf_deg",
        "r_squared",
        "ff_rho",
        "bulk_density_kg_m3",
        "sigma_pre_pa",
        "tau_pre_pa",
    ] {
        assert!(v.get(key).is_some(), "missing {key} in {v}");
    }
    assert_eq!(v["fit"], "shear_points_only");
    assert_eq!(v["flow_class"], "cohesive");
}

#[test]
fn critical_state_angle_is_eq_2_1() {
    assert_rel("phi_crit", critical_state_angle_deg(2000.0 * 40.8f64.to_radians().tan(), 2000.0), 40.8, 1e-13);
    assert_rel("45", critical_state_angle_deg(1.0, 1.0), 45.0, 1e-15);
    assert!(critical_state_angle_deg(1.0, 0.0).is_nan());
}

// ---------------------------------------------------------------------------------------------
// Series helpers.

/// A deterministic "noise": a triangle wave of the travel, piecewise linear with kinks at
/// multiples of 0.25 mm, zero mean over each 1 mm.
fn triangle(x_mm: f64, amplitude: f64) -> f64 {
    let u = (x_mm / 1.0).rem_euclid(1.0);
    amplitude
        * if u < 0.25 {
            4.0 * u
        } else if u < 0.75 {
            2.0 - 4.0 * u
        } else {
            4.0 * u - 4.0
        }
}

/// Samples of `f(travel_mm)` over `[0, length_mm]` at wall speed `v_mm_s` and 100 samples per s.
fn sampled(f: impl Fn(f64) -> f64, length_mm: f64, v_mm_s: f64) -> (Vec<f64>, Vec<f64>) {
    let dt = 0.01;
    let n = (length_mm / (v_mm_s * dt)).round() as usize;
    (0..=n)
        .map(|i| {
            let x = i as f64 * v_mm_s * dt;
            (x * 1e-3, f(x))
        })
        .unzip()
}

#[test]
fn window_mean_is_a_trailing_travel_weighted_mean() {
    // Exact for a linear series: the trailing mean of y = x over [x - w, x] is x - w/2.
    let x: Vec<f64> = (0..=200).map(|i| i as f64 * 0.05).collect();
    let y = x.clone();
    let m = window_mean(&x, &y, 2.0);
    for i in 0..x.len() {
        let want = if x[i] >= 2.0 { x[i] - 1.0 } else { 0.5 * x[i] };
        assert!((m[i] - want).abs() < 1e-12, "{i}: {} vs {want}", m[i]);
    }
    // Uneven sampling (the wall speed changes) gives the same values where the samples coincide.
    let xu: Vec<f64> = (0..=100).map(|i| i as f64 * 0.1).chain((1..=100).map(|i| 10.0 + i as f64 * 0.025)).collect();
    let mu = window_mean(&xu, &xu, 2.0);
    for (xi, mi) in xu.iter().zip(&mu) {
        let want = if *xi >= 2.0 { xi - 1.0 } else { 0.5 * xi };
        assert!((mi - want).abs() < 1e-12);
    }
    assert!(matches!(try_window_mean(&[0.0, 1.0], &[1.0], 1.0), Err(SeriesError::LengthMismatch { .. })));
    assert!(matches!(try_window_mean(&[0.0, 1.0, 0.5], &[1.0; 3], 1.0), Err(SeriesError::TravelDecreasing { index: 2, .. })));
    assert!(matches!(try_window_mean(&[0.0, 1.0], &[1.0; 2], 0.0), Err(SeriesError::BadParameter { .. })));
}

#[test]
fn steady_plateau_is_found_and_converged() {
    // A rise to a plateau of 1500 Pa with a +-3% triangle "noise", 30 mm of travel.
    let f = |x: f64| 1500.0 * (1.0 - (-x / 2.0).exp()) + triangle(x, 45.0);
    let (x, y) = sampled(f, 30.0, 3.0);
    let s = steady_state(&x, &y, DEFAULT_WINDOW_TRAVEL_M, DEFAULT_STEADY_TRAVEL_M, DEFAULT_STEADY_TOLERANCE).unwrap();
    assert!(s.converged, "{s:?}");
    assert!((s.mean - 1500.0).abs() < 1.0, "{s:?}");
    assert!((s.start_travel - 0.024).abs() < 1e-12 && (s.end_travel - 0.030).abs() < 1e-12);
    assert!((200..=202).contains(&s.samples), "{s:?}");
    // A strongly drifting series does not converge within 5%.
    let (x2, y2) = sampled(|x| 100.0 + 40.0 * x, 30.0, 3.0);
    let s2 = steady_state(&x2, &y2, DEFAULT_WINDOW_TRAVEL_M, DEFAULT_STEADY_TRAVEL_M, 0.05).unwrap();
    assert!(!s2.converged && s2.relative_drift > 0.1, "{s2:?}");
    // Less travel than the span is an error.
    let (x3, y3) = sampled(f, 4.0, 3.0);
    assert!(matches!(steady_state(&x3, &y3, DEFAULT_WINDOW_TRAVEL_M, DEFAULT_STEADY_TRAVEL_M, 0.05), Err(SeriesError::TooShort { .. })));
}

#[test]
fn peak_followed_by_a_drop() {
    // Rise to 1200 Pa at 5 mm, then soften to 1000 Pa; small triangle noise.
    let f = |x: f64| {
        let base = if x < 5.0 { 1200.0 * x / 5.0 } else { 1000.0 + 200.0 * (-(x - 5.0) / 1.5).exp() };
        base + triangle(x, 5.0)
    };
    let (x, y) = sampled(f, 20.0, 3.0);
    let p = failure_peak(&x, &y, DEFAULT_WINDOW_TRAVEL_M, DEFAULT_DROP_FRACTION).unwrap();
    assert!(p.dropped, "{p:?}");
    // The trailing 3 mm mean underpredicts the raw 1200 Pa peak and lags it.
    assert!(p.tau_pa > 1050.0 && p.tau_pa < 1200.0, "{p:?}");
    assert!(p.travel_m > 0.005 && p.travel_m < 0.0085, "{p:?}");
    let smooth = window_mean(&x, &y, DEFAULT_WINDOW_TRAVEL_M);
    assert_eq!(smooth[p.index], p.tau_pa);
    // The peak is the running maximum before the first 2% drop.
    let after = smooth[p.index..].iter().position(|s| *s <= p.tau_pa * 0.98).unwrap() + p.index;
    assert!(smooth[..after].iter().all(|s| *s <= p.tau_pa));
}

#[test]
fn first_drop_decides_even_if_the_stress_rises_again_later() {
    // Failure at 5 mm (1000 Pa), a 10% drop, then a later rise to 1100 Pa (e.g. re-consolidation).
    let f = |x: f64| {
        if x < 5.0 {
            1000.0 * x / 5.0
        } else if x < 9.0 {
            1000.0 - 100.0 * (x - 5.0) / 4.0
        } else {
            900.0 + 200.0 * ((x - 9.0) / 4.0).min(1.0)
        }
    };
    let (x, y) = sampled(f, 20.0, 3.0);
    let p = failure_peak(&x, &y, 1e-3, 0.02).unwrap();
    assert!(p.dropped && p.tau_pa < 1000.0 && p.tau_pa > 950.0 && p.travel_m < 0.0065, "{p:?}");
}

#[test]
fn peak_without_a_drop_reports_the_maximum() {
    // A monotone rise to a plateau: no drop, the maximum of the smoothed series.
    let f = |x: f64| 1200.0 * (1.0 - (-x / 2.0).exp());
    let (x, y) = sampled(f, 15.0, 3.0);
    let p = failure_peak(&x, &y, DEFAULT_WINDOW_TRAVEL_M, DEFAULT_DROP_FRACTION).unwrap();
    assert!(!p.dropped, "{p:?}");
    let smooth = window_mean(&x, &y, DEFAULT_WINDOW_TRAVEL_M);
    assert_eq!(p.index, x.len() - 1);
    assert_eq!(p.tau_pa, smooth.iter().cloned().fold(f64::MIN, f64::max));
    // Shorter than one window: an error naming what is missing.
    let (xs, ys) = sampled(f, 2.0, 3.0);
    let err = failure_peak(&xs, &ys, DEFAULT_WINDOW_TRAVEL_M, 0.02).unwrap_err();
    assert!(err.to_string().contains("window"), "{err}");
}

#[test]
fn results_do_not_depend_on_the_wall_speed() {
    // The same stress-travel curve sampled at 100 Hz with the wall at 2.5 mm/s and at 5 mm/s (half
    // the samples per mm). The curve is piecewise linear with kinks on the coarse grid, so the
    // travel-weighted means are the same up to rounding.
    let f = |x: f64| {
        let base = if x < 5.0 {
            240.0 * x
        } else if x < 8.0 {
            1200.0 - 60.0 * (x - 5.0)
        } else {
            1020.0
        };
        base + triangle(x, 10.0)
    };
    let (x1, y1) = sampled(f, 24.0, 2.5);
    let (x2, y2) = sampled(f, 24.0, 5.0);
    assert_eq!(x1.len(), 2 * x2.len() - 1);
    let w = DEFAULT_WINDOW_TRAVEL_M;
    let s1 = steady_state(&x1, &y1, w, DEFAULT_STEADY_TRAVEL_M, 0.05).unwrap();
    let s2 = steady_state(&x2, &y2, w, DEFAULT_STEADY_TRAVEL_M, 0.05).unwrap();
    assert_rel("steady mean", s1.mean, s2.mean, 1e-12);
    // (The finer series' smoothed maximum may fall between the coarse samples.)
    assert!((s1.max_relative_deviation - s2.max_relative_deviation).abs() < 1e-3);
    assert_eq!(s1.converged, s2.converged);
    let m1 = window_mean(&x1, &y1, w);
    let m2 = window_mean(&x2, &y2, w);
    for (k, v) in m2.iter().enumerate() {
        assert!((m1[2 * k] - v).abs() < 1e-9, "sample {k}: {} vs {v}", m1[2 * k]);
    }
    let p1 = failure_peak(&x1, &y1, w, 0.02).unwrap();
    let p2 = failure_peak(&x2, &y2, w, 0.02).unwrap();
    assert!(p1.dropped && p2.dropped);
    assert_rel("peak", p1.tau_pa, p2.tau_pa, 1e-4);
    assert!((p1.travel_m - p2.travel_m).abs() <= 0.05e-3 + 1e-12, "{p1:?} {p2:?}");
    let psi1 = dilatancy_angle_deg(&x1, &y1.iter().map(|v| v * 1e-8).collect::<Vec<_>>(), 1e-3).unwrap();
    let psi2 = dilatancy_angle_deg(&x2, &y2.iter().map(|v| v * 1e-8).collect::<Vec<_>>(), 1e-3).unwrap();
    assert_rel("psi", psi1, psi2, 1e-9);
}

#[test]
fn dilatancy_angle_from_the_top_plate_rise() {
    // The top plate rises by 0.1 mm per mm of travel between 2 and 6 mm (psi = atan 0.1 =
    // 5.71 deg), flat elsewhere, with a deterministic wobble of +-2 um.
    let rise_mm = |x: f64| {
        let r = if x < 2.0 {
            0.0
        } else if x < 6.0 {
            0.1 * (x - 2.0)
        } else {
            0.4
        };
        r + 0.002 * (x * 37.0).sin()
    };
    let (x, rise) = sampled(|x| rise_mm(x) * 1e-3, 10.0, 3.0);
    let psi = dilatancy_angle_deg(&x, &rise, 1e-3).unwrap();
    assert!((psi - 0.1f64.atan().to_degrees()).abs() < 0.3, "psi = {psi}");
    let d = dilatancy(&x, &rise, 1e-3).unwrap();
    assert!(d.travel_m > 0.002 && d.travel_m < 0.006, "{d:?}");
    // An exactly linear rise gives its angle to rounding, whatever the window.
    let lin: Vec<f64> = x.iter().map(|t| 0.05 * t).collect();
    for w in [0.3e-3, 1e-3, 3e-3] {
        assert_rel("linear psi", dilatancy_angle_deg(&x, &lin, w).unwrap(), 0.05f64.atan().to_degrees(), 1e-9);
    }
    // A contracting bed has a negative psi_max.
    let down: Vec<f64> = x.iter().map(|t| -0.02 * t).collect();
    assert!(dilatancy_angle_deg(&x, &down, 1e-3).unwrap() < 0.0);
    assert!(matches!(dilatancy_angle_deg(&x[..3], &rise[..3], 1e-3), Err(SeriesError::TooShort { .. })));
}

#[test]
fn locus_plot_is_written_atomically() {
    let pre = StressPoint::new(2000.0, 1726.0);
    let pts = locus_points(34.7, 461.0, 2000.0);
    let e = evaluate_locus(pre, &pts, LocusFit::ShearPointsOnly, None).unwrap();
    let dir = std::env::temp_dir().join(format!("demcal-locus-svg-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("yield_locus.svg");
    write_locus_svg(&path, pre, &pts, &e).unwrap();
    let svg = std::fs::read_to_string(&path).unwrap();
    assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
    assert!(svg.contains("kPa") && svg.contains("sigma_1 = ") && svg.contains("f_c = "), "{svg}");
    assert!(svg.contains("unconfined") && svg.contains("consolidation"));
    // Two half circles and the locus (two segments).
    assert!(svg.matches("<polyline").count() >= 4);
    // Four data markers (3 shear points, 1 pre-shear) at least.
    assert!(svg.matches("<circle").count() >= 4);
    let png = std::fs::read(dir.join("yield_locus.png")).unwrap();
    assert!(png.starts_with(b"\x89PNG\r\n\x1a\n"), "a PNG beside the SVG");
    let leftovers: Vec<_> = std::fs::read_dir(&dir).unwrap().filter_map(|e| e.ok()).filter(|e| e.file_name().to_string_lossy().contains("tmp")).collect();
    assert!(leftovers.is_empty());
    // DEMCAL_KEEP_SVG=path keeps a copy to look at.
    if let Ok(keep) = std::env::var("DEMCAL_KEEP_SVG") {
        std::fs::copy(&path, keep).unwrap();
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_circle_in_tension_is_kept_with_phi_e_alone_undefined() {
    // High cohesion at a low pre-shear stress, as the thesis's design gives at gamma = 0.5 J/m^2
    // and sigma_end = 0.4 kPa: the consolidation circle through P reaches past the origin.
    let (phi, c, sp, tp) = (35.0, 300.0, 400.0, 500.0);
    let pts = locus_points(phi, c, sp);
    let pre = StressPoint::new(sp, tp);
    let (centre, radius) = tangent_circle_by_bisection(phi, c, pre);
    assert!(centre - radius < 0.0, "premise: sigma_2 = {} < 0", centre - radius);
    assert!(matches!(evaluate_locus(pre, &pts, LocusFit::ShearPointsOnly, Some(500.0)), Err(LocusError::MinorStressNotCompressive { .. })));
    let p = evaluate_locus_keeping_defined(pre, &pts, LocusFit::ShearPointsOnly, Some(500.0)).unwrap();
    let e = &p.evaluation;
    assert!(e.phi_e_deg.is_nan());
    assert_eq!(p.undefined.keys().map(String::as_str).collect::<Vec<_>>(), ["phi_e_deg"]);
    let reason = &p.undefined["phi_e_deg"];
    assert!(reason.contains("reaches into tension") && reason.contains("exceeds 1"), "{reason}");
    assert!(p.tension.is_some());
    // Everything else as the geometry gives it.
    assert_rel("phi_lin", e.phi_lin_deg, phi, 1e-12);
    assert_rel("c", e.cohesion_pa, c, 1e-12);
    assert_rel("sigma_1", e.sigma_1_pa, centre + radius, 1e-9);
    assert_rel("sigma_2", e.sigma_2_pa, centre - radius, 1e-8);
    assert_rel("f_c", e.f_c_pa, unconfined_by_bisection(phi, c), 1e-9);
    assert_rel("ff_c", e.ff_c, e.sigma_1_pa / e.f_c_pa, 1e-15);
    assert_rel("phi_sf", e.phi_sf_deg, (tp / sp).atan().to_degrees(), 1e-14);
    assert_rel("ff_rho", e.ff_rho.unwrap(), e.ff_c * 0.5, 1e-15);
    // JSON writes the undefined angle as null.
    assert!(serde_json::to_value(e).unwrap()["phi_e_deg"].is_null());
    // Where the circle is in compression both functions agree bit for bit.
    let pre = StressPoint::new(2000.0, 1700.0);
    let pts = locus_points(34.7, 461.0, 2000.0);
    let strict = evaluate_locus(pre, &pts, LocusFit::ShearPointsOnly, Some(600.0)).unwrap();
    let kept = evaluate_locus_keeping_defined(pre, &pts, LocusFit::ShearPointsOnly, Some(600.0)).unwrap();
    assert_eq!(kept.evaluation, strict);
    assert!(kept.undefined.is_empty() && kept.tension.is_none());
}

#[test]
fn phi_sf_is_the_pre_shear_point_through_the_origin() {
    // A cohesive locus: phi_sf = atan(tau_pre / sigma_pre) (contact-models.md), which is Eq. 2.1's
    // phi_crit of the same point; it lies between the locus slope phi_lin and phi_e.
    let pre = StressPoint::new(2000.0, 1400.0);
    let e = evaluate_locus(pre, &locus_points(30.0, 500.0, 2000.0), LocusFit::ShearPointsOnly, None).unwrap();
    assert_rel("phi_sf", e.phi_sf_deg, 0.7f64.atan().to_degrees(), 1e-14);
    assert_eq!(e.phi_sf_deg, steady_state_flow_angle_deg(pre));
    assert_rel("Eq. 2.1", critical_state_angle_deg(pre.tau_pa, pre.sigma_pa), e.phi_sf_deg, 1e-15);
    assert!(e.phi_sf_deg - e.phi_lin_deg > 4.0 && e.phi_e_deg - e.phi_sf_deg > 4.0, "{} {} {}", e.phi_lin_deg, e.phi_sf_deg, e.phi_e_deg);
}

#[test]
fn a_locus_without_a_mohr_circle_is_still_plotted_as_its_points_and_line() {
    // A cohesionless bed whose pre-shear point lies above the extended locus (phi_crit above
    // phi_inc): no consolidation circle exists, the figure shows the line and the points.
    let pts = locus_points(30.0, 0.0, 2000.0);
    let pre = StressPoint::new(2000.0, 2000.0 * 35f64.to_radians().tan());
    assert!(matches!(evaluate_locus(pre, &pts, LocusFit::ShearPointsOnly, None), Err(LocusError::PreShearAboveLocus { .. })));
    let line = fit_locus(pre, &pts, LocusFit::ShearPointsOnly).unwrap();
    let dir = std::env::temp_dir().join(format!("demcal-locus-line-svg-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("yield_locus.svg");
    locus_line_svg(pre, &pts, &line).write(&path).unwrap();
    let svg = std::fs::read_to_string(&path).unwrap();
    assert!(svg.contains("phi_lin = 30.0 deg") && svg.contains("no Mohr circle"), "{svg}");
    assert!(!svg.contains("sigma_1 = ") && !svg.contains("unconfined"), "no circle is drawn");
    // The locus (two segments) and four markers (3 shear points, 1 pre-shear).
    assert!(svg.matches("<polyline").count() >= 2 && svg.matches("<circle").count() >= 4);
    assert!(dir.join("yield_locus.png").exists(), "a PNG beside the SVG");
    std::fs::remove_dir_all(&dir).ok();
}
