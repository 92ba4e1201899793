//! Fused kernels: the common part combinations composed from their concrete types, so the
//! compiler inlines the four parts into one function per combination. The registry picks one
//! whenever a contact spec names exactly its parts (`Registry::build_law`); the numbers are the
//! same, bit for bit, as the parts called through their trait objects (tested in
//! `tests/fused.rs`), only faster. A combination whose parts all have lane forms registers with
//! `lanes!` (the vectorized pair loop of [`crate::lanes`]), any other with `fused!`: one line.

use crate::damping::{LinearViscous, Tsuji};
use crate::hertz::Hertz;
use crate::lanes::LanesLaw;
use crate::tangential::Mindlin;
use crate::{dmt, eepa, hertz, jkr, linear, rolling, tangential};
use demcal_core::contact::{Composed, ContactLaw, ContactSpec, FusedKernel, NoRolling};
use demcal_core::params::Params;
use demcal_core::Result;
use std::sync::Arc;

macro_rules! fused {
    ($fn_name:ident, $normal:literal => $make_n:expr, $damping:literal => $d:expr, $tangential:literal => $make_t:expr, None) => {
        fn $fn_name(spec: &ContactSpec) -> Result<Arc<dyn ContactLaw>> {
            let law: Composed<_, _, _, NoRolling> =
                Composed::fused(spec.clone(), Arc::new($make_n(&spec.normal.params)?), Arc::new($d), Arc::new($make_t(&spec.tangential.params)?), None)?;
            Ok(Arc::new(law))
        }
        inventory::submit! {
            FusedKernel { normal: $normal, damping: $damping, tangential: $tangential, rolling: None, build: $fn_name }
        }
    };
    ($fn_name:ident, $normal:literal => $make_n:expr, $damping:literal => $d:expr, $tangential:literal => $make_t:expr, $rolling:literal => $make_r:expr) => {
        fn $fn_name(spec: &ContactSpec) -> Result<Arc<dyn ContactLaw>> {
            let rolling_params = &spec.rolling.as_ref().expect("a fused kernel with rolling is chosen only for a spec with rolling").params;
            let law = Composed::fused(
                spec.clone(),
                Arc::new($make_n(&spec.normal.params)?),
                Arc::new($d),
                Arc::new($make_t(&spec.tangential.params)?),
                Some(Arc::new($make_r(rolling_params)?)),
            )?;
            Ok(Arc::new(law))
        }
        inventory::submit! {
            FusedKernel { normal: $normal, damping: $damping, tangential: $tangential, rolling: Some($rolling), build: $fn_name }
        }
    };
}

/// A combination whose parts all have lane forms ([`crate::lanes`]), without rolling: the
/// vectorized pair loop, the fused scalar kernel for everything else.
macro_rules! lanes {
    ($fn_name:ident, $normal:literal => $make_n:expr, $damping:literal => $d:expr, $tangential:literal => $make_t:expr) => {
        fn $fn_name(spec: &ContactSpec) -> Result<Arc<dyn ContactLaw>> {
            Ok(Arc::new(LanesLaw::new(spec, $make_n(&spec.normal.params)?, $d, $make_t(&spec.tangential.params)?)?))
        }
        inventory::submit! {
            FusedKernel { normal: $normal, damping: $damping, tangential: $tangential, rolling: None, build: $fn_name }
        }
    };
}

fn mindlin(_: &Params) -> Result<Mindlin> {
    Ok(Mindlin)
}

/// hertz + tsuji + mindlin in lanes.
pub type HertzMindlinLanes = LanesLaw<Hertz, Tsuji, Mindlin>;

lanes!(hertz_tsuji_mindlin, "hertz" => hertz::make, "tsuji" => Tsuji, "mindlin" => mindlin);
fused!(hertz_tsuji_mindlin_a, "hertz" => hertz::make, "tsuji" => Tsuji, "mindlin" => mindlin, "constant_torque" => rolling::make_a);
fused!(hertz_tsuji_mindlin_c, "hertz" => hertz::make, "tsuji" => Tsuji, "mindlin" => mindlin, "epsd" => rolling::make_c);
lanes!(jkr_tsuji_mindlin, "jkr" => jkr::make, "tsuji" => Tsuji, "mindlin" => mindlin);
fused!(jkr_tsuji_mindlin_a, "jkr" => jkr::make, "tsuji" => Tsuji, "mindlin" => mindlin, "constant_torque" => rolling::make_a);
fused!(jkr_tsuji_mindlin_c, "jkr" => jkr::make, "tsuji" => Tsuji, "mindlin" => mindlin, "epsd" => rolling::make_c);
fused!(dmt_tsuji_mindlin, "dmt" => dmt::make, "tsuji" => Tsuji, "mindlin" => mindlin, None);
fused!(eepa_tsuji_scaled, "eepa" => eepa::make, "tsuji" => Tsuji, "mindlin_scaled" => eepa::make_scaled, None);
fused!(linear_spring_dashpot, "linear_spring" => linear::make, "linear_viscous" => LinearViscous, "linear_history" => tangential::make_linear, None);
fused!(walton_braun, "linear_hysteretic" => eepa::make_linear, "linear_viscous" => LinearViscous, "linear_history" => tangential::make_linear, None);
