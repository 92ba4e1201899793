//! Records the git commit the binary is built from (`DEMCAL_COMMIT`), for the provenance a
//! response library's manifest carries; "unknown" outside a git checkout.

fn main() {
    let commit = std::process::Command::new("git")
        .args(["rev-parse", "--short=12", "HEAD"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .filter(|s| !s.is_empty())
        .unwrap_or_else(|| "unknown".into());
    let dirty = std::process::Command::new("git")
        .args(["status", "--porcelain", "--untracked-files=no"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .is_some_and(|o| !o.stdout.is_empty());
    println!("cargo:rustc-env=DEMCAL_COMMIT={commit}{}", if dirty { "-dirty" } else { "" });
    // A commit moves the branch HEAD names, not HEAD itself.
    let branch = std::fs::read_to_string(".git/HEAD").ok().and_then(|h| h.strip_prefix("ref: ").map(|r| format!(".git/{}", r.trim())));
    for p in [Some(".git/HEAD".to_string()), Some(".git/index".to_string()), Some(".git/packed-refs".to_string()), branch].into_iter().flatten() {
        if std::path::Path::new(&p).exists() {
            println!("cargo:rerun-if-changed={p}");
        }
    }
    println!("cargo:rerun-if-changed=build.rs");
}
