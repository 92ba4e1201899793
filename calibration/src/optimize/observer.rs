//! Observers of a solver's iterations (argmin's observers): they see, never steer.

/// One iteration of a solver, as its observer sees it.
#[derive(Clone, Debug, PartialEq)]
pub struct Progress {
    /// The solver's name (`nsga2`, `nelder_mead`).
    pub solver: &'static str,
    /// 0 for the initial points, then one per iteration (NSGA-II: a generation).
    pub iteration: usize,
    /// The iteration limit, when the solver has one.
    pub max_iterations: Option<usize>,
    /// The smallest largest objective among the current points (a single-objective solver:
    /// its best cost).
    pub best: f64,
    /// Non-dominated points among the current ones (1 for a single-objective solver).
    pub front_size: usize,
    /// Evaluations of the problem so far in this run.
    pub evaluations: usize,
}

pub trait Observer {
    fn observe(&mut self, progress: &Progress);
}

/// Observes nothing.
pub struct NoObserver;

impl Observer for NoObserver {
    fn observe(&mut self, _: &Progress) {}
}

/// A closure as an observer.
pub struct FnObserver<F: FnMut(&Progress)>(pub F);

impl<F: FnMut(&Progress)> Observer for FnObserver<F> {
    fn observe(&mut self, progress: &Progress) {
        (self.0)(progress)
    }
}

/// Keeps every progress report (tests, convergence plots).
#[derive(Clone, Debug, Default)]
pub struct Recorder(pub Vec<Progress>);

impl Observer for Recorder {
    fn observe(&mut self, progress: &Progress) {
        self.0.push(progress.clone());
    }
}

impl<O: Observer + ?Sized> Observer for &mut O {
    fn observe(&mut self, progress: &Progress) {
        (**self).observe(progress)
    }
}
