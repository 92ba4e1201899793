//! Power and size of the term selection on the thesis's 36-run design (Table 5.4): 200 seeded
//! data sets with planted effects of mu, gamma_star and their interaction plus Gaussian noise.
//! The planted terms must be selected in >= 95% of the data sets, each null term in 2-9%
//! (its expected rate is the 5% level of the partial F test).

use demcal_calibration::design::{full_factorial, Factor};
use demcal_calibration::factorial::{anova, AnovaOptions, Dataset};
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};
use std::collections::BTreeMap;

const PLANTED: [&str; 3] = ["mu", "gamma_star", "gamma_star*mu"];

fn design() -> (Vec<String>, Vec<Vec<f64>>) {
    let d = full_factorial(&[
        Factor::with_levels("psd", &[0.07, 0.13]),
        Factor::with_levels("sigma_star", &[0.70e-4, 3.47e-4, 6.94e-4]),
        Factor::with_levels("gamma_star", &[8.68e-7, 4.34e-6, 4.34e-5]),
        Factor::with_levels("mu", &[0.3, 0.5]),
    ])
    .unwrap();
    (d.factor_names(), d.cases.iter().map(|c| c.values.clone()).collect())
}

fn selection_rates(holm: bool, seed: u64) -> (BTreeMap<String, usize>, usize, usize) {
    let (factors, rows) = design();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let noise = Normal::new(0.0, 1.0).unwrap();
    let mut counts: BTreeMap<String, usize> = BTreeMap::new();
    let mut any_null = 0;
    let n_sets = 200;
    for _ in 0..n_sets {
        // Coded levels: mu -1/+1, gamma_star linear -1/0/+1 (by rank).
        let y: Vec<f64> = rows
            .iter()
            .map(|r| {
                let m = if r[3] > 0.4 { 1.0 } else { -1.0 };
                let g = if r[2] < 1e-6 {
                    -1.0
                } else if r[2] < 1e-5 {
                    0.0
                } else {
                    1.0
                };
                10.0 + 1.5 * m + 1.5 * g + 1.5 * m * g + noise.sample(&mut rng)
            })
            .collect();
        let data = Dataset { factors: factors.clone(), rows: rows.clone(), responses: [("y".to_string(), y)].into() };
        let a = anova(&data, "y", &AnovaOptions { alpha: 0.05, holm, interactions: true }).unwrap();
        assert_eq!(a.df_resid, 16);
        for t in &a.terms {
            *counts.entry(t.name.clone()).or_default() += usize::from(t.significant);
        }
        any_null += usize::from(a.terms.iter().any(|t| t.significant && !PLANTED.contains(&t.name.as_str())));
    }
    (counts, n_sets, any_null)
}

#[test]
fn planted_terms_are_found_and_null_terms_keep_their_size() {
    let (counts, n, _) = selection_rates(false, 20240601);
    let planted = PLANTED;
    let mut report = String::new();
    for (term, c) in &counts {
        let rate = *c as f64 / n as f64;
        report += &format!("{term}: {:.1}%\n", 100.0 * rate);
    }
    eprintln!("{report}");
    assert_eq!(counts.len(), 10, "{report}");
    for (term, c) in &counts {
        let rate = *c as f64 / n as f64;
        if planted.contains(&term.as_str()) {
            assert!(rate >= 0.95, "planted term {term} selected in only {:.1}%\n{report}", 100.0 * rate);
        } else {
            assert!((0.02..=0.09).contains(&rate), "null term {term} selected in {:.1}%\n{report}", 100.0 * rate);
        }
    }
}

#[test]
fn holm_controls_the_family_wise_error() {
    let (_, n, plain) = selection_rates(false, 7);
    let (holm, _, with_holm) = selection_rates(true, 7);
    eprintln!("data sets with a false selection: {plain} plain, {with_holm} with Holm (of {n})");
    // 7 null terms at 5% each: about 30% of the data sets hold a false selection without a
    // correction; Holm keeps the family-wise rate near 5%.
    assert!(plain as f64 / n as f64 > 0.15, "{plain}");
    assert!((with_holm as f64) / (n as f64) <= 0.08, "{with_holm}");
    assert!(PLANTED.iter().all(|t| holm[*t] as f64 / n as f64 >= 0.95), "{holm:?}");
}
