//! The README's main command runs on what the repository ships: its first `sh` block is the
//! report on the committed library and the bundled measured data. Run here with `--no-verify`
//! (the calibration and report in seconds; the DEM verification is the ring shear calibration
//! test's and the validation tier's).

use std::path::Path;

#[test]
fn the_readme_main_command_runs_on_the_committed_library() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let readme = std::fs::read_to_string(root.join("README.md")).unwrap();
    let block = readme.split("```sh\n").nth(1).and_then(|b| b.split("```").next()).expect("a first sh block");
    let line = block.lines().find(|l| !l.trim().is_empty()).unwrap().trim();
    let args = line.strip_prefix("cargo run --release -- ").unwrap_or_else(|| panic!("the main command runs the CLI: {line}"));
    let mut argv: Vec<String> = args.split_whitespace().map(str::to_string).collect();
    assert_eq!(argv[0], "report", "{line}");
    // Every path it names ships in the repository (a new user's clone has nothing else).
    for w in argv.windows(2) {
        if w[0] == "--measured" || w[0] == "--library" {
            assert!(root.join(&w[1]).exists(), "{} names {}, which the repository lacks", w[0], w[1]);
        }
    }
    assert!(root.join("library/spheres_jkr/manifest.json").exists());
    let out = std::env::temp_dir().join(format!("demcal-readme-{}", std::process::id()));
    let at = argv.iter().position(|a| a == "--out").unwrap();
    argv[at + 1] = out.display().to_string();
    argv.push("--no-verify".into());
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_demcal")).current_dir(root).args(&argv).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains("### lactose (Table 6.3 layout)") && md.contains("spheres_jkr"), "{md}");
    let _ = std::fs::remove_dir_all(&out);
}
