//! Designs of experiments (thesis section 5.2) in Pi space: full factorial with mixed levels
//! (Table 5.4: 2 x 3 x 3 x 2 = 36 runs), two-level and fractional factorial (generators such
//! as `"mu = psd*sigma_star*gamma_star"`), Latin hypercube (seeded), centre points, replicates.
//!
//! Run order: the first factor varies slowest (lexicographic order of level indices).

use crate::error::{CalibError, Result};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

/// One factor (a Pi group) with its levels and range.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Factor {
    pub name: String,
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub description: String,
    /// The levels of a factorial design (empty for a Latin hypercube factor).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub levels: Vec<f64>,
    /// The range (from the levels when not given).
    #[serde(default)]
    pub low: Option<f64>,
    #[serde(default)]
    pub high: Option<f64>,
    /// Sample and centre on a log scale.
    #[serde(default)]
    pub log: bool,
}

impl Factor {
    pub fn with_levels(name: &str, levels: &[f64]) -> Self {
        Factor { name: name.into(), description: String::new(), levels: levels.to_vec(), low: None, high: None, log: false }
    }
    pub fn range(name: &str, low: f64, high: f64, log: bool) -> Self {
        Factor { name: name.into(), description: String::new(), levels: vec![], low: Some(low), high: Some(high), log }
    }
    /// (low, high), from the levels when not given.
    pub fn bounds(&self) -> Result<(f64, f64)> {
        let lo = self.low.or_else(|| self.levels.iter().copied().reduce(f64::min));
        let hi = self.high.or_else(|| self.levels.iter().copied().reduce(f64::max));
        match (lo, hi) {
            (Some(l), Some(h)) if l < h && (!self.log || l > 0.0) => Ok((l, h)),
            // One level: a factor held at one value (the analyses leave it out).
            (Some(l), Some(h)) if l == h && self.levels.len() == 1 && self.low.is_none() && self.high.is_none() => Ok((l, h)),
            (Some(l), Some(h)) if l >= h => Err(CalibError::invalid(format!("factor `{}`: low {l} must be below high {h}", self.name))),
            (Some(_), Some(_)) => Err(CalibError::invalid(format!("factor `{}`: a log-scale factor needs a positive range", self.name))),
            _ => Err(CalibError::invalid(format!("factor `{}` needs `levels = [...]` or `low` and `high`", self.name))),
        }
    }
    fn center(&self) -> Result<f64> {
        let (l, h) = self.bounds()?;
        Ok(if self.log { (l * h).sqrt() } else { 0.5 * (l + h) })
    }
}

/// Where a case comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CaseKind {
    Factorial,
    Center,
    Sample,
}

/// One run of a design: a value per factor.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Case {
    pub index: usize,
    pub values: Vec<f64>,
    pub kind: CaseKind,
    #[serde(default)]
    pub replicate: usize,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Design {
    pub factors: Vec<Factor>,
    pub cases: Vec<Case>,
}

impl Design {
    pub fn factor_names(&self) -> Vec<String> {
        self.factors.iter().map(|f| f.name.clone()).collect()
    }
    pub fn factor_index(&self, name: &str) -> Result<usize> {
        self.factors.iter().position(|f| f.name == name).ok_or_else(|| CalibError::unknown("factor", name, self.factor_names()))
    }
    fn renumber(mut self) -> Self {
        for (i, c) in self.cases.iter_mut().enumerate() {
            c.index = i;
        }
        self
    }
    /// Appends `n` centre points (midpoint of each range; geometric for log factors).
    pub fn with_center_points(mut self, n: usize) -> Result<Self> {
        let c: Vec<f64> = self.factors.iter().map(Factor::center).collect::<Result<_>>()?;
        for _ in 0..n {
            self.cases.push(Case { index: 0, values: c.clone(), kind: CaseKind::Center, replicate: 0 });
        }
        Ok(self.renumber())
    }
    /// Appends replicates of the cases at one factor level until each has `extra.replicates`.
    pub fn replicated_at(mut self, extra: &LevelReplicates) -> Result<Self> {
        let k =
            self.factors.iter().position(|f| f.name == extra.factor).ok_or_else(|| {
                CalibError::unknown("factor of `replicates_at`", &extra.factor, self.factors.iter().map(|f| f.name.clone()).collect::<Vec<_>>())
            })?;
        let close = |v: f64| (v - extra.level).abs() <= 1e-9 * extra.level.abs().max(f64::MIN_POSITIVE);
        let base: Vec<Case> = self.cases.iter().filter(|c| c.replicate == 0 && close(c.values[k])).cloned().collect();
        if base.is_empty() {
            let mut levels: Vec<f64> = self.cases.iter().map(|c| c.values[k]).collect();
            levels.sort_by(f64::total_cmp);
            levels.dedup();
            return Err(CalibError::invalid(format!(
                "`replicates_at`: no case of the design has {} = {}; its levels are {levels:?}",
                extra.factor, extra.level
            )));
        }
        for rep in 1..extra.replicates {
            for c in &base {
                let have = self.cases.iter().any(|d| d.replicate == rep && d.values == c.values && d.kind == c.kind);
                if !have {
                    self.cases.push(Case { replicate: rep, ..c.clone() });
                }
            }
        }
        Ok(self.renumber())
    }
    /// Repeats every case `r` times in all (replicate 0 .. r-1, blocks in order).
    pub fn replicated(mut self, r: usize) -> Self {
        let base = std::mem::take(&mut self.cases);
        for rep in 0..r.max(1) {
            self.cases.extend(base.iter().map(|c| Case { replicate: rep, ..c.clone() }));
        }
        self.renumber()
    }
}

fn check_names(factors: &[Factor]) -> Result<()> {
    if factors.is_empty() {
        return Err(CalibError::invalid("a design needs at least one factor"));
    }
    for (i, f) in factors.iter().enumerate() {
        if f.name.is_empty() || f.name.contains(['*', ',', ' ', '=']) {
            return Err(CalibError::invalid(format!("factor name `{}` must be a non-empty word without `*`, `,`, `=` or spaces", f.name)));
        }
        if factors[..i].iter().any(|g| g.name == f.name) {
            return Err(CalibError::invalid(format!("factor `{}` is listed twice", f.name)));
        }
    }
    Ok(())
}

/// Full factorial over the given levels (mixed numbers of levels allowed).
pub fn full_factorial(factors: &[Factor]) -> Result<Design> {
    check_names(factors)?;
    for f in factors {
        if f.levels.is_empty() {
            return Err(CalibError::invalid(format!("factor `{}` has no levels; a factorial design needs `levels = [...]`", f.name)));
        }
        let mut l = f.levels.clone();
        l.sort_by(|a, b| a.partial_cmp(b).unwrap());
        if l.windows(2).any(|w| w[0] == w[1]) || l.iter().any(|v| !v.is_finite()) {
            return Err(CalibError::invalid(format!("factor `{}`: levels must be distinct finite numbers", f.name)));
        }
    }
    let mut cases = Vec::new();
    let mut idx = vec![0usize; factors.len()];
    loop {
        cases.push(Case { index: cases.len(), values: idx.iter().zip(factors).map(|(&i, f)| f.levels[i]).collect(), kind: CaseKind::Factorial, replicate: 0 });
        let mut k = factors.len();
        loop {
            if k == 0 {
                return Ok(Design { factors: factors.to_vec(), cases });
            }
            k -= 1;
            idx[k] += 1;
            if idx[k] < factors[k].levels.len() {
                break;
            }
            idx[k] = 0;
        }
    }
}

/// Two-level full factorial at each factor's (low, high).
pub fn two_level(factors: &[Factor]) -> Result<Design> {
    let f2: Vec<Factor> = factors
        .iter()
        .map(|f| {
            let (l, h) = f.bounds()?;
            Ok(Factor { levels: vec![l, h], ..f.clone() })
        })
        .collect::<Result<_>>()?;
    full_factorial(&f2)
}

/// A generator `"D = A*B*C"` (or `"D = -A*B"`): the coded column of D is the product.
fn parse_generator(g: &str, names: &[String]) -> Result<(String, f64, Vec<usize>)> {
    let bad = || CalibError::invalid(format!("generator `{g}` must read `NEW = A*B*...` (optionally `-A*B`) with base factors from: {}", names.join(", ")));
    let (lhs, rhs) = g.split_once('=').ok_or_else(bad)?;
    let rhs = rhs.trim();
    let (sign, rhs) = if let Some(r) = rhs.strip_prefix('-') { (-1.0, r) } else { (1.0, rhs) };
    let cols = rhs
        .split('*')
        .map(|n| names.iter().position(|m| m == n.trim()).ok_or_else(|| CalibError::unknown("base factor in generator", n.trim(), names.to_vec())))
        .collect::<Result<Vec<_>>>()?;
    if cols.is_empty() || lhs.trim().is_empty() {
        return Err(bad());
    }
    Ok((lhs.trim().to_string(), sign, cols))
}

/// Two-level fractional factorial: the full 2^k design of the base factors plus generated
/// factors (each a product of base columns in coded -1/+1 units).
pub fn fractional_factorial(base: &[Factor], generated: &[Factor], generators: &[String]) -> Result<Design> {
    let full = two_level(base)?;
    let names: Vec<String> = base.iter().map(|f| f.name.clone()).collect();
    let mut gens = Vec::new();
    for f in generated {
        let g = generators
            .iter()
            .map(|g| parse_generator(g, &names))
            .collect::<Result<Vec<_>>>()?
            .into_iter()
            .find(|(n, _, _)| *n == f.name)
            .ok_or_else(|| CalibError::invalid(format!("generated factor `{}` has no generator; add `\"{} = A*B\"` to `generators`", f.name, f.name)))?;
        gens.push((f.bounds()?, g));
    }
    for g in generators {
        let (n, _, _) = parse_generator(g, &names)?;
        if !generated.iter().any(|f| f.name == n) {
            return Err(CalibError::unknown("generated factor", &n, generated.iter().map(|f| f.name.clone())));
        }
    }
    let mut factors: Vec<Factor> = full.factors.clone();
    for (f, ((l, h), _)) in generated.iter().zip(&gens) {
        factors.push(Factor { levels: vec![*l, *h], ..f.clone() });
    }
    check_names(&factors)?;
    let coded = |f: &Factor, v: f64| if v == f.levels[0] { -1.0 } else { 1.0 };
    let cases = full
        .cases
        .iter()
        .map(|c| {
            let mut v = c.values.clone();
            for ((l, h), (_, sign, cols)) in &gens {
                let s: f64 = sign * cols.iter().map(|&k| coded(&full.factors[k], c.values[k])).product::<f64>();
                v.push(if s < 0.0 { *l } else { *h });
            }
            Case { values: v, ..c.clone() }
        })
        .collect();
    Ok(Design { factors, cases })
}

/// Latin hypercube: `n` samples, one in each of n equal strata per factor (log strata for log
/// factors), strata permuted independently, uniform within a stratum; seeded (ChaCha8).
pub fn latin_hypercube(factors: &[Factor], n: usize, seed: u64) -> Result<Design> {
    check_names(factors)?;
    if n == 0 {
        return Err(CalibError::invalid("a Latin hypercube needs `samples` >= 1"));
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut cols = Vec::new();
    for f in factors {
        let (l, h) = f.bounds()?;
        let mut perm: Vec<usize> = (0..n).collect();
        perm.shuffle(&mut rng);
        let col: Vec<f64> = perm
            .iter()
            .map(|&s| {
                let u = (s as f64 + rng.gen::<f64>()) / n as f64;
                if f.log {
                    (l.ln() + u * (h.ln() - l.ln())).exp()
                } else {
                    l + u * (h - l)
                }
            })
            .collect();
        cols.push(col);
    }
    let cases = (0..n).map(|i| Case { index: i, values: cols.iter().map(|c| c[i]).collect(), kind: CaseKind::Sample, replicate: 0 }).collect();
    Ok(Design { factors: factors.to_vec(), cases })
}

/// A design file (`schema = "demcal-design/1"`).
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct DesignSpec {
    #[serde(default)]
    pub schema: Option<String>,
    #[serde(default)]
    pub description: Option<String>,
    /// `full_factorial`, `two_level`, `fractional_factorial` or `latin_hypercube`.
    pub kind: String,
    #[serde(rename = "factor")]
    pub factors: Vec<Factor>,
    /// Fractional factorial: the generated factors' generators (`"mu = psd*sigma_star"`).
    #[serde(default)]
    pub generators: Vec<String>,
    /// Latin hypercube: number of samples and seed.
    #[serde(default)]
    pub samples: Option<usize>,
    #[serde(default)]
    pub seed: Option<u64>,
    #[serde(default)]
    pub center_points: usize,
    #[serde(default)]
    pub replicates: Option<usize>,
    /// More replicates at one level of a factor, where a response's seed scatter is too large
    /// there for its model: `[[replicates_at]] factor = "sigma_star", level = 3.472e-4,
    /// replicates = 10`.
    #[serde(default)]
    pub replicates_at: Vec<LevelReplicates>,
}

/// The cases at `level` of `factor` run `replicates` times in all; the extra replicates are
/// appended after the design's own, so the cases before them keep their indices and results.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct LevelReplicates {
    pub factor: String,
    pub level: f64,
    pub replicates: usize,
}

pub const DESIGN_SCHEMA: &str = "demcal-design/1";

impl DesignSpec {
    pub fn parse(text: &str, origin: &str) -> Result<Self> {
        let spec: DesignSpec = toml::from_str(text).map_err(|e| CalibError::file(origin, format!("not a valid design file: {e}")))?;
        if let Some(s) = &spec.schema {
            if s != DESIGN_SCHEMA {
                return Err(CalibError::file(origin, format!("schema `{s}` is not `{DESIGN_SCHEMA}`")));
            }
        }
        Ok(spec)
    }
    pub fn build(&self) -> Result<Design> {
        let d = match self.kind.as_str() {
            "full_factorial" => full_factorial(&self.factors)?,
            "two_level" => two_level(&self.factors)?,
            "fractional_factorial" => {
                let gen_names: Vec<String> = self.generators.iter().filter_map(|g| g.split_once('=').map(|(l, _)| l.trim().to_string())).collect();
                let (generated, base): (Vec<Factor>, Vec<Factor>) = self.factors.iter().cloned().partition(|f| gen_names.contains(&f.name));
                fractional_factorial(&base, &generated, &self.generators)?
            }
            "latin_hypercube" => latin_hypercube(
                &self.factors,
                self.samples.ok_or_else(|| CalibError::invalid("a latin_hypercube design needs `samples = N`"))?,
                self.seed.ok_or_else(|| CalibError::invalid("a latin_hypercube design needs `seed = N` (designs are reproducible)"))?,
            )?,
            other => {
                return Err(CalibError::unknown("design kind", other, ["full_factorial", "two_level", "fractional_factorial", "latin_hypercube"]));
            }
        };
        let mut d = d.with_center_points(self.center_points)?.replicated(self.replicates.unwrap_or(1));
        for extra in &self.replicates_at {
            d = d.replicated_at(extra)?;
        }
        Ok(d)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Table 5.4.
    pub fn thesis() -> Vec<Factor> {
        vec![
            Factor::with_levels("psd", &[0.07, 0.13]),
            Factor::with_levels("sigma_star", &[0.70e-4, 3.47e-4, 6.94e-4]),
            Factor::with_levels("gamma_star", &[8.68e-7, 4.34e-6, 4.34e-5]),
            Factor::with_levels("mu", &[0.3, 0.5]),
        ]
    }

    #[test]
    fn replicates_at_one_level_append_after_the_design_and_keep_its_indices() {
        let text = r#"
kind = "full_factorial"
replicates = 2
[[factor]]
name = "sigma_star"
levels = [1e-4, 2e-4]
[[factor]]
name = "mu"
levels = [0.2, 0.4, 0.6]
[[replicates_at]]
factor = "sigma_star"
level = 2e-4
replicates = 5
"#;
        let spec = DesignSpec::parse(text, "design.toml").unwrap();
        let plain = DesignSpec { replicates_at: vec![], ..spec.clone() }.build().unwrap();
        let d = spec.build().unwrap();
        assert_eq!(plain.cases.len(), 12);
        assert_eq!(d.cases.len(), 12 + 3 * 3, "3 cases at 2e-4 gain replicates 2, 3 and 4");
        for (a, b) in plain.cases.iter().zip(&d.cases) {
            assert_eq!((a.index, a.replicate, &a.values), (b.index, b.replicate, &b.values));
        }
        for c in &d.cases[12..] {
            assert_eq!(c.values[0], 2e-4);
            assert!((2..5).contains(&c.replicate));
        }
        let bad = DesignSpec::parse(&text.replace("level = 2e-4", "level = 3e-4"), "design.toml").unwrap().build().unwrap_err().to_string();
        assert!(bad.contains("no case of the design has sigma_star = 0.0003"), "{bad}");
        let bad = DesignSpec::parse(&text.replace("factor = \"sigma_star\"\nlevel", "factor = \"sigma\"\nlevel"), "design.toml")
            .unwrap()
            .build()
            .unwrap_err()
            .to_string();
        assert!(bad.contains("sigma") && bad.contains("mu"), "{bad}");
    }

    #[test]
    fn thesis_design_has_36_distinct_runs() {
        let d = full_factorial(&thesis()).unwrap();
        assert_eq!(d.cases.len(), 36);
        let mut seen: Vec<Vec<u64>> = d.cases.iter().map(|c| c.values.iter().map(|v| v.to_bits()).collect()).collect();
        seen.sort();
        seen.dedup();
        assert_eq!(seen.len(), 36);
        assert_eq!(d.cases[1].values, vec![0.07, 0.70e-4, 8.68e-7, 0.5]);
        let d = d.with_center_points(2).unwrap().replicated(2);
        assert_eq!(d.cases.len(), 76);
        assert_eq!(d.cases[36].kind, CaseKind::Center);
        assert_eq!(d.cases[75].index, 75);
    }

    #[test]
    fn fractional_factorial_follows_its_generator() {
        let base: Vec<Factor> = ["a", "b", "c"].iter().map(|n| Factor::range(n, 0.0, 1.0, false)).collect();
        let gen = vec![Factor::range("d", 10.0, 20.0, false)];
        let d = fractional_factorial(&base, &gen, &["d = a*b*c".into()]).unwrap();
        assert_eq!(d.cases.len(), 8);
        for c in &d.cases {
            let s: f64 = c.values[..3].iter().map(|v| if *v == 0.0 { -1.0 } else { 1.0 }).product();
            assert_eq!(c.values[3], if s < 0.0 { 10.0 } else { 20.0 });
        }
        let e = fractional_factorial(&base, &gen, &["d = a*x".into()]).unwrap_err().to_string();
        assert!(e.contains("`x`") && e.contains("a, b, c"), "{e}");
    }

    #[test]
    fn latin_hypercube_is_stratified_and_seeded() {
        let f = vec![Factor::range("mu", 0.1, 0.9, false), Factor::range("gamma_star", 1e-7, 1e-4, true)];
        let n = 20;
        let d = latin_hypercube(&f, n, 7).unwrap();
        assert_eq!(d, latin_hypercube(&f, n, 7).unwrap());
        assert_ne!(d, latin_hypercube(&f, n, 8).unwrap());
        // Every stratum of every factor holds exactly one sample.
        for (k, (lo, hi, log)) in [(0.1f64, 0.9f64, false), (1e-7, 1e-4, true)].iter().enumerate() {
            let mut strata: Vec<usize> = d
                .cases
                .iter()
                .map(|c| {
                    let u = if *log { (c.values[k].ln() - lo.ln()) / (hi.ln() - lo.ln()) } else { (c.values[k] - lo) / (hi - lo) };
                    (u * n as f64).floor() as usize
                })
                .collect();
            strata.sort();
            assert_eq!(strata, (0..n).collect::<Vec<_>>());
        }
    }

    #[test]
    fn design_files_parse_and_bad_input_is_named() {
        let spec = DesignSpec::parse(include_str!("../../examples/calibration/thesis-table-5.4.toml"), "thesis").unwrap();
        assert_eq!(spec.build().unwrap().cases.len(), 36);
        let e = DesignSpec::parse("kind = \"full_factorial\"\n[[factor]]\nname = \"mu\"\nlevles = [1]", "x.toml").unwrap_err().to_string();
        assert!(e.contains("levles"), "{e}");
        let e = DesignSpec::parse("kind = \"nope\"\n[[factor]]\nname = \"mu\"\nlevels = [1, 2]", "x").unwrap().build().unwrap_err().to_string();
        assert!(e.contains("design kind `nope`") && e.contains("latin_hypercube"), "{e}");
    }
}
