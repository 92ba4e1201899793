//! Optimization in the style of argmin, which keeps problem, solver and observer apart:
//!
//! - a [`Problem`] maps parameters in a box to an objective vector (all minimized) and knows
//!   nothing of rigs or solvers;
//! - a [`Solver`] runs on any problem from optional start points and returns its own output:
//!   [`Nsga2`] (Deb et al. 2002) the final population and its first front, [`NelderMead`] the
//!   best vertex of its simplex;
//! - an [`Observer`] sees each iteration's [`Progress`] (iteration, best value, front size,
//!   evaluations) and cannot change the run, so an observed run gives the same bits as one
//!   without.
//!
//! A Bayesian sampler fits behind the same trait: sequential Monte Carlo, for one, takes the
//! problem's box as a uniform prior and a likelihood of the objectives (relative errors over a
//! measurement uncertainty), reports each tempering stage as an iteration (best value: the
//! smallest largest objective of its particles; front size: the effective sample size) and
//! returns weighted particles as its `Output`.

mod nelder_mead;
mod nsga2;
mod observer;
mod smc;

pub use nelder_mead::NelderMead;
pub use nsga2::{non_dominated_fronts, Individual, Nsga2, Nsga2Result};
pub use observer::{FnObserver, NoObserver, Observer, Progress, Recorder};
pub use smc::{Smc, SmcResult};

use std::sync::atomic::{AtomicUsize, Ordering};

/// A multi-objective problem on a box.
pub trait Problem {
    fn n_var(&self) -> usize;
    fn n_obj(&self) -> usize;
    /// (low, high) of each variable.
    fn bounds(&self) -> Vec<(f64, f64)>;
    /// The objectives at `x` (all minimized).
    fn evaluate(&self, x: &[f64]) -> Vec<f64>;
}

impl<P: Problem + ?Sized> Problem for &P {
    fn n_var(&self) -> usize {
        (**self).n_var()
    }
    fn n_obj(&self) -> usize {
        (**self).n_obj()
    }
    fn bounds(&self) -> Vec<(f64, f64)> {
        (**self).bounds()
    }
    fn evaluate(&self, x: &[f64]) -> Vec<f64> {
        (**self).evaluate(x)
    }
}

/// A solver: runs on `problem` from `start` (points in its box a solver may begin from:
/// NSGA-II seeds its first population with them, Nelder-Mead builds its simplex on the first)
/// and reports each iteration to `observer`.
pub trait Solver {
    type Output;
    /// The solver's name in progress reports.
    fn name(&self) -> &'static str;
    fn solve(&self, problem: &dyn Problem, start: &[Vec<f64>], observer: &mut dyn Observer) -> Self::Output;
}

/// How a problem's objectives become one cost.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Scalarize {
    Max,
    Sum,
    SumOfSquares,
}

impl Scalarize {
    pub fn apply(self, f: &[f64]) -> f64 {
        match self {
            Scalarize::Max => f.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            Scalarize::Sum => f.iter().sum(),
            Scalarize::SumOfSquares => f.iter().map(|v| v * v).sum(),
        }
    }
}

/// A problem seen as a single-objective one (its one objective: the scalarized objectives).
pub struct Scalarized<'a, P: Problem + ?Sized>(pub &'a P, pub Scalarize);

impl<P: Problem + ?Sized> Problem for Scalarized<'_, P> {
    fn n_var(&self) -> usize {
        self.0.n_var()
    }
    fn n_obj(&self) -> usize {
        1
    }
    fn bounds(&self) -> Vec<(f64, f64)> {
        self.0.bounds()
    }
    fn evaluate(&self, x: &[f64]) -> Vec<f64> {
        vec![self.1.apply(&self.0.evaluate(x))]
    }
}

/// Counts evaluations of the wrapped problem.
pub struct Counted<P> {
    pub inner: P,
    count: AtomicUsize,
}

impl<P> Counted<P> {
    pub fn new(inner: P) -> Self {
        Counted { inner, count: AtomicUsize::new(0) }
    }
    pub fn count(&self) -> usize {
        self.count.load(Ordering::Relaxed)
    }
}

impl<P: Problem> Problem for Counted<P> {
    fn n_var(&self) -> usize {
        self.inner.n_var()
    }
    fn n_obj(&self) -> usize {
        self.inner.n_obj()
    }
    fn bounds(&self) -> Vec<(f64, f64)> {
        self.inner.bounds()
    }
    fn evaluate(&self, x: &[f64]) -> Vec<f64> {
        self.count.fetch_add(1, Ordering::Relaxed);
        self.inner.evaluate(x)
    }
}

/// The smallest largest objective of a set of objective vectors (infinite when empty).
pub fn best_max_objective<'a>(f: impl IntoIterator<Item = &'a [f64]>) -> f64 {
    f.into_iter().map(|f| Scalarize::Max.apply(f)).fold(f64::INFINITY, f64::min)
}
