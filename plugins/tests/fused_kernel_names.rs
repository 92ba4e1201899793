//! A fused kernel registered for a combination of parts that does not exist (a misspelt part
//! name) is an error when the registry is built, naming the kernel and the missing parts,
//! rather than a kernel that is never picked. A test binary of its own: the bad kernel below
//! is linked into every registry built here.

use demcal_core::contact::{ContactLaw, ContactSpec, FusedKernel};
use demcal_core::registry::Registry;
use std::sync::Arc;

fn never_built(_: &ContactSpec) -> demcal_core::Result<Arc<dyn ContactLaw>> {
    unreachable!("a kernel for parts that do not exist is never built")
}

inventory::submit! {
    FusedKernel { normal: "hertz", damping: "tsuji", tangential: "mindlinn", rolling: Some("rolling_typo"), build: never_built }
}

#[test]
fn a_fused_kernel_for_unregistered_parts_is_refused_by_name() {
    demcal_plugins::link();
    let err = Registry::from_inventory().err().expect("the registry must refuse the kernel").to_string();
    println!("{err}");
    assert!(err.contains("`hertz+tsuji+mindlinn+rolling_typo`"), "names the kernel: {err}");
    assert!(err.contains("tangential law `mindlinn`") && err.contains("rolling law `rolling_typo`"), "names the missing parts: {err}");
    assert!(!err.contains("`hertz`") && !err.contains("law `tsuji`"), "names only the missing parts: {err}");
}
