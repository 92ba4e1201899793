//! The Hanson flowability-index search (Flodex operation manual; USP <1174>), as pure logic over a
//! pass/fail oracle so it can be tested on scripted sequences without any DEM.
//!
//! The rule, as implemented:
//! - disks are sorted by diameter; the search starts at the start disk (16 mm);
//! - after a pass, go to the next smaller disk; after a failure, to the next larger one;
//! - a disk whose next smaller disk failed on its latest attempt (or the smallest disk, which has
//!   none) is retested in place after a pass until it has `confirmations` (3) consecutive passes:
//!   it is then the flowability index (the smallest diameter with three consecutive passes).
//!   Consecutive means attempts at that disk with no failure at that disk in between, so a pass on
//!   the way down counts toward the three;
//! - a pass at the smallest disk reports that disk (once confirmed as above, since the search
//!   cannot go smaller);
//! - a failure at the largest disk ends the search: the index is "above the largest disk";
//! - every attempt is a new random fill (the oracle's job; it gets the attempt number);
//! - at most `max_runs` attempts; then the search is undecided.

use serde::Serialize;

/// Hanson's disks, in mm: 4 to 10 by 1, then 12 to 34 by 2 (19 disks).
pub const HANSON_DISKS_MM: [f64; 19] = [4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0, 12.0, 14.0, 16.0, 18.0, 20.0, 22.0, 24.0, 26.0, 28.0, 30.0, 32.0, 34.0];
/// The start disk of the procedure (mm).
pub const HANSON_START_MM: f64 = 16.0;

/// The index search's disks (mm) of a Flodex config table: its `index.disks_mm`, else
/// [`HANSON_DISKS_MM`].
pub fn index_disks_mm(config: &toml::Table) -> Vec<f64> {
    config
        .get("index")
        .and_then(|i| i.get("disks_mm"))
        .and_then(|v| v.as_array())
        .map(|a| a.iter().filter_map(|x| x.as_float().or_else(|| x.as_integer().map(|i| i as f64))).collect())
        .unwrap_or_else(|| HANSON_DISKS_MM.to_vec())
}

/// One attempt of the search.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Attempt {
    /// Index into the disk list.
    pub disk: usize,
    pub diameter: f64,
    pub pass: bool,
}

/// How the search ended.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum IndexOutcome {
    /// The flowability index: the smallest disk with the required consecutive passes.
    Index { disk: usize, diameter: f64 },
    /// A failure at the largest disk ("above 34 mm").
    AboveLargest { largest: f64 },
    /// `max_runs` attempts without a decision.
    Undecided,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SearchResult {
    pub outcome: IndexOutcome,
    pub attempts: Vec<Attempt>,
}

impl SearchResult {
    /// The index diameter, `None` above the largest disk or undecided.
    pub fn index(&self) -> Option<f64> {
        match self.outcome {
            IndexOutcome::Index { diameter, .. } => Some(diameter),
            _ => None,
        }
    }
}

/// The search rule's settings.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SearchRule {
    pub confirmations: usize,
    pub max_runs: usize,
}

impl Default for SearchRule {
    fn default() -> Self {
        SearchRule { confirmations: 3, max_runs: 60 }
    }
}

/// The disk of `disks` (sorted ascending) nearest to `start`.
pub fn nearest_disk(disks: &[f64], start: f64) -> usize {
    (0..disks.len()).min_by(|&a, &b| (disks[a] - start).abs().total_cmp(&(disks[b] - start).abs())).unwrap_or(0)
}

/// Runs the search over `disks` (ascending, at least one) from disk `start`. `oracle(disk, attempt)`
/// runs one test (attempt counts from 0 over the whole search) and says whether it passed; an
/// error from it ends the search with that error.
pub fn hanson_search<E>(disks: &[f64], start: usize, rule: &SearchRule, mut oracle: impl FnMut(usize, usize) -> Result<bool, E>) -> Result<SearchResult, E> {
    assert!(!disks.is_empty() && start < disks.len(), "hanson_search needs disks and a start disk among them");
    assert!(disks.windows(2).all(|w| w[0] < w[1]), "hanson_search needs disks sorted ascending");
    let n = disks.len();
    let mut streak = vec![0usize; n];
    let mut last: Vec<Option<bool>> = vec![None; n];
    let mut attempts = Vec::new();
    let mut i = start;
    for run in 0..rule.max_runs {
        let pass = oracle(i, run)?;
        attempts.push(Attempt { disk: i, diameter: disks[i], pass });
        last[i] = Some(pass);
        if pass {
            streak[i] += 1;
            let floor = i == 0 || last[i - 1] == Some(false);
            if floor {
                if streak[i] >= rule.confirmations.max(1) {
                    return Ok(SearchResult { outcome: IndexOutcome::Index { disk: i, diameter: disks[i] }, attempts });
                }
            } else {
                i -= 1;
            }
        } else {
            streak[i] = 0;
            if i + 1 == n {
                return Ok(SearchResult { outcome: IndexOutcome::AboveLargest { largest: disks[i] }, attempts });
            }
            i += 1;
        }
    }
    Ok(SearchResult { outcome: IndexOutcome::Undecided, attempts })
}

/// Runs the search on a scripted sequence of outcomes (`true` = pass), consumed in order; running
/// out of script is an error naming the attempt.
pub fn scripted_search(disks: &[f64], start: usize, rule: &SearchRule, script: &[bool]) -> Result<SearchResult, String> {
    hanson_search(disks, start, rule, |_, k| script.get(k).copied().ok_or_else(|| format!("the script ran out at attempt {k}")))
}
