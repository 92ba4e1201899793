//! Sequential Monte Carlo with adaptive likelihood tempering (Del Moral, Doucet and Jasra 2006;
//! the sampler GrainLearning uses for DEM calibration): the problem's box is a uniform prior,
//! its objectives `f` are standardized residuals and the likelihood is `exp(-|f|^2 / 2)`.
//! Stage by stage the tempering exponent `beta` rises from 0 to 1 by the largest step that keeps
//! the effective sample size at `ess_fraction` of the particles; the particles are reweighted,
//! resampled (systematic) and moved by random-walk Metropolis steps on the tempered posterior.
//! The product of the stages' mean incremental weights estimates the evidence
//! `Z = integral L(x) prior(x) dx` (without the likelihood's Gaussian normalization, which the
//! caller adds).

use super::{Observer, Problem, Progress, Solver};
use rand::{Rng, SeedableRng};

#[derive(Clone, Debug, PartialEq)]
pub struct Smc {
    pub particles: usize,
    pub seed: u64,
    /// The effective sample size kept at each tempering step, as a fraction of the particles.
    pub ess_fraction: f64,
    /// Metropolis moves per particle and stage.
    pub moves: usize,
    pub max_stages: usize,
}

impl Default for Smc {
    fn default() -> Self {
        Smc { particles: 2000, seed: 1, ess_fraction: 0.5, moves: 8, max_stages: 200 }
    }
}

/// The final particles (equally weighted after the last resampling) and the evidence.
#[derive(Clone, Debug, PartialEq)]
pub struct SmcResult {
    pub particles: Vec<Vec<f64>>,
    /// ln of the evidence over the prior box (objectives as standardized residuals).
    pub ln_evidence: f64,
    pub stages: usize,
    /// Metropolis acceptance rate of the last stage.
    pub acceptance: f64,
    pub evaluations: usize,
}

fn chi2<P: Problem + ?Sized>(p: &P, x: &[f64]) -> f64 {
    let f = p.evaluate(x);
    let s: f64 = f.iter().map(|v| v * v).sum();
    if s.is_finite() {
        s
    } else {
        f64::INFINITY
    }
}

/// ln(sum exp(a_i)).
fn log_sum_exp(a: &[f64]) -> f64 {
    let m = a.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if !m.is_finite() {
        return m;
    }
    m + a.iter().map(|v| (v - m).exp()).sum::<f64>().ln()
}

/// The effective sample size of log-weights.
fn ess(lw: &[f64]) -> f64 {
    let l = log_sum_exp(lw);
    let s2: f64 = lw.iter().map(|w| (2.0 * (w - l)).exp()).sum();
    1.0 / s2
}

impl Smc {
    pub fn run<P: Problem + ?Sized>(&self, problem: &P, observer: &mut dyn Observer) -> SmcResult {
        let b = problem.bounds();
        let n = self.particles.max(10);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(self.seed);
        let mut evaluations = 0usize;
        let mut x: Vec<Vec<f64>> = (0..n).map(|_| b.iter().map(|(l, h)| l + rng.gen::<f64>() * (h - l)).collect()).collect();
        let mut c: Vec<f64> = x
            .iter()
            .map(|p| {
                evaluations += 1;
                chi2(problem, p)
            })
            .collect();
        let (mut beta, mut ln_z, mut stages, mut acceptance) = (0.0f64, 0.0f64, 0usize, 1.0f64);
        while beta < 1.0 && stages < self.max_stages {
            stages += 1;
            // The largest step with ESS >= ess_fraction * n (bisection on the increment).
            let inc = |db: f64| c.iter().map(|ci| -0.5 * db * ci).collect::<Vec<f64>>();
            let target = self.ess_fraction * n as f64;
            let last = ess(&inc(1.0 - beta)) >= target;
            let db = if last {
                1.0 - beta
            } else {
                let (mut lo, mut hi) = (0.0, 1.0 - beta);
                for _ in 0..60 {
                    let mid = 0.5 * (lo + hi);
                    if ess(&inc(mid)) >= target {
                        lo = mid
                    } else {
                        hi = mid
                    }
                }
                lo.max(1e-12)
            };
            let lw = inc(db);
            ln_z += log_sum_exp(&lw) - (n as f64).ln();
            beta = if last { 1.0 } else { (beta + db).min(1.0) };
            // Systematic resampling.
            let l = log_sum_exp(&lw);
            let w: Vec<f64> = lw.iter().map(|v| (v - l).exp()).collect();
            let u0: f64 = rng.gen::<f64>() / n as f64;
            let (mut cum, mut j) = (w[0], 0usize);
            let mut idx = Vec::with_capacity(n);
            for i in 0..n {
                let u = u0 + i as f64 / n as f64;
                while u > cum && j + 1 < n {
                    j += 1;
                    cum += w[j];
                }
                idx.push(j);
            }
            x = idx.iter().map(|&k| x[k].clone()).collect();
            c = idx.iter().map(|&k| c[k]).collect();
            // Random-walk Metropolis on prior x L^beta, the step from the particles' spread.
            let dim = b.len();
            let sd: Vec<f64> = (0..dim)
                .map(|d| {
                    let m = x.iter().map(|p| p[d]).sum::<f64>() / n as f64;
                    let v = x.iter().map(|p| (p[d] - m).powi(2)).sum::<f64>() / n as f64;
                    v.sqrt().max(1e-9 * (b[d].1 - b[d].0))
                })
                .collect();
            let scale = 2.38 / (dim as f64).sqrt();
            let mut accepted = 0usize;
            for _ in 0..self.moves {
                for i in 0..n {
                    let prop: Vec<f64> = (0..dim)
                        .map(|d| {
                            // Box-Muller normal.
                            let (u1, u2): (f64, f64) = (rng.gen::<f64>().max(1e-300), rng.gen());
                            x[i][d] + scale * sd[d] * (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
                        })
                        .collect();
                    let inside = prop.iter().zip(&b).all(|(v, (l, h))| v >= l && v <= h);
                    let u: f64 = rng.gen();
                    if !inside {
                        continue;
                    }
                    evaluations += 1;
                    let cp = chi2(problem, &prop);
                    if u.ln() < -0.5 * beta * (cp - c[i]) {
                        x[i] = prop;
                        c[i] = cp;
                        accepted += 1;
                    }
                }
            }
            acceptance = accepted as f64 / (n * self.moves.max(1)) as f64;
            let best = c.iter().copied().fold(f64::INFINITY, f64::min);
            observer.observe(&Progress { solver: "smc", iteration: stages, max_iterations: Some(self.max_stages), best, front_size: n, evaluations });
        }
        SmcResult { particles: x, ln_evidence: ln_z, stages, acceptance, evaluations }
    }
}

impl Solver for Smc {
    type Output = SmcResult;
    fn name(&self) -> &'static str {
        "smc"
    }
    fn solve(&self, problem: &dyn Problem, _start: &[Vec<f64>], observer: &mut dyn Observer) -> SmcResult {
        self.run(problem, observer)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::optimize::NoObserver;

    /// f(x) = (x - m) / s on [0, 1]: the evidence is the Gaussian integral
    /// s sqrt(2 pi) (Phi((1 - m) / s) - Phi(-m / s)), the posterior N(m, s^2) truncated to the box.
    struct Gauss {
        m: f64,
        s: f64,
    }
    impl Problem for Gauss {
        fn n_var(&self) -> usize {
            1
        }
        fn n_obj(&self) -> usize {
            1
        }
        fn bounds(&self) -> Vec<(f64, f64)> {
            vec![(0.0, 1.0)]
        }
        fn evaluate(&self, x: &[f64]) -> Vec<f64> {
            vec![(x[0] - self.m) / self.s]
        }
    }

    #[test]
    fn the_evidence_and_posterior_of_a_gaussian_likelihood_are_the_analytic_ones() {
        let p = Gauss { m: 0.4, s: 0.02 };
        let r = Smc { particles: 4000, seed: 7, ..Default::default() }.run(&p, &mut NoObserver);
        // The Gaussian lies well inside the box: Z = s sqrt(2 pi) = 0.0501, ln Z = -2.993.
        let want = (p.s * std::f64::consts::TAU.sqrt()).ln();
        // SMC's evidence estimate scatters by about 1/sqrt(ESS) per stage in ln Z; 0.1 is
        // several standard errors at 4000 particles and a handful of stages.
        assert!((r.ln_evidence - want).abs() < 0.1, "ln Z {} vs {want}", r.ln_evidence);
        let xs: Vec<f64> = r.particles.iter().map(|x| x[0]).collect();
        let mean = xs.iter().sum::<f64>() / xs.len() as f64;
        let sd = (xs.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / xs.len() as f64).sqrt();
        // Mean within 4 standard errors (s / sqrt(ESS ~ 1000)), spread within 10%.
        assert!((mean - 0.4).abs() < 4.0 * 0.02 / 1000f64.sqrt(), "mean {mean}");
        assert!((sd / 0.02 - 1.0).abs() < 0.1, "sd {sd}");
        // Same seed, same bits.
        let again = Smc { particles: 4000, seed: 7, ..Default::default() }.run(&p, &mut NoObserver);
        assert_eq!(r, again);
    }
}
