//! Throughput of the peer-comparison reference problem (`bench/compare-peers`): N spheres
//! (d ~ N(2 mm, 0.2 mm) truncated at 2 sigma, rho = 1000 kg/m^3, E = 1.82e7 Pa, nu = 0.3 so
//! E' = 1e7 Pa for a pair, e = 0.9 with Tsuji damping, mu = 0.4) from a lattice (spacing
//! 2.5 mm, 25 layers) settled under gravity on a flat wall of the same material in a box
//! periodic in x and y, then timed over a number of steps at dt = 8e-6 s with a 0.4 mm skin.
//!
//! Settling uses the same physics and dt as the timed run and stops at the first check (every
//! `--settle-check` steps) where the kinetic energy per particle, translational plus rotational,
//! is below `--settle-ke` J (default 1e-12 J), or at `--settle-max` steps. The peers' inputs
//! written by `bench/compare-peers` apply the same protocol.
//!
//! ```text
//! cargo run --release -p demcal-plugins --example throughput -- \
//!     [--n 10000] [--steps 10000] [--threads 1,2] [--repeats 1] [--variant base|jkr|rolling|capsule|cell|flodex]
//!     [--contact TOML] [--settle-ke 1e-12] [--settle-check 1000] [--settle-max 300000]
//!     [--write-lammps-data FILE] [--write-liggghts-data FILE] [--write-only]
//!     [--write-settled FILE] [--json] [--verbose] [--jitter 5e-5]
//!     [--tile 2,4] [--resettle 2000] [--checkpoint FILE] [--pair-outputs] [--no-pair-skip | --pair-skip off|where-pays|always] [--linearity ROUNDS]
//!     [--layered] [--sorted] [--sort-every 1000]
//!     [--paired base,capsule,cell,flodex --rounds R [--checkpoint-dir DIR]]
//! ```
//!
//! Geometry variants (the base law): `capsule`, the same N spheres as N / 5 rotation-locked
//! capsules of five spheres, A_r = 2 (Fig. 6.13), one per 5 mm cell of a lattice with the
//! sphere lattice's footprint, diameters from the reference distribution, axes uniform on the
//! sphere (seed 3); `cell`, the sphere lattice between the ring shear cell's finned plates (a
//! floor with five fins 3 mm high, 1 mm thick across the box, and a finned lid on a servo at
//! 500 Pa); `flodex`, the sphere lattice in a 72 mm cylinder standing on an orifice plate whose
//! 16 mm hole the stopper closes. `--paired A,B,...` times the settled beds of the listed variants
//! side by side (each settled once into `DIR/<variant>-<N>.ck`, default `bench/work/paired`):
//! `--rounds R` rounds of `--steps` steps per variant and thread count, the order rotated every
//! round; it prints each variant's median sphere-steps per second and phases, the median of the
//! paired ratios to the first variant per thread count and each variant's speed-up, with their
//! distribution-free 95% intervals.
//!
//! The timed runs keep no per-pair outputs (`Simulation::set_record_pair_outputs(false)`; the
//! peers keep no per-pair forces either unless a compute asks); `--pair-outputs` keeps them, as
//! a simulation does by default. `--no-pair-skip` (`--pair-skip off`) makes the pair loops test
//! every listed pair (`Simulation::set_pair_skipping(PairSkipping::Off)`), `--pair-skip always`
//! keeps the pair-level skin on where it would back off; the default is `where-pays`. The bits
//! are the same either way, and `--verbose` prints a hash of them with the phases.
//!
//! `--checkpoint FILE` restores the settled bed from FILE when it exists (and holds this N and
//! contact model) instead of settling it, and writes it there after settling otherwise: for
//! repeated timings of one bed while working on the engine.
//!
//! The lattice centres are shifted in x and y by a uniform offset in [-jitter, jitter] (default
//! 0.05 mm, seed 2): on the exact lattice the spheres would fall in columns that never touch.
//! Positional arguments `N steps threads contact` (the old form) are still accepted.
//! `--write-lammps-data` / `--write-liggghts-data` write the initial particle list (ids, types,
//! diameters, densities, positions) so that every code starts from the same lattice and the same
//! diameters, in the variant's box and place (the Flodex's lattice centred on the cylinder's
//! axis); `--write-only` exits after writing them. `--write-settled` writes the settled bed as
//! a LAMMPS-style text dump (`ITEM: ATOMS id x y z radius`). `--json` prints one JSON object per
//! line, one per timed run, on stdout.
//!
//! `--tile 2,4` (the 40,000 and 160,000 sizes without settling them from their lattices): after
//! the settled N-sphere bed is timed, it is copied K x K times in x and y into the box K times
//! wider for each listed K (each factor tiling the previous stage's bed) and timed again, which is
//! a settled bed of K^2 N spheres because the box is periodic in x and y (every contact across
//! a periodic face becomes the same contact between neighbouring copies). Positions and
//! velocities are copied; the tangential history starts at zero, so `--resettle` steps (default
//! 2,000) let it build up before timing. Memory: each timed run reports the peak resident set
//! (VmHWM) minus that at the start of the process (nothing allocated yet), per particle.
//!
//! `--layered` stores each tiled bed layer by layer across the whole box, as the bed settled from
//! the wide lattice would be, instead of tile by tile: its neighbours a layer apart lie a wide
//! layer apart in memory, and the pair list runs it in its column order (`PairList::slots`).
//! `--sorted` renumbers each tiled bed in that order once (`Simulation::sort_particles_spatially`)
//! before it is resettled. `--sort-every S` (default 1000, as `demcal run`; 0 = never) is the
//! engine's periodic sort (`Settings::sort_every`, LAMMPS's `atom_modify sort`, whose default is
//! also 1000 steps): a bed built here whose list would run in column slots is sorted at its
//! first step, and again at the first such rebuild S steps after the last sort, so a `--layered`
//! bed runs in storage order unless `--sort-every 0` leaves it to the column slots.
//!
//! `--linearity ROUNDS` (with `--tile K`): the settled bed and its K x K tiling, each at every
//! `--threads` count, are kept side by side and timed in turn, `ROUNDS` times each (the order
//! rotated every round), the small bed for `--steps` steps and the tiled one for as many
//! particle-steps. It prints the median of the paired ratios of particle-steps per second,
//! tiled / small per thread count and each further thread count / the first per bed (the
//! speed-up), with their distribution-free 95% intervals. On a VM whose speed wanders by tens
//! of percent over minutes, two runs minutes apart measure the VM as much as the engine;
//! paired rounds seconds long do not.

use demcal_core::contact::ContactSpec;
use demcal_core::domain::Domain;
use demcal_core::insertion::{seeded_rng, SizeDistribution};
use demcal_core::material::Material;
use demcal_core::math::Vec3;
use demcal_core::particles::SphereSpec;
use demcal_core::registry::Registry;
use demcal_core::scene::SceneBuilder;
use demcal_core::simulation::{PairSkipping, Settings, Simulation};
use demcal_core::walls::{WallBody, WallMotion, WallShape};
use rand::Rng as _;
use std::fmt::Write as _;
use std::time::Instant;

/// The process's allocator policy, shared with the CLI.
#[path = "../../src/memory.rs"]
mod memory;

#[path = "../benches/support/paired.rs"]
mod paired;

const SPACING: f64 = 2.5e-3;
const LAYERS_PER_10K: usize = 25;
const DENSITY: f64 = 1000.0;
/// Height of the lowest lattice centre above half a spacing (keeps the largest sphere clear of the floor).
const LIFT: f64 = 1.2e-3;
/// Head room above the top layer.
const HEAD: f64 = 0.01;

struct Options {
    n: usize,
    steps: u64,
    threads: Vec<usize>,
    repeats: usize,
    variant: String,
    contact: Option<String>,
    settle_ke: f64,
    settle_check: u64,
    settle_max: u64,
    lammps_data: Option<String>,
    liggghts_data: Option<String>,
    write_only: bool,
    settled: Option<String>,
    json: bool,
    verbose: bool,
    jitter: f64,
    tiles: Vec<usize>,
    resettle: u64,
    checkpoint: Option<String>,
    /// Paired rounds of `--linearity` and `--paired` (0: neither).
    rounds: usize,
    layered: bool,
    sorted: bool,
    sort_every: u64,
    pair_outputs: bool,
    pair_skip: PairSkipping,
    /// `--paired`: variants timed side by side against the first.
    paired: Vec<String>,
    checkpoint_dir: Option<String>,
}

fn usage(msg: &str) -> ! {
    eprintln!("throughput: {msg}");
    eprintln!("usage: throughput [--n N] [--steps S] [--threads 1,2] [--repeats K] [--variant base|jkr|rolling|capsule|cell|flodex] [--contact TOML] [--settle-ke J] [--settle-check S] [--settle-max S] [--write-lammps-data FILE] [--write-liggghts-data FILE] [--write-only] [--write-settled FILE] [--json] [--verbose] [--jitter M] [--tile K,...] [--resettle S] [--checkpoint FILE] [--pair-outputs] [--no-pair-skip | --pair-skip off|where-pays|always] [--linearity ROUNDS] [--layered] [--sorted] [--sort-every S] [--paired A,B,... --rounds R] [--checkpoint-dir DIR]");
    std::process::exit(2)
}

fn parse_args() -> Options {
    let mut o = Options {
        n: 10_000,
        steps: 10_000,
        threads: vec![1],
        repeats: 1,
        variant: "base".into(),
        contact: None,
        settle_ke: 1e-12,
        settle_check: 1000,
        settle_max: 300_000,
        lammps_data: None,
        liggghts_data: None,
        write_only: false,
        settled: None,
        json: false,
        verbose: false,
        jitter: 5e-5,
        tiles: Vec::new(),
        resettle: 2000,
        checkpoint: None,
        rounds: 0,
        layered: false,
        sorted: false,
        sort_every: 1000,
        pair_outputs: false,
        pair_skip: PairSkipping::WherePays,
        paired: Vec::new(),
        checkpoint_dir: None,
    };
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut positional = Vec::new();
    let mut i = 0;
    while i < args.len() {
        let a = args[i].as_str();
        let mut value = || -> String {
            i += 1;
            args.get(i).cloned().unwrap_or_else(|| usage(&format!("{a} needs a value")))
        };
        fn num<T: std::str::FromStr>(flag: &str, s: String) -> T {
            s.parse().unwrap_or_else(|_| usage(&format!("bad value `{s}` for {flag}")))
        }
        match a {
            "--n" => o.n = num(a, value()),
            "--steps" => o.steps = num(a, value()),
            "--threads" => o.threads = value().split(',').map(|t| num(a, t.trim().to_string())).collect(),
            "--repeats" => o.repeats = num(a, value()),
            "--variant" => o.variant = value(),
            "--contact" => o.contact = Some(value()),
            "--settle-ke" => o.settle_ke = num(a, value()),
            "--settle-check" => o.settle_check = num(a, value()),
            "--settle-max" => o.settle_max = num(a, value()),
            "--write-lammps-data" => o.lammps_data = Some(value()),
            "--write-liggghts-data" => o.liggghts_data = Some(value()),
            "--write-only" => o.write_only = true,
            "--write-settled" => o.settled = Some(value()),
            "--json" => o.json = true,
            "--verbose" => o.verbose = true,
            "--pair-outputs" => o.pair_outputs = true,
            "--no-pair-skip" => o.pair_skip = PairSkipping::Off,
            "--pair-skip" => {
                o.pair_skip = match value().as_str() {
                    "off" => PairSkipping::Off,
                    "where-pays" => PairSkipping::WherePays,
                    "always" => PairSkipping::Always,
                    other => usage(&format!("--pair-skip {other}: expected off, where-pays or always")),
                }
            }
            "--jitter" => o.jitter = num(a, value()),
            "--tile" => o.tiles = value().split(',').map(|t| num(a, t.trim().to_string())).collect(),
            "--resettle" => o.resettle = num(a, value()),
            "--checkpoint" => o.checkpoint = Some(value()),
            "--linearity" => o.rounds = num(a, value()),
            "--layered" => o.layered = true,
            "--sorted" => o.sorted = true,
            "--sort-every" => o.sort_every = num(a, value()),
            "--paired" => o.paired = value().split(',').map(|v| v.trim().to_string()).filter(|v| !v.is_empty()).collect(),
            "--rounds" => o.rounds = num(a, value()),
            "--checkpoint-dir" => o.checkpoint_dir = Some(value()),
            "-h" | "--help" => usage("help"),
            s if s.starts_with("--") => usage(&format!("unknown flag {s}")),
            _ => positional.push(args[i].clone()),
        }
        i += 1;
    }
    // The old positional form: N steps threads contact.
    if let Some(s) = positional.first() {
        o.n = num_pos(s);
    }
    if let Some(s) = positional.get(1) {
        o.steps = num_pos(s);
    }
    if let Some(s) = positional.get(2) {
        o.threads = vec![num_pos(s)];
    }
    if let Some(s) = positional.get(3) {
        o.contact = Some(s.clone());
    }
    if o.threads.is_empty() || o.repeats == 0 || o.settle_check == 0 || o.tiles.contains(&0) {
        usage("threads, repeats, settle-check and tile must be positive");
    }
    o
}

fn num_pos<T: std::str::FromStr>(s: &str) -> T {
    s.parse().unwrap_or_else(|_| usage(&format!("bad positional argument `{s}`")))
}

/// The contact TOML fragment of a variant.
fn variant_contact(variant: &str) -> String {
    match variant {
        "base" => "type = \"hertz_mindlin\"".into(),
        // Hysteretic: the bond forms at first touch and breaks at -delta_c, as LAMMPS's jkr does.
        "jkr" => "type = \"hertz_mindlin_jkr\"\nnormal = { type = \"jkr\", surface_energy_j_m2 = 0.05, hysteretic = true }".into(),
        "rolling" => "type = \"hertz_mindlin\"\nrolling = { type = \"epsd\" }".into(),
        // The geometry variants run the base law.
        "capsule" | "cell" | "flodex" => "type = \"hertz_mindlin\"".into(),
        other => usage(&format!("unknown variant `{other}` (base, jkr, rolling, capsule, cell, flodex)")),
    }
}

/// The share of the listed pairs the pair loops skipped untested, known out of reach, over the
/// steps since the timings were reset (percent).
fn skipped_percent(sim: &Simulation) -> f64 {
    100.0 * sim.timings.pairs_skipped as f64 / sim.timings.pairs_listed.max(1) as f64
}

/// FNV-1a over the bits of every position, velocity and angular velocity: equal hashes after
/// the same steps say an engine change left the trajectory as it was, to the bit.
fn state_bits(sim: &Simulation) -> u64 {
    let p = sim.particles();
    let words = p.position.iter().chain(&p.velocity).chain(&p.angular_velocity).flat_map(|v| v.iter().map(|x| x.to_bits()));
    words.fold(0xcbf29ce484222325u64, |h, x| (h ^ x).wrapping_mul(0x100000001b3))
}

/// The reference lattice: (side, layers) for N spheres, 20 x 20 x 25 at N = 10,000; the box grows in x and y.
fn lattice(n: usize) -> (usize, usize) {
    let side = ((n as f64 / LAYERS_PER_10K as f64).sqrt()).ceil() as usize;
    (side, n.div_ceil(side * side))
}

/// The initial particle list: positions and radii, lattice order, diameters from seed 1. Each
/// centre is shifted in x and y by a uniform offset in [-jitter, jitter] (seed 2): on an exact
/// lattice the spheres fall in vertical columns that never touch their neighbours (spacing
/// 2.5 mm > the largest diameter 2.4 mm) and the "bed" stays 400 stacks. jitter <= 0.05 mm keeps
/// every initial gap open.
fn initial_particles(n: usize, jitter: f64) -> Vec<(Vec3, f64)> {
    let (side, layers) = lattice(n);
    let sizes = SizeDistribution::Normal { mean: 2e-3, std: 2e-4, truncate_sigmas: 2.0 };
    let mut rng = seeded_rng(1);
    let mut shifts = seeded_rng(2);
    let uniform = rand::distributions::Uniform::new_inclusive(-jitter, jitter);
    let mut out = Vec::with_capacity(n);
    'fill: for z in 0..layers {
        for y in 0..side {
            for x in 0..side {
                if out.len() == n {
                    break 'fill;
                }
                let radius = 0.5 * sizes.sample(&mut rng);
                let (dx, dy) = if jitter > 0.0 { (shifts.sample(uniform), shifts.sample(uniform)) } else { (0.0, 0.0) };
                let pos = Vec3::new((x as f64 + 0.5) * SPACING + dx, (y as f64 + 0.5) * SPACING + dy, (z as f64 + 0.5) * SPACING + LIFT);
                out.push((pos, radius));
            }
        }
    }
    out
}

fn box_size(n: usize) -> Vec3 {
    let (side, layers) = lattice(n);
    let l = side as f64 * SPACING;
    Vec3::new(l, l, layers as f64 * SPACING + HEAD)
}

/// A LAMMPS data file for `atom_style sphere` (LAMMPS) / `granular` (LIGGGHTS): `id type diameter density x y z`.
/// The sphere lattice for the peers, in the geometry's box (`domain`) and place (`shift`): the
/// periodic box, or the Flodex's, the lattice centred on the cylinder's axis.
fn write_data(path: &str, particles: &[(Vec3, f64)], domain: &Domain, shift: Vec3, style_comment: bool) {
    let mut s = String::new();
    let _ = writeln!(s, "demcal throughput reference problem: {} spheres, lattice spacing {SPACING} m, seed 1\n", particles.len());
    let _ = writeln!(s, "{} atoms", particles.len());
    let _ = writeln!(s, "1 atom types\n");
    let (lo, hi) = (domain.lo, domain.hi);
    let _ = writeln!(s, "{:.17e} {:.17e} xlo xhi", lo.x, hi.x);
    let _ = writeln!(s, "{:.17e} {:.17e} ylo yhi", lo.y, hi.y);
    let _ = writeln!(s, "{:.17e} {:.17e} zlo zhi\n", lo.z, hi.z);
    let _ = writeln!(s, "{}\n", if style_comment { "Atoms # sphere" } else { "Atoms" });
    for (k, (p, r)) in particles.iter().enumerate() {
        let p = p + shift;
        let _ = writeln!(s, "{} 1 {:.17e} {DENSITY} {:.17e} {:.17e} {:.17e}", k + 1, 2.0 * r, p.x, p.y, p.z);
    }
    write_atomic(path, &s);
}

/// The capsule bed for LAMMPS (`atom_style sphere` with `fix property/atom mol`): the member
/// spheres as atoms, each capsule one molecule (`fix rigid ... molecule`), densities such that
/// each body's mass is demcal's clump mass.
fn write_capsule_data(path: &str, capsules: &[(Vec3, f64, demcal_core::math::Quat)], hi: Vec3) {
    let members = capsule_members(capsules);
    let mut s = String::new();
    let _ = writeln!(
        s,
        "demcal throughput capsule bed: {} capsules of {CAPSULE_SPHERES} spheres (A_r = {CAPSULE_ASPECT_RATIO}), {} spheres, seeds 1 and 3\n",
        capsules.len(),
        members.len()
    );
    let _ = writeln!(s, "{} atoms", members.len());
    let _ = writeln!(s, "1 atom types\n");
    let _ = writeln!(s, "0 {:.17e} xlo xhi", hi.x);
    let _ = writeln!(s, "0 {:.17e} ylo yhi", hi.y);
    let _ = writeln!(s, "0 {:.17e} zlo zhi\n", hi.z);
    let _ = writeln!(s, "Atoms # sphere\n");
    for (k, (p, r, _, rho)) in members.iter().enumerate() {
        let _ = writeln!(s, "{} 1 {:.17e} {:.17e} {:.17e} {:.17e} {:.17e}", k + 1, 2.0 * r, rho, p.x, p.y, p.z);
    }
    let _ = writeln!(s, "\nMolecules\n");
    for (k, (_, _, body, _)) in members.iter().enumerate() {
        let _ = writeln!(s, "{} {}", k + 1, body + 1);
    }
    write_atomic(path, &s);
}

fn write_settled(path: &str, sim: &Simulation, hi: Vec3) {
    let p = sim.particles();
    let mut s = String::new();
    let _ = writeln!(s, "ITEM: TIMESTEP\n{}\nITEM: NUMBER OF ATOMS\n{}", sim.step_count(), p.len());
    let _ = writeln!(s, "ITEM: BOX BOUNDS pp pp ff\n0 {:e}\n0 {:e}\n0 {:e}", hi.x, hi.y, hi.z);
    let _ = writeln!(s, "ITEM: ATOMS id x y z radius");
    for i in 0..p.len() {
        let x = sim.state.domain.wrap(p.position[i]);
        let _ = writeln!(s, "{} {:.12e} {:.12e} {:.12e} {:.12e}", p.id[i] + 1, x.x, x.y, x.z, p.radius[i]);
    }
    write_atomic(path, &s);
}

fn write_atomic(path: &str, text: &str) {
    demcal_core::io::write_atomic(std::path::Path::new(path), text.as_bytes()).unwrap_or_else(|e| panic!("cannot write {path}: {e}"));
}

/// What a variant fills its box with and which walls bound it.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Geometry {
    /// The reference problem: periodic in x and y over a flat floor.
    Periodic,
    /// The periodic box between the ring shear cell's finned plates: a floor with
    /// [`CELL_FINS`] fins across the box and a finned top plate on a servo at [`CELL_STRESS_PA`].
    Cell,
    /// The Flodex: the lattice inside a cylinder of radius [`FLODEX_RADIUS`], standing on an
    /// orifice plate whose hole (radius [`FLODEX_HOLE_RADIUS`]) is closed by the stopper below.
    Flodex,
}

/// The ring shear cell's fins (rigs/src/ring_shear/cell.rs at d = 2 mm): height 1.5 d,
/// thickness 0.5 d, five per plate (pitch 5 d across the 50 mm box).
const CELL_FINS: usize = 5;
const FIN_HEIGHT: f64 = 3e-3;
const FIN_THICKNESS: f64 = 1e-3;
/// The top plate's normal stress (Pa), of the order of the cell's lowest pre-shear stress.
const CELL_STRESS_PA: f64 = 500.0;
/// The Flodex cylinder holds the whole 50 mm lattice (half diagonal 35.4 mm).
const FLODEX_RADIUS: f64 = 0.036;
const FLODEX_HOLE_RADIUS: f64 = 0.008;
const FLODEX_STOPPER_GAP: f64 = 1e-3;
/// Capsules of the `capsule` variant: five spheres, A_r = 2 (Fig. 6.13), rotation-locked, one
/// per cell of twice the lattice spacing.
const CAPSULE_SPHERES: usize = 5;
const CAPSULE_ASPECT_RATIO: f64 = 2.0;

fn geometry(variant: &str) -> Geometry {
    match variant {
        "cell" => Geometry::Cell,
        "flodex" => Geometry::Flodex,
        _ => Geometry::Periodic,
    }
}

/// The scene's domain for the sphere lattice of `n` spheres (or the capsule lattice of the same
/// footprint), `height` the lattice's top.
fn domain_of(g: Geometry, hi: Vec3) -> Domain {
    match g {
        Geometry::Periodic => Domain::new(Vec3::zeros(), hi, [true, true, false]),
        Geometry::Cell => Domain::new(Vec3::zeros(), Vec3::new(hi.x, hi.y, hi.z + 2.0 * FIN_HEIGHT + 4e-3), [true, true, false]),
        Geometry::Flodex => {
            let r = FLODEX_RADIUS + 4e-3;
            Domain::new(Vec3::new(-r, -r, -FLODEX_STOPPER_GAP - 4e-3), Vec3::new(r, r, hi.z), [false, false, false])
        }
    }
}

/// Where the lattice of the periodic problem goes in a geometry: raised over the cell's fins,
/// centred on the Flodex cylinder's axis.
fn lattice_shift(g: Geometry, hi: Vec3) -> Vec3 {
    match g {
        Geometry::Periodic => Vec3::zeros(),
        Geometry::Cell => Vec3::new(0.0, 0.0, FIN_HEIGHT),
        Geometry::Flodex => Vec3::new(-0.5 * hi.x, -0.5 * hi.y, 0.0),
    }
}

type Primitives = Vec<(WallShape, Vec3, &'static str)>;

/// The wall bodies of a geometry.
fn walls(g: Geometry, domain: &Domain) -> Vec<(WallBody, Primitives)> {
    let l = domain.length();
    match g {
        Geometry::Periodic => vec![(WallBody::new("floor", WallMotion::Fixed), vec![(WallShape::infinite_plane(Vec3::z()), Vec3::zeros(), "m")])],
        Geometry::Cell => {
            let pitch = l.x / CELL_FINS as f64;
            let half_fin = Vec3::new(0.5 * FIN_THICKNESS, l.y, 0.5 * FIN_HEIGHT);
            let top0 = domain.hi.z - 2e-3;
            let mut bottom = vec![(WallShape::infinite_plane(Vec3::z()), Vec3::zeros(), "m")];
            let mut top = vec![(WallShape::infinite_plane(-Vec3::z()), Vec3::new(0.5 * l.x, 0.5 * l.y, top0), "m")];
            for k in 0..CELL_FINS {
                let x = (k as f64 + 0.5) * pitch;
                bottom.push((WallShape::Box { half: half_fin }, Vec3::new(x, 0.5 * l.y, 0.5 * FIN_HEIGHT), "m"));
                top.push((WallShape::Box { half: half_fin }, Vec3::new((x + 0.5 * pitch) % l.x, 0.5 * l.y, top0 - 0.5 * FIN_HEIGHT), "m"));
            }
            // The cell's servo gains (rigs/src/ring_shear/cell.rs) for a 30 mm bed of E' = 1e7 Pa
            // at dt = 8e-6 s; it closes in on the bed at 0.1 m/s.
            let force = CELL_STRESS_PA * l.x * l.y;
            let kp = 0.25 * CELL_STRESS_PA * 0.03 / (1e7 * 8e-6);
            let servo = demcal_core::walls::Servo::new(-Vec3::z(), force, kp, kp / (400.0 * 8e-6), 0.1, 200);
            vec![(WallBody::new("bottom", WallMotion::Fixed), bottom), (WallBody::new("top", WallMotion::Servo(servo)), top)]
        }
        Geometry::Flodex => {
            let r = FLODEX_RADIUS;
            let h = domain.hi.z;
            vec![
                (
                    WallBody::new("cylinder", WallMotion::Fixed),
                    vec![(WallShape::CylinderInner { axis: Vec3::z(), radius: r, half_length: 0.5 * h }, Vec3::new(0.0, 0.0, 0.5 * h), "m")],
                ),
                (
                    WallBody::new("plate", WallMotion::Fixed),
                    vec![(WallShape::OrificePlate { normal: Vec3::z(), hole_radius: FLODEX_HOLE_RADIUS, outer_radius: r + 2e-3 }, Vec3::zeros(), "m")],
                ),
                (
                    WallBody::new("stopper", WallMotion::Fixed),
                    vec![(
                        WallShape::Plane { normal: Vec3::z(), u: Vec3::x(), half_u: FLODEX_HOLE_RADIUS + 1e-3, half_v: FLODEX_HOLE_RADIUS + 1e-3 },
                        Vec3::new(0.0, 0.0, -FLODEX_STOPPER_GAP),
                        "m",
                    )],
                ),
            ]
        }
    }
}

/// The initial capsules of the `capsule` variant for `n` spheres (n / 5 capsules): centres on a
/// lattice of twice the sphere spacing over the same footprint (10 x 10 per layer at
/// N = 10,000), diameters from the reference distribution (seed 1), axes uniform on the sphere
/// (seed 3). A capsule reaches at most A_r d / 2 = 2.4 mm from its centre, so neighbours 5 mm
/// apart start clear whatever their orientations.
fn initial_capsules(n: usize) -> Vec<(Vec3, f64, demcal_core::math::Quat)> {
    if n % CAPSULE_SPHERES != 0 {
        usage(&format!("the capsule variant needs N divisible by {CAPSULE_SPHERES} (got {n})"));
    }
    let count = n / CAPSULE_SPHERES;
    let side = (lattice(n).0 / 2).max(1);
    let sizes = SizeDistribution::Normal { mean: 2e-3, std: 2e-4, truncate_sigmas: 2.0 };
    let mut rng = seeded_rng(1);
    let mut axes = seeded_rng(3);
    let cell = 2.0 * SPACING;
    let mut out = Vec::with_capacity(count);
    'fill: for z in 0.. {
        for y in 0..side {
            for x in 0..side {
                if out.len() == count {
                    break 'fill;
                }
                let d = sizes.sample(&mut rng);
                let u: f64 = axes.gen_range(-1.0..=1.0);
                let phi: f64 = axes.gen_range(0.0..std::f64::consts::TAU);
                let s = (1.0 - u * u).sqrt();
                let axis = Vec3::new(s * phi.cos(), s * phi.sin(), u);
                let q = demcal_core::math::Quat::rotation_between(&Vec3::z(), &axis)
                    .unwrap_or_else(|| demcal_core::math::Quat::from_axis_angle(&Vec3::x_axis(), std::f64::consts::PI));
                let pos = Vec3::new((x as f64 + 0.5) * cell, (y as f64 + 0.5) * cell, (z as f64 + 0.5) * cell + LIFT);
                out.push((pos, d, q));
            }
        }
    }
    out
}

/// The box of the capsule lattice: the footprint of the sphere lattice, as many 5 mm layers as
/// it takes.
fn capsule_box(n: usize) -> Vec3 {
    let count = n / CAPSULE_SPHERES;
    let side = (lattice(n).0 / 2).max(1);
    let cell = 2.0 * SPACING;
    let layers = count.div_ceil(side * side);
    Vec3::new(side as f64 * cell, side as f64 * cell, layers as f64 * cell + HEAD)
}

/// The capsule shape of diameter `d`.
fn capsule_shape(d: f64) -> demcal_core::clump::ClumpShape {
    demcal_core::clump::ClumpShape::capsule(CAPSULE_SPHERES, CAPSULE_ASPECT_RATIO, d).unwrap()
}

/// The member spheres of the capsules (world centres, radius, capsule index) and the density
/// that gives LAMMPS's rigid bodies, whose mass sums the overlapping member spheres, demcal's
/// clump mass (the density times the union's volume).
fn capsule_members(capsules: &[(Vec3, f64, demcal_core::math::Quat)]) -> Vec<(Vec3, f64, usize, f64)> {
    let mut out = Vec::new();
    for (k, (c, d, q)) in capsules.iter().enumerate() {
        let shape = capsule_shape(*d);
        let spheres: f64 = shape.spheres.iter().map(|s| 4.0 / 3.0 * std::f64::consts::PI * s.radius.powi(3)).sum();
        let density = DENSITY * shape.volume / spheres;
        for s in &shape.spheres {
            out.push((c + q * s.centre, s.radius, k, density));
        }
    }
    out
}

/// The initial particles of a variant: spheres (positions, radii) or capsules.
enum Fill {
    Spheres(Vec<(Vec3, f64)>),
    Capsules(Vec<(Vec3, f64, demcal_core::math::Quat)>),
}

/// The box and the initial particles of `variant` at N = `n`.
fn initial_fill(variant: &str, n: usize, jitter: f64) -> (Vec3, Fill) {
    if variant == "capsule" {
        (capsule_box(n), Fill::Capsules(initial_capsules(n)))
    } else {
        (box_size(n), Fill::Spheres(initial_particles(n, jitter)))
    }
}

/// The reference scene of a geometry over the box `hi` (periodic in x and y unless the Flodex),
/// filled with these particles at rest.
fn build(reg: &Registry, spec: &ContactSpec, g: Geometry, hi: Vec3, threads: usize, sort_every: u64, fill: &Fill) -> Simulation {
    let domain = domain_of(g, hi);
    let m = Material {
        name: "m".into(),
        density_kg_m3: DENSITY,
        youngs_modulus_pa: 1.82e7,
        poisson_ratio: 0.3,
        restitution: 0.9,
        sliding_friction: 0.4,
        rolling_friction: 0.1,
    };
    let settings = Settings { dt: 8e-6, skin: 4e-4, gravity: Vec3::new(0.0, 0.0, -9.81), max_overlap_fraction: 0.3, check_every: 1000, threads, sort_every };
    let mut scene = SceneBuilder::new(domain).material(m).contact(spec.clone()).settings(settings);
    for (body, prims) in walls(g, &domain) {
        scene = scene.wall(body, prims);
    }
    let mut sim = scene.build(reg).unwrap();
    let shift = lattice_shift(g, hi);
    match fill {
        Fill::Spheres(list) => {
            for (pos, radius) in list {
                sim.particles_mut().push(SphereSpec {
                    position: pos + shift,
                    velocity: Vec3::zeros(),
                    radius: *radius,
                    material: 0,
                    density: DENSITY,
                    rotation_locked: false,
                });
            }
            sim.after_particles_changed();
        }
        Fill::Capsules(list) => {
            for (pos, d, q) in list {
                let spec = demcal_core::clump::ClumpSpec {
                    shape: capsule_shape(*d),
                    position: pos + shift,
                    orientation: *q,
                    velocity: Vec3::zeros(),
                    angular_velocity: Vec3::zeros(),
                    material: 0,
                    rotation_locked: true,
                };
                sim.add_clump(&spec).unwrap();
            }
        }
    }
    sim
}

/// The settled bed copied `k x k` times in x and y into the box k times wider (see the module
/// doc), with its velocities and angular velocities.
fn tiled(reg: &Registry, spec: &ContactSpec, sim: &Simulation, hi: Vec3, k: usize, threads: usize, o: &Options) -> Simulation {
    let p = sim.particles();
    let mut list = Vec::with_capacity(p.len() * k * k);
    let mut motion = Vec::with_capacity(p.len() * k * k);
    for ty in 0..k {
        for tx in 0..k {
            let shift = Vec3::new(tx as f64 * hi.x, ty as f64 * hi.y, 0.0);
            for i in 0..p.len() {
                list.push((sim.state.domain.wrap(p.position[i]) + shift, p.radius[i]));
                motion.push((p.velocity[i], p.angular_velocity[i]));
            }
        }
    }
    if o.layered {
        // Layer by layer (bins of about a diameter up, then across), as a bed settled from
        // the wide lattice would be stored.
        let d = 2.4e-3;
        let mut idx: Vec<usize> = (0..list.len()).collect();
        idx.sort_by_key(|&i| {
            let x = list[i].0;
            ((x.z / d) as i64, (x.y / d) as i64, (x.x * 1e6) as i64)
        });
        list = idx.iter().map(|&i| list[i]).collect();
        motion = idx.iter().map(|&i| motion[i]).collect();
    }
    let mut big = build(reg, spec, Geometry::Periodic, Vec3::new(k as f64 * hi.x, k as f64 * hi.y, hi.z), threads, o.sort_every, &Fill::Spheres(list));
    let q = big.particles_mut();
    for (i, (v, w)) in motion.into_iter().enumerate() {
        q.velocity[i] = v;
        q.angular_velocity[i] = w;
    }
    big.after_particles_changed();
    if o.sorted {
        big.sort_particles_spatially();
    }
    big
}

/// `--linearity`: the small and the tiled bed, each at every listed thread count, timed in
/// turn (the order rotated every round); per thread count the median ratio of the tiled bed's
/// particle-steps per second to the small bed's, and per further thread count the speed-up of
/// each bed over the first thread count, each with its 95% interval.
fn linearity(o: &Options, small: &mut Simulation, big: &mut Simulation) {
    let (n_small, n_big) = (small.particles().len(), big.particles().len());
    let steps_big = (o.steps * n_small as u64 / n_big as u64).max(1);
    // One simulation per bed and thread count: (bed, threads index, simulation, steps).
    let mut runs: Vec<(usize, usize, Simulation, u64)> = Vec::new();
    for (t, &threads) in o.threads.iter().enumerate() {
        for (bed, sim, steps) in [(0, &*small, o.steps), (1, &*big, steps_big)] {
            let mut sim = sim.clone();
            sim.set_threads(threads).unwrap();
            sim.set_record_pair_outputs(o.pair_outputs);
            sim.set_pair_skipping(o.pair_skip);
            runs.push((bed, t, sim, steps));
        }
    }
    let rates = paired_rounds(&mut runs.iter_mut().map(|(_, _, sim, steps)| (sim, *steps)).collect::<Vec<_>>(), o.rounds);
    let rate_of = |bed: usize, t: usize| &rates[runs.iter().position(|r| r.0 == bed && r.1 == t).unwrap()];
    let report = |what: &str, label: String, a: &[f64], b: &[f64], extra: serde_json::Value| report_ratio(o, what, &label, a, b, extra);
    for (t, &threads) in o.threads.iter().enumerate() {
        report(
            "linearity",
            format!("linearity, threads = {threads}: N = {n_big} / N = {n_small} ({steps_big} and {} steps a round)", o.steps),
            rate_of(1, t),
            rate_of(0, t),
            serde_json::json!({ "variant": o.variant, "n": [n_big, n_small], "threads": threads, "steps": [steps_big, o.steps] }),
        );
    }
    let base = o.threads[0];
    for (t, &threads) in o.threads.iter().enumerate().skip(1) {
        for (bed, n) in [(0, n_small), (1, n_big)] {
            report(
                "speedup",
                format!("speed-up, N = {n}: {threads} threads / {base}"),
                rate_of(bed, t),
                rate_of(bed, 0),
                serde_json::json!({ "variant": o.variant, "n": n, "threads": [threads, base] }),
            );
        }
    }
}

/// Runs every simulation for its steps in turn, `rounds` times, the order rotated every round
/// (so that the machine's slow and fast spells fall on all of them): each one's particle-steps
/// per second, round by round.
fn paired_rounds(runs: &mut [(&mut Simulation, u64)], rounds: usize) -> Vec<Vec<f64>> {
    let mut rates = vec![Vec::new(); runs.len()];
    for round in 0..rounds {
        for k in 0..runs.len() {
            let k = (k + round) % runs.len();
            let (sim, steps) = &mut runs[k];
            let t = Instant::now();
            sim.run_steps(*steps).unwrap();
            rates[k].push((sim.particles().len() as u64 * *steps) as f64 / t.elapsed().as_secs_f64());
        }
    }
    rates
}

/// The median of the paired ratios of rates `a` to rates `b`, with its distribution-free 95%
/// interval and both medians: a JSON line (with `extra`) or a line of text labelled `label`.
fn report_ratio(o: &Options, what: &str, label: &str, a: &[f64], b: &[f64], extra: serde_json::Value) {
    let median_rate = |r: &[f64]| paired::median_ci(&paired::sorted(r)).0;
    let simd = demcal_plugins::lanes::simd_path().name();
    let (median, lo, hi) = paired::median_ci(&paired::sorted_ratios(a, b));
    if o.json {
        let mut line = serde_json::json!({
            "code": "demcal", "paired": what, "rounds": o.rounds, "ratio_median": median, "ratio_ci95": [lo, hi],
            "particle_steps_per_s_medians": [median_rate(a), median_rate(b)], "simd": simd,
        });
        line.as_object_mut().unwrap().extend(extra.as_object().unwrap().clone());
        println!("{line}");
    } else {
        println!(
            "{label}: median of {} paired rounds {median:.3} [95% {lo:.3}, {hi:.3}] ({:.3} M vs {:.3} M particle-steps/s), lanes {simd}",
            o.rounds,
            median_rate(a) / 1e6,
            median_rate(b) / 1e6
        );
    }
}

/// Peak resident set of this process (VmHWM), bytes; None where /proc is not available.
fn peak_rss_bytes() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    Some(line.split_whitespace().nth(1)?.parse::<f64>().ok()? * 1024.0)
}

fn main() {
    memory::return_large_blocks_to_the_system();
    let rss_empty = peak_rss_bytes();
    let o = parse_args();
    let n = o.n;
    let g = geometry(&o.variant);
    let (hi, fill) = initial_fill(&o.variant, n, o.jitter);
    if (g != Geometry::Periodic || matches!(fill, Fill::Capsules(_))) && !o.tiles.is_empty() {
        usage(&format!("--tile tiles the periodic sphere bed; the {} variant has no tiling", o.variant));
    }
    match &fill {
        Fill::Spheres(particles) => {
            let (domain, shift) = (domain_of(g, hi), lattice_shift(g, hi));
            if let Some(path) = &o.lammps_data {
                write_data(path, particles, &domain, shift, true);
            }
            if let Some(path) = &o.liggghts_data {
                write_data(path, particles, &domain, shift, false);
            }
        }
        Fill::Capsules(list) => {
            if let Some(path) = &o.lammps_data {
                write_capsule_data(path, list, hi);
            }
        }
    }
    if o.write_only {
        return;
    }
    if !o.paired.is_empty() {
        paired_variants(&o);
        return;
    }
    let contact = o.contact.clone().unwrap_or_else(|| variant_contact(&o.variant));
    demcal_plugins::link();
    let reg = Registry::from_inventory().unwrap();
    let spec = reg.resolve_contact(&contact.parse().unwrap_or_else(|e| usage(&format!("bad contact TOML: {e}")))).unwrap();
    let settle_threads = *o.threads.iter().max().unwrap();
    let checkpoint = o.checkpoint.as_deref().map(std::path::Path::new);
    let restored = checkpoint.filter(|p| p.exists()).map(|p| {
        let mut sim = Simulation::load_checkpoint(p, &reg).unwrap_or_else(|e| usage(&format!("cannot restore {}: {e}", p.display())));
        if sim.particles().len() != n || sim.contact_specs()[0] != spec {
            usage(&format!(
                "{} holds another bed ({} spheres, {}); delete it to settle anew",
                p.display(),
                sim.particles().len(),
                sim.contact_specs()[0].label()
            ));
        }
        sim.set_threads(settle_threads).unwrap();
        sim.state.settings.sort_every = o.sort_every;
        sim
    });
    let from_checkpoint = restored.is_some();
    let mut sim = restored.unwrap_or_else(|| build(&reg, &spec, g, hi, settle_threads, o.sort_every, &fill));

    let t = Instant::now();
    let (settle_steps, ke, settled) = if from_checkpoint { (0, sim.kinetic_energy() / n as f64, true) } else { settle(&mut sim, &o) };
    let settle_wall = t.elapsed().as_secs_f64();
    eprintln!(
        "demcal {}: {} in {settle_steps} steps ({settle_wall:.1} s, {settle_threads} threads), KE per particle {ke:.3e} J (bound {:.1e} J), coordination {:.3}",
        o.variant,
        if from_checkpoint {
            "restored settled bed"
        } else if settled {
            "settled"
        } else {
            "NOT settled"
        },
        o.settle_ke,
        sim.coordination_number()
    );
    if let Some(path) = &o.settled {
        write_settled(path, &sim, hi);
    }
    if let (Some(path), false) = (checkpoint, from_checkpoint) {
        sim.save_checkpoint(path).unwrap_or_else(|e| usage(&format!("cannot write {}: {e}", path.display())));
    }
    if o.rounds > 0 {
        let &[k] = &o.tiles[..] else { usage("--linearity takes one --tile factor") };
        let mut big = tiled(&reg, &spec, &sim, hi, k, settle_threads, &o);
        big.run_steps(o.resettle).unwrap();
        linearity(&o, &mut sim, &mut big);
        return;
    }
    // Stage 1 times the settled bed itself; each `--tile` factor then tiles the previous stage's
    // bed up to that factor (2 then 4: 10,000 -> 40,000 -> 160,000) and times it again.
    let mut factor = 1;
    for stage in std::iter::once(1).chain(o.tiles.iter().cloned()) {
        if stage != factor {
            if stage % factor != 0 {
                usage(&format!("each --tile factor must divide the next ({factor} does not divide {stage})"));
            }
            let k = stage / factor;
            let hi_now = Vec3::new(factor as f64 * hi.x, factor as f64 * hi.y, hi.z);
            let big = tiled(&reg, &spec, &sim, hi_now, k, settle_threads, &o);
            drop(std::mem::replace(&mut sim, big));
            factor = stage;
            sim.run_steps(o.resettle).unwrap();
            eprintln!(
                "demcal {}: tiled to {stage} x {stage} copies, N = {}, {} steps to rebuild the history ({} neighbor-list builds), KE per particle {:.3e} J, coordination {:.3}",
                o.variant,
                sim.particles().len(),
                o.resettle,
                sim.state.rebuilds,
                sim.kinetic_energy() / sim.particles().len() as f64,
                sim.coordination_number()
            );
        }
        time_runs(
            &o,
            &mut sim,
            factor,
            rss_empty,
            &serde_json::json!({ "settle_steps": settle_steps, "settle_ke_per_particle_j": ke, "settled": settled, "settle_wall_s": settle_wall }),
        );
    }
}

/// Settles `sim` by the protocol (the first check, every `--settle-check` steps, with the
/// kinetic energy per particle below `--settle-ke`, or `--settle-max` steps): the steps run, the
/// last kinetic energy per particle, and whether it settled.
fn settle(sim: &mut Simulation, o: &Options) -> (u64, f64, bool) {
    let n = sim.particles().len() as f64;
    let t = Instant::now();
    let mut steps = 0;
    loop {
        sim.run_steps(o.settle_check).unwrap();
        steps += o.settle_check;
        let ke = sim.kinetic_energy() / n;
        if o.verbose {
            eprintln!("settle step {steps}: KE per particle {ke:.3e} J, rebuilds {}, {:.1} s", sim.state.rebuilds, t.elapsed().as_secs_f64());
        }
        if ke < o.settle_ke || steps >= o.settle_max {
            return (steps, ke, ke < o.settle_ke);
        }
    }
}

/// The timed runs of one bed: `repeats` runs per thread count, one line (or JSON object) each.
fn time_runs(o: &Options, sim: &mut Simulation, tile: usize, rss_empty: Option<f64>, settle: &serde_json::Value) {
    let n = sim.particles().len();
    for &threads in &o.threads {
        sim.set_threads(threads).unwrap();
        sim.set_record_pair_outputs(o.pair_outputs);
        sim.set_pair_skipping(o.pair_skip);
        for repeat in 0..o.repeats {
            let rebuilds0 = sim.state.rebuilds;
            sim.reset_timings();
            let t = Instant::now();
            sim.run_steps(o.steps).unwrap();
            let wall = t.elapsed().as_secs_f64();
            if o.verbose {
                let tm = sim.timings;
                eprintln!(
                    "  phases (s): integrate {:.3}, neighbor {:.3}, pair {:.3}, wall {:.3}, sum {:.3}, clumps {:.3}; pairs skipped {:.0}%; state bits {:016x}",
                    tm.integrate_s,
                    tm.neighbor_s,
                    tm.pair_s,
                    tm.wall_s,
                    tm.sum_s,
                    tm.clumps_s,
                    skipped_percent(&sim),
                    state_bits(&sim)
                );
            }
            let rebuilds = sim.state.rebuilds - rebuilds0;
            let rate = n as f64 * o.steps as f64 / wall;
            let bytes_per_particle = match (rss_empty, peak_rss_bytes()) {
                (Some(a), Some(b)) => (b - a) / n as f64,
                _ => f64::NAN,
            };
            if o.json {
                let mut line = serde_json::json!({
                    "code": "demcal", "variant": o.variant, "n": n, "steps": o.steps, "procs": threads,
                    "repeat": repeat, "wall_s": wall, "particle_steps_per_s": rate,
                    "rebuilds": rebuilds, "tile": tile, "pair_outputs": o.pair_outputs,
                    "simd": demcal_plugins::lanes::simd_path().name(),
                    "peak_rss_minus_empty_bytes_per_particle": bytes_per_particle,
                });
                line.as_object_mut().unwrap().extend(settle.as_object().unwrap().clone());
                println!("{line}");
            } else {
                println!(
                    "N = {n}, steps = {}, threads = {threads}, wall {wall:.3} s, {:.3} M particle-steps/s, coordination {:.2}, rebuilds {rebuilds}, peak RSS - empty {:.0} B/particle, lanes {}",
                    o.steps,
                    rate / 1e6,
                    sim.coordination_number(),
                    bytes_per_particle,
                    demcal_plugins::lanes::simd_path().name(),
                );
            }
        }
    }
}

/// The settled bed of `variant` at N = `o.n`: restored from `dir/<variant>-<N>.ck` when it is
/// there, settled (on the largest thread count) and saved there otherwise.
fn settled_bed(o: &Options, reg: &Registry, variant: &str, dir: &std::path::Path) -> Simulation {
    let n = o.n;
    let spec = reg.resolve_contact(&variant_contact(variant).parse().unwrap()).unwrap();
    let threads = *o.threads.iter().max().unwrap();
    let path = dir.join(format!("{variant}-{n}.ck"));
    if path.exists() {
        let mut sim = Simulation::load_checkpoint(&path, reg).unwrap_or_else(|e| usage(&format!("cannot restore {}: {e}", path.display())));
        sim.state.settings.sort_every = o.sort_every;
        return sim;
    }
    let (hi, fill) = initial_fill(variant, n, o.jitter);
    let mut sim = build(reg, &spec, geometry(variant), hi, threads, o.sort_every, &fill);
    let t = Instant::now();
    let (steps, ke, settled) = settle(&mut sim, o);
    eprintln!(
        "demcal {variant}: {} in {steps} steps ({:.1} s), KE per particle {ke:.3e} J",
        if settled { "settled" } else { "NOT settled" },
        t.elapsed().as_secs_f64()
    );
    std::fs::create_dir_all(dir).unwrap_or_else(|e| usage(&format!("cannot create {}: {e}", dir.display())));
    sim.save_checkpoint(&path).unwrap_or_else(|e| usage(&format!("cannot write {}: {e}", path.display())));
    sim
}

/// `--paired A,B,...`: the settled bed of every listed variant, at every `--threads` count,
/// timed in turn for `--steps` steps, `--rounds` times (the order rotated every round); per
/// thread count the median ratio of each variant's sphere-steps per second to the first's,
/// per variant the speed-up of each further thread count over the first, each with its 95%
/// interval, and the phases of each variant's runs (summed over the rounds).
fn paired_variants(o: &Options) {
    if o.rounds == 0 {
        usage("--paired needs --rounds R (R >= 1; 20 or more for a 95% interval)");
    }
    demcal_plugins::link();
    let reg = Registry::from_inventory().unwrap();
    let dir = std::path::PathBuf::from(o.checkpoint_dir.clone().unwrap_or_else(|| "bench/work/paired".into()));
    let mut runs: Vec<(usize, usize, Simulation)> = Vec::new();
    for (v, variant) in o.paired.iter().enumerate() {
        let bed = settled_bed(o, &reg, variant, &dir);
        for (t, &threads) in o.threads.iter().enumerate() {
            let mut sim = bed.clone();
            sim.set_threads(threads).unwrap();
            sim.set_record_pair_outputs(o.pair_outputs);
            sim.set_pair_skipping(o.pair_skip);
            sim.reset_timings();
            runs.push((v, t, sim));
        }
    }
    let rates = paired_rounds(&mut runs.iter_mut().map(|(_, _, sim)| (sim, o.steps)).collect::<Vec<_>>(), o.rounds);
    let rate_of = |v: usize, t: usize| &rates[runs.iter().position(|r| r.0 == v && r.1 == t).unwrap()];
    let median_rate = |r: &[f64]| paired::median_ci(&paired::sorted(r)).0;
    let simd = demcal_plugins::lanes::simd_path().name();
    for (v, t, sim) in &runs {
        let tm = sim.timings;
        let total = tm.total_s().max(1e-300);
        let frac = |x: f64| 100.0 * x / total;
        let n = sim.particles().len();
        let wall_touching = sim.state.wall_outputs.iter().filter(|o| o.is_some()).count();
        let line = serde_json::json!({
            "code": "demcal", "variant": o.paired[*v], "n": n, "threads": o.threads[*t], "rounds": o.rounds, "steps": o.steps,
            "sphere_steps_per_s_median": median_rate(rate_of(*v, *t)), "coordination": sim.coordination_number(),
            "clumps": sim.state.clumps.len(), "wall_contacts": sim.state.wall_contacts.pairs.len(), "wall_contacts_touching": wall_touching, "pairs_skipped_percent": skipped_percent(&sim),
            "phases_s": { "integrate": tm.integrate_s, "neighbor": tm.neighbor_s, "pair": tm.pair_s, "wall": tm.wall_s, "sum": tm.sum_s, "clumps": tm.clumps_s },
            "simd": simd,
        });
        if o.json {
            println!("{line}");
        } else {
            println!(
                "{:<8} threads {}: {:.3} M sphere-steps/s (median), coordination {:.2}, {} wall contacts in reach ({} touching), {:.0}% of listed pairs skipped; phases: integrate {:.0}%, neighbor {:.0}%, pair {:.0}%, wall {:.0}%, sum {:.0}%, clumps {:.0}%",
                o.paired[*v],
                o.threads[*t],
                median_rate(rate_of(*v, *t)) / 1e6,
                sim.coordination_number(),
                sim.state.wall_contacts.pairs.len(),
                wall_touching,
                skipped_percent(&sim),
                frac(tm.integrate_s),
                frac(tm.neighbor_s),
                frac(tm.pair_s),
                frac(tm.wall_s),
                frac(tm.sum_s),
                frac(tm.clumps_s)
            );
        }
    }
    let report = |what: &str, label: String, a: &[f64], b: &[f64], extra: serde_json::Value| report_ratio(o, what, &label, a, b, extra);
    let first = &o.paired[0];
    for (t, &threads) in o.threads.iter().enumerate() {
        for v in 1..o.paired.len() {
            report(
                "variant",
                format!("threads = {threads}: {} / {first} sphere-steps per second", o.paired[v]),
                rate_of(v, t),
                rate_of(0, t),
                serde_json::json!({ "variants": [o.paired[v], first], "threads": threads }),
            );
        }
    }
    let base = o.threads[0];
    for (t, &threads) in o.threads.iter().enumerate().skip(1) {
        for (v, variant) in o.paired.iter().enumerate() {
            report(
                "speedup",
                format!("{variant}: {threads} threads / {base}"),
                rate_of(v, t),
                rate_of(v, 0),
                serde_json::json!({ "variant": variant, "threads": [threads, base] }),
            );
        }
    }
}
