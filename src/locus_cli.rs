//! `demcal locus evaluate`.
pub fn evaluate(_path: &std::path::Path, _json: bool, _fit_with_preshear: bool) -> Result<String, String> {
    Err("not yet".into())
}
