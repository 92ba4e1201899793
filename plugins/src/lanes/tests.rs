//! Every path of the lanes kernel against the scalar pair loop, bit for bit.

use super::cbrt::{cube_roots, cube_roots_fast};
use super::*;
use crate::damping::{beta_of_restitution, Tsuji};
use crate::hertz::Hertz;
use crate::jkr::Jkr;
use crate::tangential::Mindlin;
use demcal_core::contact::batch::{ForceSums, PeriodicImages};
use demcal_core::contact::PartSpec;
use demcal_core::domain::Domain;
use demcal_core::params::Params;
use rand::{Rng, SeedableRng};
use std::f64::consts::PI;

const STRIDE: usize = 5;

/// A random bed: overlapping, sliding and separated pairs, fixed particles, pairs across the
/// periodic boundary, one pair with an unwrapped position, pairs spread over the tensile
/// range of JKR (down to beyond its cut-off), bonded and unbonded, stale history on pairs out
/// of reach and history slots the law does not own.
struct Case {
    points: Vec<PairPoint>,
    bodies: Vec<PairBody>,
    pairs: Vec<[u32; 2]>,
    history: Vec<f64>,
    images: PeriodicImages,
    properties: PairProperties,
}

fn case(seed: u64, tensile_range: f64) -> Case {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let l = 0.006;
    let domain = Domain::new(Vec3::zeros(), Vec3::new(l, l, l), [true, true, false]);
    let n = 120;
    let mut points: Vec<PairPoint> = (0..n)
        .map(|_| PairPoint { position: Vec3::new(rng.gen::<f64>() * l, rng.gen::<f64>() * l, rng.gen::<f64>() * l), radius: 5e-4 + 2e-4 * rng.gen::<f64>() })
        .collect();
    // Two coincident centres, and one position outside the box (the scalar minimum image's
    // fallback).
    points[1].position = points[0].position;
    points[2].position.x += 2.0 * l;
    // Pairs (k, k + 1) at gaps from touching to twice the tensile range.
    for k in (20..60).step_by(2) {
        let gap = tensile_range * 2.0 * rng.gen::<f64>() - 0.2 * tensile_range;
        let dir = Vec3::new(rng.gen::<f64>() - 0.5, rng.gen::<f64>() - 0.5, rng.gen::<f64>() - 0.5).normalize();
        points[k + 1].position = points[k].position + dir * (points[k].radius + points[k + 1].radius + gap);
    }
    let v = |rng: &mut rand_chacha::ChaCha8Rng, s: f64| Vec3::new(rng.gen::<f64>() - 0.5, rng.gen::<f64>() - 0.5, rng.gen::<f64>() - 0.5) * s;
    let bodies: Vec<PairBody> = (0..n)
        .map(|k| PairBody {
            velocity: v(&mut rng, 1.0),
            radius: points[k].radius,
            angular_velocity: v(&mut rng, 100.0),
            mass: if k % 17 == 3 { f64::INFINITY } else { 1000.0 * 4.0 / 3.0 * std::f64::consts::PI * points[k].radius.powi(3) },
        })
        .collect();
    let images = PeriodicImages::new(&domain);
    let mut pairs = Vec::new();
    for i in 0..n {
        for j in i + 1..n {
            let d = images.minimum_image(points[i].position - points[j].position);
            if d.norm() < points[i].radius + points[j].radius + 4e-4 || (i == 2 && j < 12) {
                pairs.push(if rng.gen::<bool>() { [i as u32, j as u32] } else { [j as u32, i as u32] });
            }
        }
    }
    let history: Vec<f64> = (0..pairs.len() * STRIDE)
        .map(|k| match (k % STRIDE == 0, rng.gen::<f64>() < 0.6) {
            (true, bonded) => bonded as u8 as f64,
            (false, true) => (rng.gen::<f64>() - 0.5) * 2e-5,
            (false, false) => 0.0,
        })
        .collect();
    let restitution = 0.5;
    let properties = PairProperties {
        e_star: 1e7,
        g_star: 4e6,
        restitution,
        sliding_friction: 0.3,
        rolling_friction: 0.0,
        derived: [0.0, beta_of_restitution(restitution), 0.0, 0.0],
    };
    Case { points, bodies, pairs, history, images, properties }
}

struct Outcome {
    history: Vec<u64>,
    outputs: Vec<ContactOutput>,
    active: Vec<bool>,
    sums: Vec<Vec3>,
    /// Pairs the clearances let the path skip untested.
    skipped: usize,
}

/// With `hint`, the engine vouches that the pairs flagged inactive have zero history (the
/// flags are set so: every pair with history, and a third of the others).
/// Without `record`, no outputs are passed (they keep their initial values).
fn run(c: &Case, gap_bound: f64, (summing, hint, record): (bool, bool, bool), evaluate: impl Fn(&PairBatch<'_>, &mut PairResults<'_>)) -> Outcome {
    let active: Vec<bool> = (0..c.pairs.len()).map(|k| k % 3 == 0 || c.history[k * STRIDE..(k + 1) * STRIDE].iter().any(|x| *x != 0.0)).collect();
    run_from(c, gap_bound, (&c.history, &active), (summing, hint, record), None, evaluate)
}

/// [`run`] from the history and contact flags `state`, with `clearances` (values, moved,
/// skipping) where given: the values are updated in place.
fn run_from(
    c: &Case,
    gap_bound: f64,
    state: (&[f64], &[bool]),
    (summing, hint, record): (bool, bool, bool),
    clearances: Option<(&mut [f32], &[f32], bool)>,
    evaluate: impl Fn(&PairBatch<'_>, &mut PairResults<'_>),
) -> Outcome {
    let n = c.pairs.len();
    let mut history = state.0.to_vec();
    let mut active = state.1.to_vec();
    let mut outputs = vec![ContactOutput { normal_force: 7.0, ..Default::default() }; n];
    let (mut force, mut torque) = (vec![Vec3::new(0.0, 0.0, -1e-5); c.bodies.len()], vec![Vec3::zeros(); c.bodies.len()]);
    let batch = PairBatch { points: &c.points, bodies: &c.bodies, pairs: &c.pairs, images: &c.images, gap_bound, properties: &c.properties, dt: 1e-6 };
    let mut results = PairResults {
        history: &mut history,
        stride: STRIDE,
        outputs: record.then_some(&mut outputs[..]),
        active: &mut active,
        inactive_history_is_zero: hint,
        sums: summing.then(|| ForceSums::new(&mut force, &mut torque)),
        clearances: clearances.map(|(values, moved, skipping)| PairClearances { values, moved, skipping, skipped: 0 }),
    };
    evaluate(&batch, &mut results);
    let skipped = results.clearances.as_ref().map_or(0, |c| c.skipped);
    force.extend(torque);
    Outcome { history: history.iter().map(|x| x.to_bits()).collect(), outputs, active, sums: force, skipped }
}

fn spec(normal: &str) -> ContactSpec {
    let spec = |name: &str| PartSpec { name: name.into(), params: Params::default() };
    ContactSpec { normal: spec(normal), damping: spec("tsuji"), tangential: spec("mindlin"), rolling: None }
}

/// Every path of the lanes kernel against the scalar pair loop, bit for bit.
fn check<N: LaneNormal>(law: &LanesLaw<N, Tsuji, Mindlin>, label: &str) {
    let r_max = 7e-4;
    let gap_bound = law.max_gap(&case(0, 0.0).properties, 0.5 * r_max);
    for seed in 0..4 {
        let c = case(seed, if gap_bound > 0.0 { gap_bound } else { 2e-6 });
        for (summing, hint, record) in [(true, true, true), (true, false, true), (true, true, false), (false, true, true), (false, false, true)] {
            let flags = (summing, hint, record);
            let reference = run(&c, gap_bound, flags, |b, r| evaluate_pairs_with(&law.scalar, b, r));
            let contacts = reference.active.iter().filter(|a| **a).count();
            assert!(contacts > 4 * LANES && contacts < c.pairs.len() - 20, "{label}, seed {seed}: {contacts} of {} pairs in contact", c.pairs.len());
            // Both branches of the Coulomb limit are taken: |F_t| at mu |F_n + 2 F_po| and below it.
            let (mut sliding, mut sticking, mut tensile) = (0, 0, 0);
            for (k, pair) in c.pairs.iter().enumerate().filter(|(k, _)| reference.active[*k] && record) {
                let (pi, pj) = (&c.points[pair[0] as usize], &c.points[pair[1] as usize]);
                let d = c.images.minimum_image(pi.position - pj.position);
                tensile += (d.norm() > pi.radius + pj.radius) as usize;
                let o = &reference.outputs[k];
                let f_t = o.force_i - d.normalize() * o.normal_force;
                let pull_off = if gap_bound > 0.0 { 3.0 * PI * 0.05 * pi.radius * pj.radius / (pi.radius + pj.radius) } else { 0.0 };
                if f_t.norm() > 0.999 * c.properties.sliding_friction * (o.normal_force + 2.0 * pull_off).abs() {
                    sliding += 1;
                } else {
                    sticking += 1;
                }
            }
            assert!(!record || (sliding > LANES && sticking > LANES), "{label}, seed {seed}: {sliding} sliding, {sticking} sticking");
            if gap_bound > 0.0 && record {
                assert!(tensile > 2, "{label}, seed {seed}: {tensile} pairs in contact at a gap");
            }
            for (name, path) in lanes_paths(law) {
                let got = run(&c, gap_bound, flags, path);
                let at = format!("{label}, seed {seed}, {name}, summing {summing}, hint {hint}, record {record}");
                assert_same_outcome(&got, &reference, flags, &at);
            }
        }
    }
}

type PairLoop<'a> = Box<dyn Fn(&PairBatch<'_>, &mut PairResults<'_>) + 'a>;

/// The lanes kernel's pair loops this CPU runs: portable, and AVX2 and AVX-512 where it has them.
fn lanes_paths<N: LaneNormal>(law: &LanesLaw<N, Tsuji, Mindlin>) -> Vec<(&'static str, PairLoop<'_>)> {
    let mut paths: Vec<(&str, PairLoop<'_>)> =
        vec![("portable", Box::new(|b: &PairBatch<'_>, r: &mut PairResults<'_>| pair_loop::<false, false, N, Tsuji, Mindlin>(&law.scalar, b, r)))];
    #[cfg(target_arch = "x86_64")]
    if widest_simd_path() != SimdPath::Portable {
        paths.push(("avx2", Box::new(|b: &PairBatch<'_>, r: &mut PairResults<'_>| unsafe { pair_loop_avx2(&law.scalar, b, r) })));
    }
    #[cfg(target_arch = "x86_64")]
    if widest_simd_path() == SimdPath::Avx512 {
        paths.push(("avx512", Box::new(|b: &PairBatch<'_>, r: &mut PairResults<'_>| unsafe { pair_loop_avx512(&law.scalar, b, r) })));
    }
    paths
}

/// The same history, contact flags, sums and outputs, to the bit.
fn assert_same_outcome(got: &Outcome, reference: &Outcome, (summing, _, record): (bool, bool, bool), at: &str) {
    let first = got.history.iter().zip(&reference.history).position(|(a, b)| a != b);
    assert_eq!(first, None, "{at}: history slot {first:?} differs");
    assert_eq!(got.active, reference.active, "{at}: contacts");
    if summing {
        let bits = |v: &[Vec3]| v.iter().flat_map(|x| x.iter().map(|y| y.to_bits()).collect::<Vec<_>>()).collect::<Vec<_>>();
        let first = bits(&got.sums).iter().zip(&bits(&reference.sums)).position(|(a, b)| a != b);
        assert_eq!(first, None, "{at}: force and torque sums differ at component {first:?}");
    }
    // Bits, as a pair of two fixed spheres has infinite and NaN components.
    let bits = |o: &ContactOutput| [o.force_i, o.torque_i, o.torque_j, Vec3::new(o.normal_force, 0.0, 0.0)].map(|v| v.map(f64::to_bits));
    for k in 0..got.outputs.len() {
        if !record {
            assert_eq!(got.outputs[k].normal_force, 7.0, "{at}: output of pair {k} written");
        } else if reference.active[k] {
            assert_eq!(bits(&got.outputs[k]), bits(&reference.outputs[k]), "{at}: output of pair {k}");
        }
    }
}

/// Every pair with a positive clearance is out of reach by at least four times the square root
/// of it (`PairClearances::bound` errs low).
fn assert_clearances_hold(c: &Case, gap_bound: f64, values: &[f32], at: &str) {
    for (k, pair) in c.pairs.iter().enumerate().filter(|(k, _)| values[*k] > 0.0) {
        let (pi, pj) = (&c.points[pair[0] as usize], &c.points[pair[1] as usize]);
        let dist = c.images.minimum_image(pi.position - pj.position).norm();
        let clearance = dist - (pi.radius + pj.radius + gap_bound);
        assert!(
            clearance > 0.0 && (0.25 * clearance).powi(2) >= values[k] as f64,
            "{at}: pair {k} at clearance {clearance:e} m holds the bound {:e}",
            values[k]
        );
    }
}

/// The pair-level skin: every path writes clearances that hold, and, given clearances and
/// displacements that hold, skips some pairs untested and gives the bits of the scalar loop
/// that tests them all.
fn check_clearances<N: LaneNormal>(law: &LanesLaw<N, Tsuji, Mindlin>, label: &str) {
    let r_max = 7e-4;
    let gap_bound = law.max_gap(&case(0, 0.0).properties, 0.5 * r_max);
    for seed in 0..4 {
        let c = case(seed, if gap_bound > 0.0 { gap_bound } else { 2e-6 });
        let (n, n_points) = (c.pairs.len(), c.points.len());
        // A first evaluation from stale history, as after a rebuild: every pair tested.
        let active: Vec<bool> = (0..n).map(|k| k % 3 == 0).collect();
        let no_moves = vec![0.0f32; n_points];
        let mut values = vec![f32::NEG_INFINITY; n];
        let first = run_from(&c, gap_bound, (&c.history, &active), (true, false, true), Some((&mut values, &no_moves, false)), |b, r| {
            evaluate_pairs_with(&law.scalar, b, r)
        });
        assert_clearances_hold(&c, gap_bound, &values, &format!("{label}, seed {seed}, scalar"));
        let history: Vec<f64> = first.history.iter().map(|x| f64::from_bits(*x)).collect();
        // Displacements since the build that the particles (which stay put) are within, from
        // none to more than most clearances; and none at all, where every positive clearance skips.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(100 + seed);
        let random_moves: Vec<f32> = (0..n_points).map(|_| (rng.gen::<f32>() * 1e-4).powi(2)).collect();
        for (moves, moved) in [("random moves", &random_moves), ("no moves", &no_moves)] {
            let skips: Vec<bool> = c.pairs.iter().zip(&values).map(|(p, v)| *v > moved[p[0] as usize] && *v > moved[p[1] as usize]).collect();
            let skippable = skips.iter().filter(|s| **s).count();
            if moves == "random moves" {
                assert!(skippable > 20 && skippable < n - 20, "{label}, seed {seed}: {skippable} of {n} pairs known out of reach");
            }
            assert!(moves == "random moves" || skippable > 20, "{label}, seed {seed}: {skippable} pairs to skip without moves");
            for flags in [(true, true, true), (true, true, false), (false, true, true)] {
                let reference = run_from(&c, gap_bound, (&history, &first.active), flags, None, |b, r| evaluate_pairs_with(&law.scalar, b, r));
                let mut paths = lanes_paths(law);
                paths.push(("scalar", Box::new(|b: &PairBatch<'_>, r: &mut PairResults<'_>| evaluate_pairs_with(&law.scalar, b, r))));
                for (name, path) in paths {
                    // The pairs not known to be out of reach start unknown: each must be tested and
                    // its value written again (the particles stay put, so to the same bits).
                    let mut renewed: Vec<f32> = skips.iter().zip(&values).map(|(s, v)| if *s { *v } else { f32::NAN }).collect();
                    let got = run_from(&c, gap_bound, (&history, &first.active), flags, Some((&mut renewed, moved, true)), path);
                    let at = format!("{label}, seed {seed}, {name}, flags {flags:?}, skipping, {moves}");
                    assert_same_outcome(&got, &reference, flags, &at);
                    assert_clearances_hold(&c, gap_bound, &renewed, &at);
                    // A positive value to the bit, or one f32 step above it where the path rounds
                    // down directly (AVX-512; `PairClearances::bound` rounds to nearest, then
                    // steps down); a pair in reach to a negative one.
                    let same = |a: f32, b: f32| {
                        if b > 0.0 {
                            a.to_bits() == b.to_bits() || (name == "avx512" && a.to_bits() == b.to_bits() + 1)
                        } else {
                            a < 0.0 && b < 0.0
                        }
                    };
                    let first_differs = (0..n).find(|&k| !same(renewed[k], values[k]));
                    assert_eq!(
                        first_differs,
                        None,
                        "{at}: value of pair {first_differs:?} not renewed to its test's ({:?} against {:?})",
                        first_differs.map(|k| renewed[k]),
                        first_differs.map(|k| values[k])
                    );
                    // The skipping itself: all the clearances allow, on every path.
                    assert_eq!(got.skipped, skippable, "{at}: pairs skipped of {skippable} skippable");
                }
            }
        }
    }
}

#[test]
fn lanes_skip_pairs_their_clearances_place_out_of_reach_and_give_the_same_bits() {
    check_clearances(&LanesLaw::new(&spec("hertz"), Hertz, Tsuji, Mindlin).unwrap(), "hertz");
    check_clearances(&LanesLaw::new(&spec("jkr"), Jkr { gamma: 0.05, hysteretic: true }, Tsuji, Mindlin).unwrap(), "jkr");
}

#[test]
fn hertz_lanes_give_the_scalar_kernel_bit_for_bit() {
    check(&LanesLaw::new(&spec("hertz"), Hertz, Tsuji, Mindlin).unwrap(), "hertz");
}

#[test]
fn jkr_lanes_give_the_scalar_kernel_bit_for_bit() {
    for hysteretic in [true, false] {
        check(&LanesLaw::new(&spec("jkr"), Jkr { gamma: 0.05, hysteretic }, Tsuji, Mindlin).unwrap(), &format!("jkr, hysteretic {hysteretic}"));
    }
}

/// The identity the JKR lanes use for the Newton start: `cbrt(2 x) = 2 cbrt(x / 4)` with
/// `x = c R*` (a correctly rounded cube root commutes with scaling by 8).
#[test]
fn one_cube_root_gives_both() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    for _ in 0..200_000 {
        let c = 10f64.powf(-6.0 + 4.0 * rng.gen::<f64>());
        let r_star = 10f64.powf(-7.0 + 6.0 * rng.gen::<f64>());
        let cr = c * r_star;
        assert_eq!((2.0 * cr).cbrt().to_bits(), (2.0 * (0.25 * c * r_star).cbrt()).to_bits(), "c {c:e}, R* {r_star:e}");
    }
}
/// The lanes' cube root against `f64::cbrt`, bit for bit, over the whole range (and the
/// special values that take the scalar path).
#[test]
fn lane_cube_roots_are_those_of_f64_cbrt() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
    let specials = [0.0, -0.0, f64::MIN_POSITIVE, 1e-310, -1e-320, 1.0, -1.0, 8.0, 27.0, f64::MAX, f64::INFINITY, f64::NEG_INFINITY, f64::NAN, 1e-200, -3.5];
    let mut x = Lanes::ZERO;
    let mut fast = 0;
    for k in 0..400_000 {
        for l in 0..LANES {
            x[l] = if k < 2 { specials[(k * LANES + l) % specials.len()] } else { f64::from_bits(rng.gen::<u64>()) };
            if k % 2 == 0 && k >= 2 {
                // Mostly the magnitudes the JKR law meets.
                x[l] = 10f64.powf(-12.0 + 6.0 * rng.gen::<f64>());
            }
        }
        let got = cube_roots(&x);
        fast += cube_roots_fast(&x).1.iter().filter(|s| !**s).count();
        for l in 0..LANES {
            let want = x[l].cbrt();
            assert!(got[l].to_bits() == want.to_bits() || (got[l].is_nan() && want.is_nan()), "cbrt({:e}) = {:e}, lanes {:e}", x[l], want, got[l]);
        }
    }
    // The fast path decides nearly every lane (the test would hold trivially otherwise).
    assert!(fast as f64 > 0.99 * (400_000 * LANES) as f64, "{fast} lanes on the fast path");
}

/// Contacts given by their kinematics, as the engine's wall contacts are: every path of
/// `evaluate_many` against the scalar law contact by contact, bit for bit, over overlaps from
/// beyond JKR's cut-off to compression, bonded and unbonded, with zero, tangent and tilted
/// springs, a fixed particle (infinite mass), a run not a multiple of the lanes, and a contact
/// of another time step (the rest of the run through the scalar law).
fn check_kinematics<N: LaneNormal>(law: &LanesLaw<N, Tsuji, Mindlin>, label: &str) {
    let p = case(0, 0.0).properties;
    let reach = law.max_gap(&p, 6e-4).max(2e-6);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let unit = |rng: &mut rand_chacha::ChaCha8Rng| Vec3::new(rng.gen::<f64>() - 0.5, rng.gen::<f64>() - 0.5, rng.gen::<f64>() - 0.5).normalize();
    for (run, count) in [(0, 203), (1, 64), (2, 5)] {
        let kins: Vec<ContactKinematics> = (0..count)
            .map(|c| {
                let r = 5e-4 + 2e-4 * rng.gen::<f64>();
                let overlap = reach * (3.0 * rng.gen::<f64>() - 2.0) + if c % 4 == 0 { 2e-5 * rng.gen::<f64>() } else { 0.0 };
                let m = if c % 13 == 5 { f64::INFINITY } else { 1000.0 * 4.0 / 3.0 * PI * r.powi(3) };
                let normal = unit(&mut rng);
                let v = Vec3::new(rng.gen::<f64>() - 0.5, rng.gen::<f64>() - 0.5, rng.gen::<f64>() - 0.5);
                let omega = unit(&mut rng) * 100.0 * rng.gen::<f64>();
                let lever_i = (r - overlap).max(0.0);
                ContactKinematics {
                    normal,
                    overlap,
                    r_star: r,
                    m_star: m,
                    radius_i: r,
                    radius_j: f64::INFINITY,
                    lever_i,
                    lever_j: f64::INFINITY,
                    v_n: v.dot(&normal),
                    v_t: v - normal * v.dot(&normal) - (omega * lever_i).cross(&normal),
                    omega_i: omega,
                    omega_j: Vec3::zeros(),
                    mass_i: m,
                    mass_j: f64::INFINITY,
                    dt: if run == 0 && c == 150 { 2e-6 } else { 1e-6 },
                }
            })
            .collect();
        let history: Vec<f64> = (0..count * STRIDE)
            .map(|k| match (k % STRIDE, rng.gen::<f64>()) {
                (0, u) => (u < 0.6) as u8 as f64,
                (_, u) if u < 0.3 => 0.0,
                _ => (rng.gen::<f64>() - 0.5) * 2e-5,
            })
            .collect();
        let (mut want_h, mut want) = (history.clone(), vec![None; count]);
        for c in 0..count {
            want[c] = law.scalar.evaluate(&kins[c], &p, &mut want_h[c * STRIDE..(c + 1) * STRIDE]);
        }
        type ManyLoop<'a> = Box<dyn Fn(&mut [f64], &mut [Option<ContactOutput>]) + 'a>;
        let mut paths: Vec<(&str, ManyLoop<'_>)> = vec![
            ("portable", Box::new(|h: &mut [f64], o: &mut [Option<ContactOutput>]| kinematics_loop(&law.scalar, &kins, &p, h, STRIDE, o))),
            ("default", Box::new(|h: &mut [f64], o: &mut [Option<ContactOutput>]| law.evaluate_many(&kins, &p, h, STRIDE, o))),
        ];
        #[cfg(target_arch = "x86_64")]
        if widest_simd_path() != SimdPath::Portable {
            paths.push((
                "avx2",
                Box::new(|h: &mut [f64], o: &mut [Option<ContactOutput>]| unsafe { kinematics_loop_avx2(&law.scalar, &kins, &p, h, STRIDE, o) }),
            ));
        }
        #[cfg(target_arch = "x86_64")]
        if widest_simd_path() == SimdPath::Avx512 {
            paths.push((
                "avx512",
                Box::new(|h: &mut [f64], o: &mut [Option<ContactOutput>]| unsafe { kinematics_loop_avx512(&law.scalar, &kins, &p, h, STRIDE, o) }),
            ));
        }
        let bits = |o: &Option<ContactOutput>| o.map(|o| [o.force_i, o.torque_i, o.torque_j, Vec3::new(o.normal_force, 0.0, 0.0)].map(|v| v.map(f64::to_bits)));
        assert!(want.iter().filter(|o| o.is_some()).count() > count / 4 && want.iter().any(|o| o.is_none()), "{label}: contacts in and out of contact");
        for (name, path) in paths {
            let (mut h, mut out) = (history.clone(), vec![Some(ContactOutput::default()); count]);
            path(&mut h, &mut out);
            let at = format!("{label}, run {run}, {name}");
            let first = h.iter().zip(&want_h).position(|(a, b)| a.to_bits() != b.to_bits());
            assert_eq!(first, None, "{at}: history slot {first:?} differs");
            let first = (0..count).find(|&c| bits(&out[c]) != bits(&want[c]));
            assert_eq!(first, None, "{at}: output of contact {first:?} differs");
        }
    }
}

#[test]
fn lanes_give_the_scalar_law_bit_for_bit_on_contacts_given_by_their_kinematics() {
    check_kinematics(&LanesLaw::new(&spec("hertz"), Hertz, Tsuji, Mindlin).unwrap(), "hertz");
    for hysteretic in [true, false] {
        check_kinematics(&LanesLaw::new(&spec("jkr"), Jkr { gamma: 0.05, hysteretic }, Tsuji, Mindlin).unwrap(), &format!("jkr, hysteretic {hysteretic}"));
    }
}
