//! Named compositions of parts.

use demcal_core::registry::{PresetParts, Registration, StaticBuilder};

inventory::submit! {
    Registration {
        name: "hertz_mindlin",
        description: "Hertz-Mindlin (no slip) with Tsuji damping: hertz + tsuji + mindlin (EDEM's default)",
        params: &[],
        builder: StaticBuilder::Preset(PresetParts { normal: "hertz", damping: "tsuji", tangential: "mindlin", rolling: None }),
    }
}

inventory::submit! {
    Registration {
        name: "linear_spring_dashpot",
        description: "linear spring-dashpot: linear_spring + linear_viscous + linear_history",
        params: &[],
        builder: StaticBuilder::Preset(PresetParts { normal: "linear_spring", damping: "linear_viscous", tangential: "linear_history", rolling: None }),
    }
}

inventory::submit! {
    Registration {
        name: "hertz_mindlin_jkr",
        description: "Hertz-Mindlin with JKR cohesion (the thesis's model, Eq. 4.1-4.11): jkr + tsuji + mindlin; set surface_energy_j_m2",
        params: &[],
        builder: StaticBuilder::Preset(PresetParts { normal: "jkr", damping: "tsuji", tangential: "mindlin", rolling: None }),
    }
}

inventory::submit! {
    Registration {
        name: "hertz_mindlin_dmt",
        description: "Hertz-Mindlin with DMT cohesion: dmt + tsuji + mindlin; set surface_energy_j_m2",
        params: &[],
        builder: StaticBuilder::Preset(PresetParts { normal: "dmt", damping: "tsuji", tangential: "mindlin", rolling: None }),
    }
}

inventory::submit! {
    Registration {
        name: "hertz_mindlin_eepa",
        description: "EEPA elasto-plastic adhesion with Tsuji damping and scaled Mindlin friction: eepa + tsuji + mindlin_scaled; set plasticity_ratio, surface_energy_j_m2, stiffness_multiplier",
        params: &[],
        builder: StaticBuilder::Preset(PresetParts { normal: "eepa", damping: "tsuji", tangential: "mindlin_scaled", rolling: None }),
    }
}

inventory::submit! {
    Registration {
        name: "walton_braun",
        description: "Walton-Braun linear hysteretic spring (thesis section 8): linear_hysteretic + linear_viscous + linear_history; set plasticity_ratio",
        params: &[],
        builder: StaticBuilder::Preset(PresetParts { normal: "linear_hysteretic", damping: "linear_viscous", tangential: "linear_history", rolling: None }),
    }
}
