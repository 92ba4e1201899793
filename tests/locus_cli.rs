//! `demcal locus evaluate`: the example tester file's table and JSON agree with evaluate_locus on
//! the same points, and a malformed file gives an error naming the line.

use demcal::rigs::ring_shear::evaluation::{evaluate_locus, LocusFit, StressPoint};
use std::path::PathBuf;
use std::process::Command;

const EXAMPLE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/ring_shear_tester.csv");

fn demcal(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_demcal")).args(args).output().unwrap();
    (out.status.success(), String::from_utf8_lossy(&out.stdout).to_string(), String::from_utf8_lossy(&out.stderr).to_string())
}

struct Level {
    name: String,
    pre: Vec<StressPoint>,
    shear: Vec<StressPoint>,
    rho: Vec<f64>,
}

/// A minimal reader of the example (columns level,kind,sigma_kpa,tau_kpa,bulk_density_kg_m3), so
/// the test does not reuse the CLI's parser.
fn example_levels() -> Vec<Level> {
    let text = std::fs::read_to_string(EXAMPLE).unwrap();
    let mut lines = text.lines().filter(|l| !l.trim().is_empty() && !l.starts_with('#'));
    assert_eq!(lines.next().unwrap(), "level,kind,sigma_kpa,tau_kpa,bulk_density_kg_m3");
    let mut levels: Vec<Level> = Vec::new();
    for l in lines {
        let f: Vec<&str> = l.split(',').collect();
        if levels.last().map(|x| x.name.as_str()) != Some(f[0]) {
            levels.push(Level { name: f[0].into(), pre: vec![], shear: vec![], rho: vec![] });
        }
        let lv = levels.last_mut().unwrap();
        let p = StressPoint::new(f[2].parse::<f64>().unwrap() * 1000.0, f[3].parse::<f64>().unwrap() * 1000.0);
        match f[1] {
            "preshear" => lv.pre.push(p),
            "shear" => lv.shear.push(p),
            k => panic!("kind {k}"),
        }
        if let Some(r) = f.get(4).filter(|r| !r.is_empty()) {
            lv.rho.push(r.parse().unwrap());
        }
    }
    levels
}

fn mean(v: impl Iterator<Item = f64> + Clone) -> f64 {
    v.clone().sum::<f64>() / v.count() as f64
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-12 * b.abs().max(1e-300)
}

fn check_json(fit: LocusFit, args: &[&str]) {
    let (ok, out, err) = demcal(args);
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let list = v.as_array().unwrap();
    let levels = example_levels();
    assert_eq!(list.len(), 3);
    assert_eq!(levels.len(), 3);
    for (j, l) in list.iter().zip(&levels) {
        let pre = StressPoint::new(mean(l.pre.iter().map(|p| p.sigma_pa)), mean(l.pre.iter().map(|p| p.tau_pa)));
        let rho = mean(l.rho.iter().copied());
        let e = evaluate_locus(pre, &l.shear, fit, Some(rho)).unwrap();
        assert_eq!(j["level"], l.name.as_str());
        assert_eq!(j["flow_class"], serde_json::to_value(e.flow_class).unwrap());
        assert_eq!(j["fit"], serde_json::to_value(fit).unwrap());
        for (key, want) in [
            ("sigma_pre_pa", e.sigma_pre_pa),
            ("tau_pre_pa", e.tau_pre_pa),
            ("phi_lin_deg", e.phi_lin_deg),
            ("cohesion_pa", e.cohesion_pa),
            ("sigma_1_pa", e.sigma_1_pa),
            ("sigma_2_pa", e.sigma_2_pa),
            ("f_c_pa", e.f_c_pa),
            ("ff_c", e.ff_c),
            ("phi_e_deg", e.phi_e_deg),
            ("phi_sf_deg", e.phi_sf_deg),
            ("ff_rho", e.ff_rho.unwrap()),
            ("bulk_density_kg_m3", rho),
            ("r_squared", e.r_squared),
        ] {
            let got = j[key].as_f64().unwrap_or_else(|| panic!("{key} missing or not a number in {j}"));
            assert!(close(got, want), "{} {key}: {got} vs {want}", l.name);
        }
        assert_eq!(j["n_preshear_rows"], l.pre.len());
        assert_eq!(j["shear_points"].as_array().unwrap().len(), l.shear.len());
    }
}

#[test]
fn json_matches_evaluate_locus_on_the_same_points() {
    check_json(LocusFit::ShearPointsOnly, &["locus", "evaluate", EXAMPLE, "--json"]);
    check_json(LocusFit::WithPreShear, &["locus", "evaluate", EXAMPLE, "--json", "--with-preshear"]);
}

#[test]
fn example_is_lactose_like() {
    // At 2 kPa the example reproduces the thesis's lactose locus (phi_lin 34.7 deg, c 0.461 kPa)
    // with the pre-shear point below the extended locus.
    let l = &example_levels()[1];
    let pre = StressPoint::new(mean(l.pre.iter().map(|p| p.sigma_pa)), mean(l.pre.iter().map(|p| p.tau_pa)));
    let e = evaluate_locus(pre, &l.shear, LocusFit::ShearPointsOnly, None).unwrap();
    assert!((e.phi_lin_deg - 34.7).abs() < 0.5 && (e.cohesion_pa - 461.0).abs() < 15.0, "{e:?}");
    assert!(!e.discriminant_clamped);
}

#[test]
fn table_prints_every_level_with_its_class() {
    let (ok, out, err) = demcal(&["locus", "evaluate", EXAMPLE]);
    assert!(ok, "{err}");
    for word in ["phi_lin", "cohesion", "f_c", "sigma_1", "ff_c", "flow class", "phi_e", "phi_sf", "ff_rho", "kPa", "deg", "Schulze"] {
        assert!(out.contains(word), "missing {word}:\n{out}");
    }
    for l in example_levels() {
        let pre = StressPoint::new(mean(l.pre.iter().map(|p| p.sigma_pa)), mean(l.pre.iter().map(|p| p.tau_pa)));
        let e = evaluate_locus(pre, &l.shear, LocusFit::ShearPointsOnly, Some(mean(l.rho.iter().copied()))).unwrap();
        let row = out.lines().find(|r| r.starts_with(&format!("{} ", l.name))).unwrap_or_else(|| panic!("no row {}:\n{out}", l.name));
        for cell in [
            format!("{:.2}", e.phi_lin_deg),
            format!("{:.3}", e.cohesion_pa / 1000.0),
            format!("{:.3}", e.f_c_pa / 1000.0),
            format!("{:.3}", e.sigma_1_pa / 1000.0),
            format!("{:.2}", e.ff_c),
            e.flow_class.to_string(),
            format!("{:.2}", e.phi_e_deg),
            format!("{:.2}", e.phi_sf_deg),
            format!("{:.2}", e.ff_rho.unwrap()),
        ] {
            assert!(row.contains(&cell), "row {row:?} lacks {cell}");
        }
    }
    // The columns are aligned: every table row has the header's length or less, and the level
    // rows' ff_c column ends at the same position.
    let lines: Vec<&str> = out.lines().collect();
    let header = lines.iter().position(|l| l.starts_with("level")).unwrap();
    let end = lines[header].find("ff_c").unwrap() + 4;
    for r in &lines[header + 2..header + 5] {
        assert_eq!(&r[end..end + 2], "  ", "misaligned: {r}");
    }
}

#[test]
fn malformed_file_names_the_line() {
    let dir = std::env::temp_dir().join(format!("demcal-locus-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path: PathBuf = dir.join("bad.csv");
    std::fs::write(&path, "# a comment\nlevel,kind,sigma_kpa,tau_kpa\n2kPa,preshear,2.0,1.7\n2kPa,shear,0.8,1,01\n").unwrap();
    let (ok, _, err) = demcal(&["locus", "evaluate", path.to_str().unwrap()]);
    assert!(!ok);
    assert!(err.contains("bad.csv:4:") && err.contains("fields"), "{err}");
    std::fs::write(&path, "level,kind,sigma_kpa,tau_kpa\n2kPa,preshear,2.0,1.7\n2kPa,shear,0.8,abc\n2kPa,shear,1.2,1.3\n").unwrap();
    let (ok, _, err) = demcal(&["locus", "evaluate", path.to_str().unwrap(), "--json"]);
    assert!(!ok);
    assert!(err.contains("bad.csv:3:") && err.contains("`abc` is not a number"), "{err}");
    // A level whose pre-shear point is above the locus: the level, its lines and the fix.
    std::fs::write(&path, "level,kind,sigma_kpa,tau_kpa\nX,preshear,2.0,2.5\nX,shear,0.8,1.0\nX,shear,1.2,1.3\n").unwrap();
    let (ok, _, err) = demcal(&["locus", "evaluate", path.to_str().unwrap()]);
    assert!(!ok);
    assert!(err.contains("level `X` (lines 2-4)") && err.contains("above the extended yield locus"), "{err}");
    let (ok, _, err) = demcal(&["locus", "evaluate", dir.join("missing.csv").to_str().unwrap()]);
    assert!(!ok && err.contains("cannot read") && err.contains("missing.csv"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}
