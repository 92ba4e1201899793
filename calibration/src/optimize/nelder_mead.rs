//! Nelder-Mead simplex minimization of one objective within a box: a deterministic polish.

use super::{NoObserver, Observer, Problem, Progress, Solver};

/// Nelder-Mead simplex minimization within bounds (points are clamped into the box).
#[derive(Clone, Debug, PartialEq)]
pub struct NelderMead {
    pub max_iter: usize,
    /// Stop when the simplex's cost spread is below this.
    pub f_tol: f64,
    /// Stop when the simplex is smaller than this (relative to each range).
    pub x_tol: f64,
    /// Initial step as a fraction of each range.
    pub step: f64,
}

impl Default for NelderMead {
    fn default() -> Self {
        NelderMead { max_iter: 2000, f_tol: 1e-16, x_tol: 1e-10, step: 0.05 }
    }
}

/// Where Nelder-Mead ended.
#[derive(Clone, Debug, PartialEq)]
pub struct NelderMeadResult {
    pub x: Vec<f64>,
    pub cost: f64,
    pub iterations: usize,
    pub evaluations: usize,
}

impl NelderMead {
    /// Minimizes a single-objective `problem` from `x0`: (best point, its cost).
    pub fn minimize<P: Problem + ?Sized>(&self, problem: &P, x0: &[f64]) -> (Vec<f64>, f64) {
        let r = self.run_observed(problem, x0, &mut NoObserver);
        (r.x, r.cost)
    }

    fn run_observed<P: Problem + ?Sized>(&self, problem: &P, x0: &[f64], observer: &mut dyn Observer) -> NelderMeadResult {
        assert_eq!(problem.n_obj(), 1, "Nelder-Mead minimizes one objective; wrap a problem of several in `Scalarized`");
        let evaluations = std::cell::Cell::new(0usize);
        let cost = |x: &[f64]| {
            evaluations.set(evaluations.get() + 1);
            problem.evaluate(x)[0]
        };
        let b = problem.bounds();
        let n = x0.len();
        let clamp = |x: &mut Vec<f64>| {
            for (v, (l, h)) in x.iter_mut().zip(&b) {
                *v = v.clamp(*l, *h);
            }
        };
        let mut s: Vec<Vec<f64>> = vec![x0.to_vec()];
        for i in 0..n {
            let mut x = x0.to_vec();
            let r = b[i].1 - b[i].0;
            x[i] += if x[i] + self.step * r <= b[i].1 { self.step * r } else { -self.step * r };
            clamp(&mut x);
            s.push(x);
        }
        let mut f: Vec<f64> = s.iter().map(|x| cost(x)).collect();
        let mut iterations = 0;
        for it in 0..self.max_iter {
            let mut ord: Vec<usize> = (0..=n).collect();
            ord.sort_by(|&a, &bb| f[a].partial_cmp(&f[bb]).unwrap_or(std::cmp::Ordering::Equal));
            s = ord.iter().map(|&i| s[i].clone()).collect();
            f = ord.iter().map(|&i| f[i]).collect();
            observer.observe(&Progress {
                solver: "nelder_mead",
                iteration: it,
                max_iterations: Some(self.max_iter),
                best: f[0],
                front_size: 1,
                evaluations: evaluations.get(),
            });
            let size = (1..=n).map(|i| (0..n).map(|k| ((s[i][k] - s[0][k]) / (b[k].1 - b[k].0)).abs()).fold(0.0, f64::max)).fold(0.0, f64::max);
            if (f[n] - f[0]).abs() <= self.f_tol || size <= self.x_tol {
                break;
            }
            iterations = it + 1;
            let cen: Vec<f64> = (0..n).map(|k| s[..n].iter().map(|x| x[k]).sum::<f64>() / n as f64).collect();
            let at = |t: f64| {
                let mut x: Vec<f64> = (0..n).map(|k| cen[k] + t * (s[n][k] - cen[k])).collect();
                clamp(&mut x);
                x
            };
            let xr = at(-1.0);
            let fr = cost(&xr);
            if fr < f[0] {
                let xe = at(-2.0);
                let fe = cost(&xe);
                if fe < fr {
                    s[n] = xe;
                    f[n] = fe;
                } else {
                    s[n] = xr;
                    f[n] = fr;
                }
            } else if fr < f[n - 1] {
                s[n] = xr;
                f[n] = fr;
            } else {
                let (xc, fc) = if fr < f[n] {
                    let x = at(-0.5);
                    let v = cost(&x);
                    (x, v)
                } else {
                    let x = at(0.5);
                    let v = cost(&x);
                    (x, v)
                };
                if fc < f[n].min(fr) {
                    s[n] = xc;
                    f[n] = fc;
                } else {
                    for i in 1..=n {
                        for k in 0..n {
                            s[i][k] = s[0][k] + 0.5 * (s[i][k] - s[0][k]);
                        }
                        f[i] = cost(&s[i]);
                    }
                }
            }
        }
        let i = (0..=n).min_by(|&a, &bb| f[a].partial_cmp(&f[bb]).unwrap()).unwrap();
        NelderMeadResult { x: s[i].clone(), cost: f[i], iterations, evaluations: evaluations.get() }
    }
}

impl Solver for NelderMead {
    type Output = NelderMeadResult;
    fn name(&self) -> &'static str {
        "nelder_mead"
    }
    /// Starts from the first start point, or the centre of the box without one.
    fn solve(&self, problem: &dyn Problem, start: &[Vec<f64>], observer: &mut dyn Observer) -> NelderMeadResult {
        let x0 = start.first().cloned().unwrap_or_else(|| problem.bounds().iter().map(|(l, h)| 0.5 * (l + h)).collect());
        self.run_observed(problem, &x0, observer)
    }
}
#[cfg(test)]
mod tests {
    use super::*;

    struct Rosen;
    impl Problem for Rosen {
        fn n_var(&self) -> usize {
            2
        }
        fn n_obj(&self) -> usize {
            1
        }
        fn bounds(&self) -> Vec<(f64, f64)> {
            vec![(-2.0, 2.0); 2]
        }
        fn evaluate(&self, x: &[f64]) -> Vec<f64> {
            vec![(1.0 - x[0]).powi(2) + 100.0 * (x[1] - x[0] * x[0]).powi(2)]
        }
    }

    #[test]
    fn nelder_mead_minimizes_rosenbrock() {
        let (x, f) = NelderMead::default().minimize(&Rosen, &[-1.2, 1.0]);
        assert!((x[0] - 1.0).abs() < 1e-5 && (x[1] - 1.0).abs() < 1e-5 && f < 1e-10, "{x:?} {f}");
        // Through the solver trait, observed: the same point, a report per iteration.
        let mut rec = crate::optimize::Recorder::default();
        let r = NelderMead::default().solve(&Rosen, &[vec![-1.2, 1.0]], &mut rec);
        assert_eq!((r.x, r.cost), (x, f));
        assert!(r.iterations > 10 && rec.0.len() == r.iterations + 1, "{} {}", r.iterations, rec.0.len());
        assert!(rec.0.windows(2).all(|w| w[1].best <= w[0].best && w[1].evaluations > w[0].evaluations));
    }
}
