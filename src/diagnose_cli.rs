//! `demcal diagnose`: what the baseline model gets wrong against a material's measurements, the
//! candidate extension that explains it, and the gain (see `demcal_calibration::diagnose`).
//! Writes `diagnosis.json`, `diagnosis.md` and its figures (SVG and PNG) into `--out`, each
//! atomically, and prints a summary.

use clap::Args;
use demcal::calibration as cal;
use std::fmt::Write as _;
use std::path::PathBuf;

#[derive(Args)]
pub struct DiagnoseArgs {
    /// Measured powders (`schema = "measured-powders/1"`).
    #[arg(long)]
    pub measured: PathBuf,
    /// The material to diagnose.
    #[arg(long)]
    pub material: String,
    /// The response library root (one folder per model family, and `candidates.toml`).
    #[arg(long, default_value = "library")]
    pub library: PathBuf,
    /// Where diagnosis.json, diagnosis.md and the figures go.
    #[arg(long)]
    pub out: PathBuf,
    /// Candidate extensions to try, comma separated (default: every one of the candidates file).
    #[arg(long, value_delimiter = ',')]
    pub candidates: Vec<String>,
    /// The candidates file (default: `<library>/candidates.toml`).
    #[arg(long)]
    pub candidates_file: Option<PathBuf>,
    /// Print diagnosis.json to stdout instead of the summary.
    #[arg(long)]
    pub json: bool,
    /// DEM verification runs per sigma_end (seeds 1..N) before and after the extension.
    #[arg(long, default_value_t = 2)]
    pub verify_seeds: usize,
    /// Skip the DEM verification (the residuals are then the response models').
    #[arg(long)]
    pub no_verify: bool,
    /// DEM runs at once (default: the number of cores).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Also run the Flodex index search (thesis section 6.5, `<library>/flodex.toml`) at the
    /// baseline's and the named extension's global calibration, against the measured
    /// `flodex_index_mm` (minutes per search).
    #[arg(long)]
    pub flodex: bool,
}

fn e2s<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}

pub fn run(a: DiagnoseArgs, plugins: &[PathBuf]) -> Result<(), String> {
    let mut reg = demcal::builtin_registry().map_err(e2s)?;
    demcal::core::dynamic::load_libraries(&mut reg, plugins).map_err(e2s)?;
    let measured = cal::measured::MeasuredFile::load(&a.measured).map_err(e2s)?;
    let material = measured.material(&a.material).map_err(e2s)?;
    let cpath = a.candidates_file.clone().unwrap_or_else(|| a.library.join(cal::diagnose::CANDIDATES_FILE));
    if !cpath.exists() {
        return Err(format!(
            "no candidates file {}: the diagnosis needs the baseline and the candidate extensions (see library/candidates.toml of the repository), or name one with --candidates-file",
            cpath.display()
        ));
    }
    let file = cal::diagnose::CandidatesFile::load(&cpath).map_err(e2s)?;
    let candidates = file.select(&a.candidates).map_err(e2s)?;
    // Every family exists and is complete before anything runs.
    for m in std::iter::once(&file.baseline).chain(&candidates) {
        cal::library::open_family(&a.library, &m.family, &reg).map_err(|e| format!("model `{}`: {e}", m.name))?;
    }
    let jobs = a.jobs.unwrap_or_else(rayon::current_num_threads);
    let log = |s: &str| eprintln!("{s}");
    // The Flodex check: the template, the material's measured index and poured bulk density.
    let flodex = if a.flodex {
        let measured = material.flodex_index_mm.ok_or_else(|| {
            format!("--flodex: material `{}` of {} has no flodex_index_mm; add it or leave --flodex out", material.name, a.measured.display())
        })?;
        Some((crate::flodex_validation::template(&a.library)?, measured))
    } else {
        None
    };
    let poured = material.poured_bulk_density_g_cm3.map(|g| 1000.0 * g);
    let reg_ref = &reg;
    let runs = a.out.join("runs");
    let flodex_run = |ring: &toml::Table, label: &str| -> cal::Result<cal::diagnose::IndependentValue> {
        let (template, _) = flodex.as_ref().expect("the check runs only with --flodex");
        let inputs = crate::flodex_validation::FlodexInputs { poured_bulk_density_kg_m3: poured, gamma_star_over_sigma_end: None, factory: 1, seed: 1 };
        let cfg = crate::flodex_validation::config(template, ring, &inputs).map_err(cal::CalibError::invalid)?;
        let o = crate::flodex_validation::run(reg_ref, &cfg, &runs.join(format!("flodex-{label}"))).map_err(cal::CalibError::invalid)?;
        let disks = demcal_rigs::flodex::hanson::index_disks_mm(template);
        Ok(cal::diagnose::IndependentValue {
            value: o.index_mm.unwrap_or(f64::NAN),
            matches: crate::flodex_validation::within_one_disk(&disks, flodex.as_ref().map(|f| f.1).unwrap_or(f64::NAN), o.index_mm),
            detail: format!(
                "index {} in {} runs (factory 1); bed bulk density {:.0} kg/m^3 at particle density {:.0}; bottom stress {:.0} Pa; {:.0} CPU-s",
                o.label, o.runs, o.bulk_density_kg_m3, o.particle_density_kg_m3, o.bottom_pressure_pa, o.cpu_s
            ),
        })
    };
    let check = flodex.as_ref().map(|(_, measured)| cal::diagnose::IndependentCheck {
        name: "flodex_index_mm".into(),
        unit: "mm".into(),
        measured: *measured,
        tolerance: "within one disk of Hanson's scale (the thesis's lactose and HPMC were one disk off)".into(),
        run: &flodex_run,
    });
    let opts = cal::diagnose::DiagnoseOptions {
        registry: &reg,
        verify_seeds: (!a.no_verify).then(|| (1..=a.verify_seeds.max(1) as i64).collect()),
        jobs,
        runs_dir: Some(a.out.join("runs")),
        log: &log,
        independent: check.as_ref(),
    };
    let d = cal::diagnose::diagnose(&a.library, &file, &candidates, material, &opts).map_err(e2s)?;
    // Runs of a candidate this diagnosis does not name are no part of it (a rerun on other data
    // may name another): their folders go, so the output holds only what diagnosis.md links.
    for c in &file.candidates {
        if c.name != d.named_cause {
            for dir in [runs.join(&c.name), runs.join(format!("flodex-{}", c.name))] {
                if dir.is_dir() {
                    std::fs::remove_dir_all(&dir).map_err(|e| format!("removing {}, the runs of a candidate not named: {e}", dir.display()))?;
                }
            }
        }
    }
    let fig = a.out.join("figures");
    std::fs::create_dir_all(&fig).map_err(|e| format!("creating {}: {e}", fig.display()))?;
    residual_figure(&d).write(&fig.join("residuals")).map_err(e2s)?;
    evidence_figure(&d).write(&fig.join("evidence")).map_err(e2s)?;
    let json = serde_json::to_string_pretty(&d).map_err(e2s)?;
    cal::campaign::write_atomic(&a.out.join("diagnosis.json"), json.as_bytes()).map_err(e2s)?;
    cal::campaign::write_atomic(&a.out.join("diagnosis.md"), markdown(&d, &a).as_bytes()).map_err(e2s)?;
    if a.json {
        println!("{json}");
    } else {
        print!("{}", summary(&d));
        println!("wrote {} and {}", a.out.join("diagnosis.md").display(), a.out.join("diagnosis.json").display());
    }
    Ok(())
}

fn label(r: &cal::diagnose::Residual) -> String {
    format!("{} {}", short(&r.response), r.sigma_end_kpa)
}

fn short(response: &str) -> &str {
    match response {
        "phi_inc_deg" => "phi_inc",
        "phi_crit_deg" => "phi_crit",
        "cohesion_star" => "c",
        "solid_fraction" => "rho_b/rho_p",
        other => other,
    }
}

fn residual_figure(d: &cal::diagnose::Diagnosis) -> demcal::plot::Figure {
    use demcal::plot::{Figure, Plot, Style};
    let labels: Vec<String> = d.residuals_before.iter().map(label).collect();
    let mut before = Plot::new(&format!("{}: standardized residuals, {}", d.material, d.baseline.model), "response and sigma_end (kPa)", "z");
    before.bars(&labels, &d.residuals_before.iter().map(|r| r.z).collect::<Vec<_>>(), Style::color(1));
    let mut plots = vec![before];
    if d.named_cause != "none" {
        let mut after = Plot::new(&format!("{}: standardized residuals, {}", d.material, d.named_cause), "response and sigma_end (kPa)", "z");
        after.bars(&labels, &d.residuals_after.iter().map(|r| r.z).collect::<Vec<_>>(), Style::color(2));
        plots.push(after);
    }
    Figure::grid(plots, 2)
}

fn evidence_figure(d: &cal::diagnose::Diagnosis) -> demcal::plot::Figure {
    use demcal::plot::{Plot, Style};
    let mut p = Plot::new(&format!("{}: ln Bayes factor against {}", d.material, d.baseline.model), "candidate", "ln B");
    let names: Vec<String> = d.candidates.iter().map(|c| c.name.clone()).collect();
    p.bars(&names, &d.candidates.iter().map(|c| c.evidence.max(-50.0)).collect::<Vec<_>>(), Style::color(3));
    p.hline(d.decision.min_ln_bayes_factor, Style::named("#999999").dashed(), Some("threshold"));
    p.into()
}

fn fmt_params(p: &std::collections::BTreeMap<String, f64>) -> String {
    p.iter().map(|(k, v)| format!("{k} = {}", num(*v))).collect::<Vec<_>>().join(", ")
}

/// Four significant digits, in exponent form below 0.01.
fn num(v: f64) -> String {
    if v != 0.0 && v.abs() < 0.01 {
        format!("{v:.3e}")
    } else {
        format!("{v:.4}")
    }
}

/// A response's value in the units a user reads (c in Pa from c*).
fn display(response: &str, v: f64, pair_modulus_pa: f64) -> String {
    if response == "cohesion_star" {
        format!("{:.0} Pa", v * pair_modulus_pa)
    } else if response == "solid_fraction" {
        format!("{v:.3}")
    } else {
        format!("{v:.2}")
    }
}

fn summary(d: &cal::diagnose::Diagnosis) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "{}: baseline {} globally at {}", d.material, d.baseline.model, fmt_params(&d.baseline.global));
    for f in d.findings.iter().filter(|f| f.significant) {
        let _ = writeln!(s, "  finding {}: {:.4} (p = {:.3}); {}", f.name, f.value, f.p_value, f.detail);
    }
    for c in &d.candidates {
        let _ = writeln!(
            s,
            "  candidate {:<22} ln B {:>7.2}  BIC {:>7.2} (baseline {:.2})  held-out {}",
            c.name,
            c.evidence,
            c.information_criterion,
            d.baseline_score.information_criterion,
            c.heldout_error.map(|v| format!("{v:.2}")).unwrap_or_else(|| "-".into())
        );
    }
    let _ = writeln!(
        s,
        "  named cause: {}{}",
        d.named_cause,
        if d.tied_with.is_empty() { String::new() } else { format!(" (tied with {})", d.tied_with.join(", ")) }
    );
    let _ = writeln!(
        s,
        "  weighted RMS residual {:.2} -> {:.2}; held-out {} -> {}",
        d.gain.rms_before,
        d.gain.rms_after,
        d.gain.heldout_before.map(|v| format!("{v:.2}")).unwrap_or_else(|| "-".into()),
        d.gain.heldout_after.map(|v| format!("{v:.2}")).unwrap_or_else(|| "-".into())
    );
    if let Some(ind) = &d.independent {
        let v = |x: &cal::diagnose::IndependentValue| if x.value.is_finite() { format!("{}", x.value) } else { "-".into() };
        let _ = writeln!(
            s,
            "  {} measured {}: baseline {}{}",
            ind.name,
            ind.measured,
            v(&ind.before),
            ind.after.as_ref().map(|a| format!(", after {}", v(a))).unwrap_or_default()
        );
    }
    s
}

fn markdown(d: &cal::diagnose::Diagnosis, a: &DiagnoseArgs) -> String {
    let e = d.pair_modulus_pa;
    let mut s = String::new();
    let _ = writeln!(s, "# Diagnosis of {}\n", d.material);
    let _ = writeln!(
        s,
        "`demcal diagnose --measured {} --material {} --library {} --out {}{}`\n",
        a.measured.display(),
        a.material,
        a.library.display(),
        a.out.display(),
        if a.no_verify { " --no-verify".to_string() } else { format!(" --verify-seeds {}", a.verify_seeds) }
    );
    let _ = writeln!(
        s,
        "**Named cause: `{}`**{}\n",
        d.named_cause,
        if d.tied_with.is_empty() { String::new() } else { format!(" (explained equally by {})", d.tied_with.join(", ")) }
    );
    let _ = writeln!(s, "## Baseline: {} (family `{}`)\n", d.baseline.model, d.baseline.family);
    let _ = writeln!(s, "| sigma_end (kPa) | calibrated per sigma_end (Table 6.3) | largest error |\n| --- | --- | --- |");
    for (sig, p, err) in &d.baseline.per_sigma_end {
        let _ = writeln!(s, "| {sig} | {} | {:.1}% |", fmt_params(p), 100.0 * err);
    }
    let _ = writeln!(
        s,
        "\nGlobal (every response): {}. From the targets alone: {}.\n",
        fmt_params(&d.baseline.global),
        fmt_params(&d.baseline.global_targets_only)
    );
    let table = |s: &mut String, rows: &[cal::diagnose::Residual]| {
        let _ = writeln!(
            s,
            "| response | sigma_end (kPa) | measured | simulated | surrogate | DEM runs | error | z |\n| --- | --- | --- | --- | --- | --- | --- | --- |"
        );
        for r in rows {
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} | {} | {} | {:.2} |",
                short(&r.response),
                r.sigma_end_kpa,
                display(&r.response, r.measured, e),
                display(&r.response, r.simulated, e),
                display(&r.response, r.surrogate, e),
                r.runs.len(),
                display(&r.response, r.error, e),
                r.z
            );
        }
    };
    let _ = writeln!(s, "### Residuals of the global baseline\n");
    table(&mut s, &d.residuals_before);
    let _ = writeln!(s, "\n![residuals](figures/residuals.svg)\n\n## Findings\n\n| finding | statistic | value | p | significant | detail |\n| --- | --- | --- | --- | --- | --- |");
    for f in &d.findings {
        let _ = writeln!(
            s,
            "| `{}` | {} | {:.4e} | {:.3} | {} | {} |",
            f.name,
            f.statistic,
            f.value,
            f.p_value,
            if f.significant { "yes" } else { "no" },
            f.detail
        );
    }
    let _ = writeln!(
        s,
        "\n## Candidates\n\nNamed when ln B >= {} against the baseline and the held-out error falls; within {} of the best: explained equally.\n",
        d.decision.min_ln_bayes_factor, d.decision.tie_ln_bayes_factor
    );
    let _ = writeln!(s, "| model | family | global calibration | posterior 95% | chi^2 / n | k | BIC | held-out | ln B |\n| --- | --- | --- | --- | --- | --- | --- | --- | --- |");
    for c in std::iter::once(&d.baseline_score).chain(&d.candidates) {
        let post: Vec<String> = c.posterior.iter().map(|(k, i)| format!("{k} [{}, {}]", num(i.low), num(i.high))).collect();
        let mut p = c.parameters.clone();
        p.extend(c.fixed_parameters.clone());
        let _ = writeln!(
            s,
            "| {} | `{}` | {} | {} | {:.2} / {} | {} | {:.2} | {} | {:.2} |",
            c.name,
            c.family,
            fmt_params(&p),
            post.join("; "),
            c.chi2,
            c.n,
            c.k,
            c.information_criterion,
            c.heldout_error.map(|v| format!("{v:.2}")).unwrap_or_else(|| "-".into()),
            c.evidence
        );
    }
    let _ = writeln!(s, "\n![evidence](figures/evidence.svg)\n");
    if d.named_cause != "none" {
        let _ = writeln!(s, "## After: {} at {}\n", d.named_cause, d.extended.as_ref().map(fmt_params).unwrap_or_default());
        table(&mut s, &d.residuals_after);
    }
    let _ = writeln!(
        s,
        "\n## Gain\n\nWeighted RMS residual {:.2} before, {:.2} after; held-out (leave one sigma_end out) {} before, {} after.\n",
        d.gain.rms_before,
        d.gain.rms_after,
        d.gain.heldout_before.map(|v| format!("{v:.2}")).unwrap_or_else(|| "-".into()),
        d.gain.heldout_after.map(|v| format!("{v:.2}")).unwrap_or_else(|| "-".into())
    );
    if let Some(ind) = &d.independent {
        let _ = writeln!(
            s,
            "## Independent check: {} (thesis section 6.5)\n\nMeasured {} {}; a match is {}.\n\n| model | simulated | match | detail |\n| --- | --- | --- | --- |",
            ind.name, ind.measured, ind.unit, ind.tolerance
        );
        let v = |x: &cal::diagnose::IndependentValue| if x.value.is_finite() { format!("{} {}", x.value, ind.unit) } else { "-".into() };
        let yn = |x: &cal::diagnose::IndependentValue| if x.matches { "yes" } else { "no" };
        let _ = writeln!(s, "| baseline | {} | {} | {} |", v(&ind.before), yn(&ind.before), ind.before.detail);
        if let Some(after) = &ind.after {
            let _ = writeln!(s, "| {} | {} | {} | {} |", d.named_cause, v(after), yn(after), after.detail);
        }
        let _ = writeln!(s);
    }
    if !d.limitations.is_empty() {
        let _ = writeln!(s, "## Limitations\n");
        for l in &d.limitations {
            let _ = writeln!(s, "- {l}");
        }
    }
    s
}
