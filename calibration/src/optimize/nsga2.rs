//! NSGA-II (Deb et al. 2002) with SBX crossover and polynomial mutation (pymoo's defaults:
//! eta_c = 15, eta_m = 20, crossover probability 0.9, mutation probability 1/n_var), seeded.

use super::{best_max_objective, Observer, Problem, Progress, Solver};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// One member of a population.
#[derive(Clone, Debug, PartialEq)]
pub struct Individual {
    pub x: Vec<f64>,
    pub f: Vec<f64>,
    pub rank: usize,
    pub crowding: f64,
}

/// NSGA-II settings.
#[derive(Clone, Debug, PartialEq)]
pub struct Nsga2 {
    pub pop_size: usize,
    pub generations: usize,
    pub eta_c: f64,
    pub eta_m: f64,
    pub p_crossover: f64,
    /// Per-variable mutation probability; `None` is 1 / n_var.
    pub p_mutation: Option<f64>,
    pub seed: u64,
    /// Stop early when a member has every objective below this.
    pub stop_below: Option<f64>,
}

impl Default for Nsga2 {
    fn default() -> Self {
        Nsga2 { pop_size: 100, generations: 200, eta_c: 15.0, eta_m: 20.0, p_crossover: 0.9, p_mutation: None, seed: 1, stop_below: None }
    }
}

/// The final population and its first front.
#[derive(Clone, Debug)]
pub struct Nsga2Result {
    pub population: Vec<Individual>,
    pub front: Vec<Individual>,
    pub generations: usize,
}

fn dominates(a: &[f64], b: &[f64]) -> bool {
    a.iter().zip(b).all(|(x, y)| x <= y) && a.iter().zip(b).any(|(x, y)| x < y)
}

/// Fast non-dominated sort: fronts as index lists.
pub fn non_dominated_fronts(f: &[Vec<f64>]) -> Vec<Vec<usize>> {
    let n = f.len();
    let mut dominated_by: Vec<Vec<usize>> = vec![vec![]; n];
    let mut count = vec![0usize; n];
    let mut fronts = vec![vec![]];
    for p in 0..n {
        for q in 0..n {
            if dominates(&f[p], &f[q]) {
                dominated_by[p].push(q);
            } else if dominates(&f[q], &f[p]) {
                count[p] += 1;
            }
        }
        if count[p] == 0 {
            fronts[0].push(p);
        }
    }
    let mut i = 0;
    while !fronts[i].is_empty() {
        let mut next = vec![];
        for &p in &fronts[i] {
            for &q in &dominated_by[p] {
                count[q] -= 1;
                if count[q] == 0 {
                    next.push(q);
                }
            }
        }
        i += 1;
        fronts.push(next);
    }
    fronts.pop();
    fronts
}

fn crowding(pop: &mut [Individual], idx: &[usize]) {
    for &i in idx {
        pop[i].crowding = 0.0;
    }
    if idx.is_empty() {
        return;
    }
    let m = pop[idx[0]].f.len();
    for k in 0..m {
        let mut s = idx.to_vec();
        s.sort_by(|&a, &b| pop[a].f[k].partial_cmp(&pop[b].f[k]).unwrap_or(std::cmp::Ordering::Equal));
        let (lo, hi) = (pop[s[0]].f[k], pop[s[s.len() - 1]].f[k]);
        pop[s[0]].crowding = f64::INFINITY;
        pop[s[s.len() - 1]].crowding = f64::INFINITY;
        if hi > lo {
            for w in 1..s.len().saturating_sub(1) {
                let d = (pop[s[w + 1]].f[k] - pop[s[w - 1]].f[k]) / (hi - lo);
                pop[s[w]].crowding += d;
            }
        }
    }
}

fn better(a: &Individual, b: &Individual) -> bool {
    a.rank < b.rank || (a.rank == b.rank && a.crowding > b.crowding)
}

/// SBX crossover of two parents on bounded variables (Deb and Agrawal 1995; pymoo's form,
/// each variable crossed with probability 0.5).
fn sbx(rng: &mut ChaCha8Rng, p1: &[f64], p2: &[f64], bounds: &[(f64, f64)], eta: f64) -> (Vec<f64>, Vec<f64>) {
    let (mut c1, mut c2) = (p1.to_vec(), p2.to_vec());
    for i in 0..p1.len() {
        let (xl, xu) = bounds[i];
        if rng.gen::<f64>() > 0.5 || (p1[i] - p2[i]).abs() < 1e-14 {
            continue;
        }
        let (y1, y2) = if p1[i] < p2[i] { (p1[i], p2[i]) } else { (p2[i], p1[i]) };
        let u: f64 = rng.gen();
        let betaq = |beta: f64| {
            let alpha = 2.0 - beta.powf(-(eta + 1.0));
            if u <= 1.0 / alpha {
                (u * alpha).powf(1.0 / (eta + 1.0))
            } else {
                (1.0 / (2.0 - u * alpha)).powf(1.0 / (eta + 1.0))
            }
        };
        let b1 = betaq(1.0 + 2.0 * (y1 - xl) / (y2 - y1));
        let b2 = betaq(1.0 + 2.0 * (xu - y2) / (y2 - y1));
        let mut a = (0.5 * ((y1 + y2) - b1 * (y2 - y1))).clamp(xl, xu);
        let mut b = (0.5 * ((y1 + y2) + b2 * (y2 - y1))).clamp(xl, xu);
        if rng.gen::<f64>() < 0.5 {
            std::mem::swap(&mut a, &mut b);
        }
        c1[i] = a;
        c2[i] = b;
    }
    (c1, c2)
}

/// Polynomial mutation (Deb and Goyal 1996), bounded form.
fn mutate(rng: &mut ChaCha8Rng, x: &mut [f64], bounds: &[(f64, f64)], eta: f64, p: f64) {
    for i in 0..x.len() {
        if rng.gen::<f64>() >= p {
            continue;
        }
        let (yl, yu) = bounds[i];
        let y = x[i];
        let (d1, d2) = ((y - yl) / (yu - yl), (yu - y) / (yu - yl));
        let r: f64 = rng.gen();
        let mp = 1.0 / (eta + 1.0);
        let dq = if r < 0.5 {
            let v = 2.0 * r + (1.0 - 2.0 * r) * (1.0 - d1).powf(eta + 1.0);
            v.powf(mp) - 1.0
        } else {
            let v = 2.0 * (1.0 - r) + 2.0 * (r - 0.5) * (1.0 - d2).powf(eta + 1.0);
            1.0 - v.powf(mp)
        };
        x[i] = (y + dq * (yu - yl)).clamp(yl, yu);
    }
}

impl Nsga2 {
    /// Runs NSGA-II on `problem`; `initial` seeds part of the first population.
    pub fn run<P: Problem + ?Sized>(&self, problem: &P, initial: &[Vec<f64>]) -> Nsga2Result {
        self.run_observed(problem, initial, &mut super::NoObserver)
    }

    fn run_observed<P: Problem + ?Sized>(&self, problem: &P, initial: &[Vec<f64>], observer: &mut dyn Observer) -> Nsga2Result {
        let bounds = problem.bounds();
        let n = problem.n_var();
        let pm = self.p_mutation.unwrap_or(1.0 / n as f64);
        let np = self.pop_size.max(4) & !1;
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        let mut pop: Vec<Individual> = (0..np)
            .map(|i| {
                let x: Vec<f64> = if i < initial.len() { initial[i].clone() } else { bounds.iter().map(|(l, h)| l + rng.gen::<f64>() * (h - l)).collect() };
                let f = problem.evaluate(&x);
                Individual { x, f, rank: 0, crowding: 0.0 }
            })
            .collect();
        let rank_all = |pop: &mut Vec<Individual>| {
            let fronts = non_dominated_fronts(&pop.iter().map(|i| i.f.clone()).collect::<Vec<_>>());
            for (r, fr) in fronts.iter().enumerate() {
                for &i in fr {
                    pop[i].rank = r;
                }
                crowding(pop, fr);
            }
            fronts
        };
        rank_all(&mut pop);
        let report = |observer: &mut dyn Observer, pop: &[Individual], gen: usize| {
            observer.observe(&Progress {
                solver: "nsga2",
                iteration: gen,
                max_iterations: Some(self.generations),
                best: best_max_objective(pop.iter().map(|i| i.f.as_slice())),
                front_size: pop.iter().filter(|i| i.rank == 0).count(),
                evaluations: np * (gen + 1),
            })
        };
        report(observer, &pop, 0);
        let mut gen = 0;
        while gen < self.generations {
            if let Some(t) = self.stop_below {
                if pop.iter().any(|i| i.f.iter().all(|v| *v < t)) {
                    break;
                }
            }
            gen += 1;
            let tournament = |rng: &mut ChaCha8Rng| {
                let (a, b) = (rng.gen_range(0..np), rng.gen_range(0..np));
                if better(&pop[a], &pop[b]) {
                    a
                } else {
                    b
                }
            };
            let mut children = Vec::with_capacity(np);
            while children.len() < np {
                let (a, b) = (tournament(&mut rng), tournament(&mut rng));
                let (mut c1, mut c2) = if rng.gen::<f64>() < self.p_crossover {
                    sbx(&mut rng, &pop[a].x, &pop[b].x, &bounds, self.eta_c)
                } else {
                    (pop[a].x.clone(), pop[b].x.clone())
                };
                mutate(&mut rng, &mut c1, &bounds, self.eta_m, pm);
                mutate(&mut rng, &mut c2, &bounds, self.eta_m, pm);
                children.push(c1);
                children.push(c2);
            }
            let mut all = pop.clone();
            for x in children {
                let f = problem.evaluate(&x);
                all.push(Individual { x, f, rank: 0, crowding: 0.0 });
            }
            let fronts = rank_all(&mut all);
            let mut next = Vec::with_capacity(np);
            for fr in fronts {
                if next.len() + fr.len() <= np {
                    next.extend(fr.iter().map(|&i| all[i].clone()));
                } else {
                    let mut fr = fr.clone();
                    fr.sort_by(|&a, &b| all[b].crowding.partial_cmp(&all[a].crowding).unwrap_or(std::cmp::Ordering::Equal));
                    next.extend(fr.iter().take(np - next.len()).map(|&i| all[i].clone()));
                    break;
                }
            }
            pop = next;
            rank_all(&mut pop);
            report(observer, &pop, gen);
        }
        let front = pop.iter().filter(|i| i.rank == 0).cloned().collect();
        Nsga2Result { population: pop, front, generations: gen }
    }
}

impl Solver for Nsga2 {
    type Output = Nsga2Result;
    fn name(&self) -> &'static str {
        "nsga2"
    }
    fn solve(&self, problem: &dyn Problem, start: &[Vec<f64>], observer: &mut dyn Observer) -> Nsga2Result {
        self.run_observed(problem, start, observer)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::optimize::{Counted, Recorder};

    /// ZDT1 with 2 variables: the Pareto front is x2 = 0, f2 = 1 - sqrt(f1).
    struct Zdt1;
    impl Problem for Zdt1 {
        fn n_var(&self) -> usize {
            2
        }
        fn n_obj(&self) -> usize {
            2
        }
        fn bounds(&self) -> Vec<(f64, f64)> {
            vec![(0.0, 1.0); 2]
        }
        fn evaluate(&self, x: &[f64]) -> Vec<f64> {
            let g = 1.0 + 9.0 * x[1];
            vec![x[0], g * (1.0 - (x[0] / g).sqrt())]
        }
    }

    #[test]
    fn nsga2_finds_the_zdt1_front_and_is_seeded() {
        let p = Counted::new(Zdt1);
        let s = Nsga2 { pop_size: 40, generations: 100, ..Default::default() };
        let r = s.run(&p, &[]);
        assert_eq!(p.count(), 40 * 101);
        assert!(r.front.len() >= 20);
        for i in &r.front {
            assert!((i.f[1] - (1.0 - i.f[0].sqrt())).abs() < 0.05, "{:?}", i.f);
        }
        let spread = r.front.iter().map(|i| i.f[0]).fold(0.0, f64::max) - r.front.iter().map(|i| i.f[0]).fold(1.0, f64::min);
        assert!(spread > 0.9, "{spread}");
        let r2 = s.run(&Zdt1, &[]);
        assert_eq!(r.population, r2.population);
        // Observed through the solver trait: the same bits, one report per generation.
        let mut rec = Recorder::default();
        let r3 = s.solve(&Zdt1, &[], &mut rec);
        assert_eq!(r.population, r3.population);
        assert_eq!(rec.0.len(), 101);
        let last = rec.0.last().unwrap();
        assert_eq!((last.solver, last.iteration, last.evaluations, last.front_size), ("nsga2", 100, 40 * 101, r.front.len()));
        let best = r.population.iter().map(|i| i.f.iter().copied().fold(f64::NEG_INFINITY, f64::max)).fold(f64::INFINITY, f64::min);
        assert_eq!(last.best, best);
    }
}
