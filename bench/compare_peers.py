#!/usr/bin/env python3
"""Peer comparison: the same reference problem in demcal, LAMMPS and LIGGGHTS, timed, one table.

Run through the wrapper `bench/compare-peers` (it installs the peers and builds demcal).
See bench/README.md for the problem, the protocol and the caveats.
"""

import argparse
import datetime
import json
import math
import os
import platform
import re
import statistics
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, HERE)
import bed_metrics  # noqa: E402

# The reference problem.
DT = 8e-6
SKIN = 4e-4
E_YOUNG = 1.82e7
NU = 0.3
E_STAR = 1.0 / (2.0 * (1.0 - NU**2) / E_YOUNG)  # 1e7 Pa for a pair of equal materials
G_STAR = 1.0 / (2.0 * 2.0 * (2.0 - NU) * (1.0 + NU) / E_YOUNG)  # Mindlin G*: S_t = 8 G* a
RESTITUTION = 0.9
MU = 0.4
MU_R = 0.1
GAMMA = 0.05  # J/m^2, JKR surface energy (pull-off 3 pi gamma R*)
DENSITY = 1000.0
D_MEAN = 2e-3
G = 9.81
EPSD_DAMPING = 0.3  # demcal's epsd default eta_r

VARIANTS = ("base", "jkr", "rolling", "capsule", "cell", "flodex")
# The geometry variants: capsules of five spheres (A_r = 2, rotation-locked in demcal) over the
# floor, and the sphere bed in the ring shear cell's finned plates or the Flodex's cylinder and
# orifice plate. LAMMPS has decks for the capsules and the Flodex; the cell's servo-held finned
# lid has no LAMMPS wall, so the cell is demcal's own row.
PEER_VARIANTS = ("base", "jkr", "rolling", "capsule", "flodex")
# The Flodex cylinder's radius in the throughput example.
FLODEX_RADIUS = 0.036
CODES = ("demcal", "lammps", "liggghts")
SIZES = (10_000, 40_000, 160_000)

LAW = {
    ("demcal", "base"): "hertz_mindlin (hertz + tsuji + mindlin)",
    ("demcal", "jkr"): "hertz_mindlin_jkr, gamma 0.05, hysteretic",
    ("demcal", "rolling"): "hertz_mindlin + epsd (mu_r 0.1, eta_r 0.3)",
    ("lammps", "base"): "granular hertz/material, tsuji, mindlin",
    ("lammps", "jkr"): "granular jkr gamma 0.05, tsuji, mindlin; Hertz floor",
    ("lammps", "rolling"): "granular hertz/material + rolling sds",
    ("liggghts", "base"): "gran hertz, tangential history",
    ("liggghts", "jkr"): "gran hertz + cohesion sjkr (DIFFERENT LAW)",
    ("liggghts", "rolling"): "gran hertz + rolling_friction epsd2",
    ("demcal", "capsule"): "hertz_mindlin; 2,000 rotation-locked capsules (5 spheres, A_r 2)",
    ("lammps", "capsule"): "granular hertz/material, tsuji, mindlin; fix rigid/small molecule (rotating)",
    ("demcal", "cell"): "hertz_mindlin; finned floor and servo lid (ring shear cell)",
    ("demcal", "flodex"): "hertz_mindlin; cylinder, orifice plate, stopper (Flodex)",
    ("lammps", "flodex"): "granular hertz/material, tsuji, mindlin; zcylinder wall on a closed floor (zplane)",
}


def log(msg):
    print(msg, file=sys.stderr, flush=True)


# ---------------------------------------------------------------- derived peer parameters


def typical_contact():
    """Contact radius and normal stiffness S_n = 2 E* a of two mean spheres pressed by one weight."""
    r_star = 0.25 * D_MEAN
    m = DENSITY * math.pi / 6.0 * D_MEAN**3
    delta = (3.0 * m * G / (4.0 * E_STAR * math.sqrt(r_star))) ** (2.0 / 3.0)
    a = math.sqrt(r_star * delta)
    return r_star, m, a, 2.0 * E_STAR * a


def sds_rolling():
    """LAMMPS `rolling sds k_roll gamma_roll mu_roll` matched to demcal's epsd at the typical contact.

    LAMMPS: torque = R* k_roll xi, xi = int R* w_rel dt, so the rotational stiffness is
    k_roll R*^2; epsd's is 2.25 S_n mu_r^2 R*^2 (S_n varies with the load, sds is constant).
    The dashpot matches eta_r 2 sqrt(I_r k_r), I_r = 0.7 m R^2 for two equal spheres.
    """
    r_star, m, _a, s_n = typical_contact()
    k_roll = 2.25 * s_n * MU_R**2
    i_r = 0.7 * m * (0.5 * D_MEAN) ** 2
    gamma_roll = 2.0 * EPSD_DAMPING * math.sqrt(k_roll * i_r / r_star**2)
    return k_roll, gamma_roll


def sjkr_energy_density():
    """LIGGGHTS sjkr cohesionEnergyDensity k_c (F = k_c A): k_c pi a0^2 equals the adhesive term
    4 sqrt(pi gamma E*) a0^1.5 of JKR at the zero-load JKR contact radius a0 of two mean spheres."""
    r_star = 0.25 * D_MEAN
    a0 = (9.0 * math.pi * GAMMA * r_star**2 / E_STAR) ** (1.0 / 3.0)
    return 4.0 * math.sqrt(math.pi * GAMMA * E_STAR) * a0**1.5 / (math.pi * a0**2)


def lammps_tsuji_restitution(e=RESTITUTION):
    """The alpha of LAMMPS's tsuji damping against the Tsuji form demcal and LIGGGHTS use:
    LAMMPS eta = alpha sqrt(m k_n), k_n = 4/3 E a; demcal eta = 2 sqrt(5/6) |beta| sqrt(2 E a m)."""
    alpha = 1.2728 - 4.2783 * e + 11.087 * e**2 - 22.348 * e**3 + 27.467 * e**4 - 18.022 * e**5 + 4.8218 * e**6
    beta = -math.log(e) / math.sqrt(math.log(e) ** 2 + math.pi**2)
    alpha_equiv = 2.0 * math.sqrt(5.0 / 6.0) * beta * math.sqrt(2.0) / math.sqrt(4.0 / 3.0)
    return alpha, alpha_equiv


# ---------------------------------------------------------------- input decks

# LAMMPS 29Sep2021 fix wall/gran hertz/material (and jkr) takes E/(2(1-nu)) as the wall's
# effective modulus instead of E/(2(1-nu^2)) (measured: a 30 % stiffer floor); passing
# E_wall = 2 (1 - nu) E* gives the intended E* = 1e7 Pa. Its NULL Mindlin stiffness would then
# follow the wrong E, so the wall gets k_t = 8 G* explicitly.
LAMMPS_WALL_E = 2.0 * (1.0 - NU) * E_STAR
MINDLIN_KT = 8.0 * G_STAR


def lammps_models(variant):
    """(pair_coeff arguments, fix wall/gran model arguments)."""
    tang = f"tangential mindlin NULL 1.0 {MU} damping tsuji"
    wtang = f"tangential mindlin {MINDLIN_KT:.6e} 1.0 {MU} damping tsuji"
    if variant == "jkr":
        pair = f"jkr {E_YOUNG:.6e} {RESTITUTION} {NU} {GAMMA} {tang}"
        # fix wall/gran granular jkr of LAMMPS 29Sep2021 gives NaN coordinates at the first wall
        # impact (any E, also a single sphere at 0.1 m/s): the floor stays Hertz in this variant.
        wall = f"hertz/material {LAMMPS_WALL_E:.6e} {RESTITUTION} {NU} {wtang}"
    else:
        pair = f"hertz/material {E_YOUNG:.6e} {RESTITUTION} {NU} {tang}"
        wall = f"hertz/material {LAMMPS_WALL_E:.6e} {RESTITUTION} {NU} {wtang}"
    if variant == "rolling":
        k_roll, gamma_roll = sds_rolling()
        roll = f" rolling sds {k_roll:.6e} {gamma_roll:.6e} {MU_R}"
        pair += roll
        wall += roll
    return pair, wall


# How LAMMPS integrates the capsules (--lammps-rigid): `small`, fix rigid/small (the bodies
# rotate: it has no torque switch), or `locked`, fix rigid with its torque off, rotation-locked
# as demcal's capsules are.
LAMMPS_RIGID = {"small": "fix integr all rigid/small molecule", "locked": "fix integr all rigid molecule torque * off off off"}
lammps_rigid = "small"


def lammps_physics(variant):
    pair, wall = lammps_models("base" if variant == "capsule" else variant)
    if variant == "capsule":
        # Each capsule a rigid body of its molecule's spheres; no pairs inside a body.
        exclude, integrate = " exclude molecule/intra all", LAMMPS_RIGID[lammps_rigid]
    else:
        exclude, integrate = "", "fix integr all nve/sphere"
    if variant == "flodex":
        # The cylinder on a closed floor: demcal's orifice (16 mm, 5% of the floor) is closed by
        # the stopper 1 mm below. A region floor with the hole (wall/gran/region over the union
        # of the space above the plate and the hole's cylinder) lost spheres at the rim on
        # impact in LAMMPS 29 Sep 2021; the closed floor gives LAMMPS one primitive fewer.
        walls = f"""fix wall all wall/gran granular {wall} zplane 0.0 NULL
fix cylinder all wall/gran granular {wall} zcylinder {FLODEX_RADIUS}
"""
    else:
        walls = f"fix wall all wall/gran granular {wall} zplane 0.0 NULL\n"
    return f"""pair_style granular
pair_coeff * * {pair}
neighbor {SKIN} bin
neigh_modify delay 0 every 1 check yes{exclude}
{walls}fix grav all gravity {G} vector 0 0 -1
{integrate}
timestep {DT}
compute tke all ke
compute rke all erotate/sphere
variable kepp equal (c_tke+c_rke)/atoms
"""


def liggghts_physics(variant):
    models = "model hertz tangential history"
    props = [
        f"fix m1 all property/global youngsModulus peratomtype {E_YOUNG:.6e}",
        f"fix m2 all property/global poissonsRatio peratomtype {NU}",
        f"fix m3 all property/global coefficientRestitution peratomtypepair 1 {RESTITUTION}",
        f"fix m4 all property/global coefficientFriction peratomtypepair 1 {MU}",
    ]
    if variant == "jkr":
        models += " cohesion sjkr"
        props.append(f"fix m5 all property/global cohesionEnergyDensity peratomtypepair 1 {sjkr_energy_density():.6e}")
    if variant == "rolling":
        models += " rolling_friction epsd2"
        props.append(f"fix m6 all property/global coefficientRollingFriction peratomtypepair 1 {MU_R}")
    return "\n".join(props) + f"""
pair_style gran {models}
pair_coeff * *
neighbor {SKIN} bin
neigh_modify delay 0
fix grav all gravity {G} vector 0.0 0.0 -1.0
fix wall all wall/gran {models} primitive type 1 zplane 0.0
fix integr all nve/sphere
timestep {DT}
compute tke all ke
compute rke all erotate/sphere
variable kepp equal (c_tke+c_rke)/atoms
"""


# `processors * * 1`: split the box in x and y only; the default grid cuts the tall box in z
# and leaves one process with (nearly) all of the settled bed.
def header(code, variant="base"):
    if code == "lammps":
        # Capsules: a molecule id per atom (one molecule per capsule), read from the data file.
        mol = "fix mol all property/atom mol ghost yes\n" if variant == "capsule" else ""
        boundary = "f f f" if variant == "flodex" else "p p f"
        return f"units si\natom_style sphere\natom_modify map array\nboundary {boundary}\nnewton off\ncomm_modify vel yes\nprocessors * * 1\n" + mol
    return "units si\natom_style granular\natom_modify map array\nboundary p p f\nnewton off\ncommunicate single vel yes\nprocessors * * 1\n"


def settle_deck(code, variant, data, dump, restart, a):
    physics = lammps_physics(variant) if code == "lammps" else liggghts_physics(variant)
    chunks = max(1, a.settle_max // a.settle_check)
    thermo_mod = "thermo_modify norm no" if code == "lammps" else "thermo_modify norm no lost ignore"
    fmt = "format line" if code == "lammps" else "format"
    read = f"read_data {data} fix mol NULL Molecules" if variant == "capsule" else f"read_data {data}"
    return f"""{header(code, variant)}{read}
{physics}thermo_style custom step atoms c_tke c_rke v_kepp
{thermo_mod}
thermo {a.settle_check}
variable s loop {chunks}
label settle
run {a.settle_check} post no
if "${{kepp}} < {a.settle_ke}" then "jump SELF settled"
next s
jump SELF settle
label settled
variable nstep equal step
print "BENCH_SETTLE steps ${{nstep}} kepp ${{kepp}}"
dump bed all custom 1 {dump} id x y z radius
dump_modify bed sort id {fmt} "%d %.12e %.12e %.12e %.12e"
run 0 post no
undump bed
write_restart {restart}
"""


def timed_deck(code, variant, restart, steps):
    """One timed run from the settled restart (box, atoms, velocities and contact history restored)."""
    physics = lammps_physics(variant) if code == "lammps" else liggghts_physics(variant)
    if code == "lammps":
        # The restart sets units, atom style, boundaries and newton; re-set communication and physics.
        pre, post = "processors * * 1\n", "comm_modify vel yes\n"
        if variant == "capsule":
            # The molecule ids come back from the restart once the fix is defined again.
            post += "fix mol all property/atom mol ghost yes\n"
    else:
        pre, post = header(code), ""
    return f"""{pre}read_restart {restart}
{post}{physics}thermo_style custom step atoms c_tke c_rke v_kepp
thermo {steps}
run {steps}
"""


# ---------------------------------------------------------------- running


def cpu_busy_s():
    """Seconds of CPU time the whole machine has spent busy (all cores), from /proc/stat."""
    try:
        with open("/proc/stat") as f:
            fields = [float(x) for x in f.readline().split()[1:]]
        idle = fields[3] + (fields[4] if len(fields) > 4 else 0.0)
        return (sum(fields[:8]) - idle) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return float("nan")


def children_cpu_s():
    import resource

    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


class Meter:
    """CPU used by other processes (not this benchmark's children) while a run lasted, in cores."""

    def __enter__(self):
        self.t, self.busy, self.own = time.time(), cpu_busy_s(), children_cpu_s()
        return self

    def __exit__(self, *exc):
        self.wall = time.time() - self.t
        other = (cpu_busy_s() - self.busy) - (children_cpu_s() - self.own)
        self.other_cores = max(0.0, other / self.wall) if self.wall > 0 else 0.0
        return False


def run(cmd, cwd, timeout, logfile):
    log("  $ " + " ".join(cmd))
    env = dict(os.environ, OMP_NUM_THREADS="1")
    with Meter() as m, open(logfile, "w") as out:
        p = subprocess.run(cmd, cwd=cwd, stdout=out, stderr=subprocess.STDOUT, timeout=timeout, env=env)
    if p.returncode != 0:
        tail = open(logfile).read()[-3000:]
        raise RuntimeError(f"{cmd[0]} exited {p.returncode} after {m.wall:.0f} s; log {logfile}:\n{tail}")
    return m.wall, m.other_cores


def mpirun(np_, exe, deck):
    return ["mpirun", "--allow-run-as-root", "-np", str(np_), exe, "-in", deck, "-log", "none", "-echo", "none"]


LOOP_RE = re.compile(r"Loop time of ([0-9.eE+-]+) on (\d+) procs for (\d+) steps with (\d+) atoms")


def loop_times(text, steps):
    return [(float(m.group(1)), int(m.group(2))) for m in LOOP_RE.finditer(text) if int(m.group(3)) == steps]


def settle_demcal(variant, n, a, work, exe):
    """Settles demcal's bed once (max(procs) threads) into a checkpoint the timed runs restore."""
    dump = os.path.join(work, f"demcal-{variant}.dump")
    checkpoint = os.path.join(work, f"demcal-{variant}.ck")
    if os.path.exists(checkpoint):
        os.remove(checkpoint)
    # One step timed after the settle: the settle is what this run is for.
    cmd = [exe, "--n", str(n), "--steps", "1", "--threads", str(max(a.procs)), "--repeats", "1",
           "--variant", variant, "--settle-ke", repr(a.settle_ke), "--settle-check", str(a.settle_check), "--settle-max", str(a.settle_max),
           "--write-settled", dump, "--checkpoint", checkpoint, "--json"]
    rows = demcal_rows(cmd, work, a, os.path.join(work, f"demcal-{variant}-settle.log"))
    settle = {"steps": rows[0]["settle_steps"], "ke_per_particle_j": rows[0]["settle_ke_per_particle_j"], "settled": rows[0]["settled"],
              "wall_s": rows[0]["settle_wall_s"], "procs": max(a.procs)}
    return settle, dump, checkpoint


def time_demcal(variant, n, a, work, exe, checkpoint, procs, rep):
    """One timed run of demcal from its settled checkpoint: (wall seconds, other load in cores)."""
    cmd = [exe, "--n", str(n), "--steps", str(a.steps), "--threads", str(procs), "--repeats", "1", "--variant", variant,
           "--checkpoint", checkpoint, "--json"]
    with Meter() as meter:
        rows = demcal_rows(cmd, work, a, os.path.join(work, f"demcal-{variant}-np{procs}-r{rep}.log"))
    return rows[0]["wall_s"], meter.other_cores


def demcal_rows(cmd, work, a, logfile):
    log(f"  $ {' '.join(cmd)}")
    p = subprocess.run(cmd, cwd=work, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, timeout=a.timeout)
    open(logfile, "w").write(p.stderr + p.stdout)
    if p.returncode != 0:
        raise RuntimeError(f"demcal exited {p.returncode}:\n{p.stderr[-3000:]}")
    return [json.loads(line) for line in p.stdout.splitlines() if line.startswith("{")]


# The scaling targets: 160,000 / 10,000 particle-steps per second on 1 thread, the
# 2-thread speed-up at 40,000, and (peak resident set - empty) / N at 160,000.
LINEARITY_MIN = 0.8
SPEEDUP_MIN = 1.7
BYTES_PER_PARTICLE_MAX = 1024


def demcal_scaling(a, work, exe, checkpoint):
    """Size and thread scaling of demcal's settled base bed, tiled in x and y (no peer has this).

    The 160,000 bed is stored layer by layer across the box, as the bed settled from the
    80 x 80 x 25 lattice would be, and run as demcal runs it by default: sorted spatially,
    where its list would otherwise run in column slots, at its first step and at the first such
    rebuild 1000 steps after the last sort (Settings::sort_every, LAMMPS's atom_modify sort,
    whose default is the same). Two unsorted storages show what the sort is worth: the same bed
    with --sort-every 0 (the pair loop runs it in column slots) and the bed tile by tile, as
    tiled."""
    common = [exe, "--n", "10000", "--checkpoint", checkpoint, "--variant", "base", "--steps", "1000", "--resettle", "1000", "--json"]
    rows = []
    linearity = {}
    storages = [
        ("layer by layer, sorted every 1000 steps (the default)", ["--layered"]),
        ("layer by layer, never sorted: column slots", ["--layered", "--sort-every", "0"]),
        ("tile by tile, never sorted", ["--sort-every", "0"]),
    ]
    for storage, flags in storages:
        log(f"demcal scaling: 160,000 ({storage}) / 10,000 on 1 thread, paired rounds")
        name = "demcal-linearity-160k" + "".join("-" + f.lstrip("-") for f in flags) + ".log"
        found = demcal_rows(common + ["--tile", "4", "--threads", "1", "--linearity", str(a.scaling)] + flags, work, a, os.path.join(work, name))
        for r in found:
            r["storage"] = storage
        rows += found
        linearity[storage] = next(r for r in found if r["paired"] == "linearity" and r["n"] == [160_000, 10_000])
    log("demcal scaling: 2 threads / 1 at 40,000, paired rounds")
    rows += demcal_rows(common + ["--tile", "2", "--threads", "1,2", "--linearity", str(a.scaling)], work, a, os.path.join(work, "demcal-speedup-40k.log"))
    log("demcal scaling: memory at 160,000 (a process of its own)")
    memory = [r for r in demcal_rows(common + ["--tile", "4", "--threads", "1"], work, a, os.path.join(work, "demcal-memory-160k.log")) if r["n"] == 160_000]
    speed = next(r for r in rows if r["paired"] == "speedup" and r["n"] == 40_000)
    figures = [
        {"figure": "linearity", "storage": storage, "label": f"160,000 ({storage}) / 10,000 particle-steps per second, 1 thread", "value": lin["ratio_median"],
         "ci95": lin["ratio_ci95"], "target": f">= {LINEARITY_MIN}", "pass": lin["ratio_median"] >= LINEARITY_MIN}
        for storage, lin in linearity.items()
    ]
    figures += [
        {"figure": "speedup", "label": "speed-up at 40,000, 2 threads / 1", "value": speed["ratio_median"], "ci95": speed["ratio_ci95"],
         "target": f">= {SPEEDUP_MIN}", "pass": speed["ratio_median"] >= SPEEDUP_MIN},
        {"figure": "memory", "label": "(peak RSS - empty) / N at 160,000, bytes", "value": memory[0]["peak_rss_minus_empty_bytes_per_particle"], "ci95": None,
         "target": f"<= {BYTES_PER_PARTICLE_MAX}", "pass": memory[0]["peak_rss_minus_empty_bytes_per_particle"] <= BYTES_PER_PARTICLE_MAX},
    ]
    return {"rounds": a.scaling, "figures": figures, "paired": rows, "memory_run": memory}


def settle_peer(code, variant, n, a, work, data):
    """Settles a peer's bed once (max(procs) processes) into a restart file the timed runs read."""
    exe = "lmp" if code == "lammps" else "liggghts"
    dump = os.path.join(work, f"{code}-{variant}.dump")
    restart = os.path.join(work, f"{code}-{variant}.restart")
    deck = os.path.join(work, f"{code}-{variant}-settle.in")
    open(deck, "w").write(settle_deck(code, variant, data, dump, restart, a))
    np_settle = max(a.procs)
    logfile = os.path.join(work, f"{code}-{variant}-settle.log")
    wall, _ = run(mpirun(np_settle, exe, deck), work, a.timeout, logfile)
    text = open(logfile).read()
    m = re.search(r"BENCH_SETTLE steps (\d+) kepp ([0-9.eE+-]+)", text)
    if not m:
        raise RuntimeError(f"{code}: no settle line in {logfile}")
    steps, ke = int(m.group(1)), float(m.group(2))
    settle = {"steps": steps, "ke_per_particle_j": ke, "settled": ke < a.settle_ke, "wall_s": wall, "procs": np_settle}
    return settle, dump, restart


def time_peer(code, variant, a, work, restart, procs, rep):
    """One timed run of a peer from its settled restart: (LAMMPS's 'Loop time', other load in cores)."""
    exe = "lmp" if code == "lammps" else "liggghts"
    deck = os.path.join(work, f"{code}-{variant}-time.in")
    open(deck, "w").write(timed_deck(code, variant, restart, a.steps))
    logfile = os.path.join(work, f"{code}-{variant}-np{procs}-r{rep}.log")
    _, other = run(mpirun(procs, exe, deck), work, a.timeout, logfile)
    lt = loop_times(open(logfile).read(), a.steps)
    if len(lt) != 1:
        raise RuntimeError(f"{code}: expected one timed run in {logfile}, found {len(lt)}")
    return lt[0][0], other


# ---------------------------------------------------------------- versions, probes


def versions(codes, work):
    v = {}

    def first(cmd, pat):
        try:
            # cwd: `liggghts -h` leaves a log.liggghts behind.
            out = subprocess.run(cmd, capture_output=True, text=True, timeout=60, cwd=work).stdout
        except (OSError, subprocess.TimeoutExpired):
            return None
        m = re.search(pat, out)
        return m.group(1).strip() if m else None

    def deb(pkg):
        return first(["dpkg-query", "-W", "-f", "${Version}", pkg], r"(.+)")

    if "lammps" in codes:
        v["lammps"] = {"version": first(["lmp", "-h"], r"Large-scale Atomic/Molecular Massively Parallel Simulator - (.+)"), "debian": deb("lammps")}
    if "liggghts" in codes:
        v["liggghts"] = {"version": first(["liggghts", "-h"], r"LIGGGHTS \(Version ([^,]+)"), "debian": deb("liggghts")}
    if "lammps" in codes or "liggghts" in codes:
        v["openmpi"] = {"debian": deb("openmpi-bin")}
    rev = first(["git", "-C", ROOT, "rev-parse", "--short", "HEAD"], r"(\w+)")
    dirty = first(["git", "-C", ROOT, "status", "--porcelain", "--untracked-files=no"], r"(\S.*)")
    v["demcal"] = {"commit": rev, "modified_tracked_files": bool(dirty)}
    v["machine"] = {"cpus": os.cpu_count(), "platform": platform.platform()}
    return v


def restitution_probe(code, work):
    """Measured restitution of a head-on pair impact and a wall impact at 0.1 m/s (d = 2 mm, no gravity)."""
    data = os.path.join(work, "probe.data")
    with open(data, "w") as f:
        f.write("restitution probe\n\n3 atoms\n1 atom types\n\n0 0.01 xlo xhi\n0 0.01 ylo yhi\n0 0.03 zlo zhi\n\n")
        f.write("Atoms # sphere\n\n" if code == "lammps" else "Atoms\n\n")
        f.write("1 1 0.002 1000 0.005 0.005 0.0011\n2 1 0.002 1000 0.005 0.005 0.0150\n3 1 0.002 1000 0.005 0.005 0.0171\n\n")
        f.write("Velocities\n\n1 0 0 -0.1 0 0 0\n2 0 0 0.1 0 0 0\n3 0 0 -0.1 0 0 0\n")
    physics = (lammps_physics("base") if code == "lammps" else liggghts_physics("base")).replace(f"fix grav all gravity {G}", "fix grav all gravity 0.0")
    deck = os.path.join(work, f"{code}-probe.in")
    with open(deck, "w") as f:
        f.write(header(code) + f"read_data {data}\n" + physics + "run 2000\nvariable w equal vz[1]\nvariable p equal vz[3]-vz[2]\nprint \"BENCH_PROBE ${w} ${p}\"\n")
    exe = "lmp" if code == "lammps" else "liggghts"
    logfile = os.path.join(work, f"{code}-probe.log")
    try:
        run([exe, "-in", deck, "-log", "none", "-echo", "none"], work, 120, logfile)
        m = re.search(r"BENCH_PROBE ([0-9.eE+-]+) ([0-9.eE+-]+)", open(logfile).read())
        return {"wall": float(m.group(1)) / 0.1, "pair": float(m.group(2)) / 0.2} if m else None
    except Exception as e:  # a probe failure is reported, not fatal
        log(f"  restitution probe for {code} failed: {e}")
        return None


# ---------------------------------------------------------------- reporting


def median(xs):
    return statistics.median(xs)


def write_json_atomic(path, obj):
    os.makedirs(os.path.dirname(path), exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".latest-", suffix=".json", dir=os.path.dirname(path))
    with os.fdopen(fd, "w") as f:
        json.dump(obj, f, indent=1, sort_keys=False)
        f.write("\n")
    os.replace(tmp, path)


def table(rows):
    head = ["code", "variant", "N", "steps", "procs", "wall s", "particle-steps/s", "vs fastest", "other load"]
    lines = [[r["code"], r["variant"], str(r["n"]), str(r["steps"]), str(r["procs"]), f"{r['wall_s']:.3f}", f"{r['particle_steps_per_s']:.4g}",
              f"{r['ratio_to_fastest']:.2f}", f"{r['other_load_cores']:.2f}"] for r in rows]
    widths = [max(len(h), *(len(l[k]) for l in lines)) if lines else len(h) for k, h in enumerate(head)]
    out = ["  ".join(h.ljust(w) if k < 2 else h.rjust(w) for k, (h, w) in enumerate(zip(head, widths)))]
    out.append("  ".join("-" * w for w in widths))
    for l in lines:
        out.append("  ".join(c.ljust(w) if k < 2 else c.rjust(w) for k, (c, w) in enumerate(zip(l, widths))))
    return "\n".join(out)


def bed_check(beds, tol_geom, tol_z):
    """Spread (max - min) / mean of each metric over the codes' settled base beds."""
    checks = []
    for key, label, tol in (("h95_m", "bed height h95", tol_geom), ("phi_mid", "solid fraction (middle slab)", tol_geom), ("z_mean", "mean coordination (pairs + floor)", tol_z)):
        vals = {c: m[key] for c, m in beds.items()}
        mean = sum(vals.values()) / len(vals)
        spread = (max(vals.values()) - min(vals.values())) / mean
        checks.append({"metric": key, "label": label, "values": vals, "spread": spread, "tolerance": tol, "pass": spread <= tol})
    return checks


# ---------------------------------------------------------------- main


def parse(argv):
    p = argparse.ArgumentParser(prog="compare-peers", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--quick", action="store_true", help="smoke run: 2,000 timed steps, 1 repeat, N = 10,000 only")
    p.add_argument("--repeats", type=int, default=None, help="timed runs per configuration, median reported (default 3; 1 with --quick)")
    p.add_argument("--steps", type=int, default=None, help="timed steps (default 10,000; 2,000 with --quick)")
    p.add_argument("--variants", default="base,jkr,rolling", help="comma list of base, jkr, rolling, capsule, cell, flodex (default base,jkr,rolling)")
    p.add_argument("--sizes", default=None, help="comma list of particle counts (default 10000,40000,160000; 10000 with --quick)")
    p.add_argument("--codes", default=",".join(CODES), help="comma list of demcal, lammps, liggghts")
    p.add_argument("--procs", default="1,2", help="MPI processes (peers) and threads (demcal), comma list")
    p.add_argument("--settle-ke", type=float, default=1e-12, help="settled when KE per particle (translational + rotational) < this (J)")
    p.add_argument("--settle-check", type=int, default=1000, help="steps between settle checks")
    p.add_argument("--settle-max", type=int, default=300_000, help="settle step cap")
    p.add_argument("--tol-geometry", type=float, default=0.01, help="bed check tolerance for h95 and solid fraction")
    p.add_argument("--tol-coordination", type=float, default=0.03, help="bed check tolerance for mean coordination")
    p.add_argument("--timeout", type=int, default=4 * 3600, help="seconds per external run")
    p.add_argument("--work", default=os.path.join(HERE, "work"), help="scratch folder for decks, logs, dumps, restarts")
    p.add_argument("--out", default=os.path.join(HERE, "results", "latest.json"), help="results JSON (written atomically)")
    p.add_argument("--scaling", type=int, default=0, metavar="ROUNDS",
                   help="also measure demcal's size and thread scaling on its settled 10,000-sphere base bed, tiled (paired rounds; 0 = off, 20 or more for a 95%% interval)")
    p.add_argument("--lammps-rigid", choices=sorted(LAMMPS_RIGID), default="small",
                   help="capsule variant: LAMMPS's fix rigid/small (rotating bodies; default) or fix rigid with torque off (rotation-locked, as demcal's)")
    p.add_argument("--demcal-exe", default=None, help="the throughput example binary (the wrapper builds and passes it)")
    a = p.parse_args(argv)
    a.repeats = a.repeats if a.repeats is not None else (1 if a.quick else 3)
    a.steps = a.steps if a.steps is not None else (2_000 if a.quick else 10_000)
    a.sizes = [int(s) for s in (a.sizes or ("10000" if a.quick else ",".join(map(str, SIZES)))).split(",")]
    a.variants = [v.strip() for v in a.variants.split(",") if v.strip()]
    a.codes = [c.strip() for c in a.codes.split(",") if c.strip()]
    a.procs = sorted({int(x) for x in a.procs.split(",")})
    for v in a.variants:
        if v not in VARIANTS:
            p.error(f"unknown variant {v}")
    for c in a.codes:
        if c not in CODES:
            p.error(f"unknown code {c}")
    if a.scaling and not ("demcal" in a.codes and "base" in a.variants and 10_000 in a.sizes):
        p.error("--scaling needs demcal, the base variant and N = 10000 in the run")
    if a.repeats < 1 or a.steps < 1 or not a.procs or min(a.procs) < 1 or a.scaling < 0:
        p.error("repeats, steps and procs must be positive")
    return a


def main(argv):
    global lammps_rigid
    a = parse(argv)
    lammps_rigid = a.lammps_rigid
    LAW[("lammps", "capsule")] = "granular hertz/material, tsuji, mindlin; " + (
        "fix rigid/small molecule (rotating)" if lammps_rigid == "small" else "fix rigid molecule, torque off (rotation-locked)")
    exe = a.demcal_exe or os.path.join(os.environ.get("CARGO_TARGET_DIR", os.path.join(ROOT, "target")), "release", "examples", "throughput")
    if "demcal" in a.codes and not os.path.exists(exe):
        sys.exit(f"compare-peers: {exe} not found; build it with cargo build --release -p demcal-plugins --example throughput")
    os.makedirs(a.work, exist_ok=True)
    started = datetime.datetime.now(datetime.timezone.utc)
    vers = versions(a.codes, a.work)
    alpha, alpha_equiv = lammps_tsuji_restitution()
    k_roll, gamma_roll = sds_rolling()
    probes = {}
    for code in a.codes:
        if code != "demcal":
            probes[code] = restitution_probe(code, a.work)
    runs, settles, beds, errors = [], {}, {}, []
    for n in a.sizes:
        work = os.path.join(a.work, f"n{n}")
        os.makedirs(work, exist_ok=True)
        data = os.path.join(work, "initial.data")
        data_lig = os.path.join(work, "initial-liggghts.data")
        subprocess.run([exe, "--n", str(n), "--write-only", "--write-lammps-data", data, "--write-liggghts-data", data_lig], check=True)
        if "capsule" in a.variants and "lammps" in a.codes:
            data_capsule = os.path.join(work, "initial-capsule.data")
            subprocess.run([exe, "--n", str(n), "--variant", "capsule", "--write-only", "--write-lammps-data", data_capsule], check=True)
        if "flodex" in a.variants and "lammps" in a.codes:
            data_flodex = os.path.join(work, "initial-flodex.data")
            subprocess.run([exe, "--n", str(n), "--variant", "flodex", "--write-only", "--write-lammps-data", data_flodex], check=True)
        for variant in a.variants:
            # Every code settles first; the timed runs then go round the codes, one run of each
            # code and process count per round, so that a slow or fast spell of this shared
            # machine falls on all codes alike rather than on whichever ran then.
            settled = {}
            for code in a.codes:
                if code != "demcal" and (variant not in PEER_VARIANTS or (code, variant) not in LAW):
                    log(f"{code} {variant}: no deck for this variant (demcal only)")
                    continue
                log(f"{code} {variant} N={n}: settle")
                try:
                    if code == "demcal":
                        settle, dump, state = settle_demcal(variant, n, a, work, exe)
                    else:
                        if code == "lammps" and variant == "capsule":
                            peer_data = data_capsule
                        elif code == "lammps" and variant == "flodex":
                            peer_data = data_flodex
                        else:
                            peer_data = data if code == "lammps" else data_lig
                        settle, dump, state = settle_peer(code, variant, n, a, work, peer_data)
                except Exception as e:  # report and carry on with the other codes
                    log(f"  FAILED: {e}")
                    errors.append({"code": code, "variant": variant, "n": n, "error": str(e)[-2000:]})
                    continue
                settled[code] = state
                settles[f"{code}/{variant}/{n}"] = settle
                log(f"  settle: {settle['steps']} steps, KE/particle {settle['ke_per_particle_j']:.3e} J, {'settled' if settle['settled'] else 'NOT SETTLED'}, {settle['wall_s']:.0f} s")
                if variant == "base":
                    beds.setdefault(n, {})[code] = bed_metrics.metrics(dump)
            times = {code: {p: [] for p in a.procs} for code in settled}
            other = {code: {p: [] for p in a.procs} for code in settled}
            for rep in range(a.repeats):
                for code in list(settled):
                    for procs in a.procs:
                        log(f"{code} {variant} N={n} procs={procs}: timed run {rep + 1} of {a.repeats}")
                        try:
                            if code == "demcal":
                                t, o = time_demcal(variant, n, a, work, exe, settled[code], procs, rep)
                            else:
                                t, o = time_peer(code, variant, a, work, settled[code], procs, rep)
                        except Exception as e:
                            log(f"  FAILED: {e}")
                            errors.append({"code": code, "variant": variant, "n": n, "procs": procs, "error": str(e)[-2000:]})
                            settled.pop(code)
                            times.pop(code)
                            break
                        times[code][procs].append(t)
                        other[code][procs].append(o)
            for code, by_procs in times.items():
                for procs, ts in sorted(by_procs.items()):
                    runs.append({"code": code, "variant": variant, "n": n, "steps": a.steps, "procs": procs, "repeats": ts,
                                 "wall_s": median(ts), "particle_steps_per_s": n * a.steps / median(ts), "law": LAW[(code, variant)],
                                 "other_load_cores": round(sum(other[code][procs]) / len(other[code][procs]), 3)})
    for r in runs:
        peers = [q["particle_steps_per_s"] for q in runs if (q["variant"], q["n"], q["procs"]) == (r["variant"], r["n"], r["procs"])]
        r["ratio_to_fastest"] = r["particle_steps_per_s"] / max(peers)
    scaling = None
    if a.scaling:
        try:
            scaling = demcal_scaling(a, os.path.join(a.work, "n10000"), exe, os.path.join(a.work, "n10000", "demcal-base.ck"))
        except Exception as e:
            log(f"  FAILED: {e}")
            errors.append({"code": "demcal", "variant": "base", "n": 10_000, "error": f"scaling: {e}"[-2000:]})
    order = {c: k for k, c in enumerate(CODES)}
    runs.sort(key=lambda r: (r["n"], VARIANTS.index(r["variant"]), r["procs"], order[r["code"]]))

    notes = [
        f"Settle protocol (all codes): same physics and dt = {DT} s as the timed run, from the same jittered lattice and diameters "
        f"(written by demcal's throughput example); settled at the first check (every {a.settle_check} steps) with kinetic energy per particle "
        f"(translational + rotational) < {a.settle_ke:g} J, capped at {a.settle_max} steps. Peers settle once with {max(a.procs)} processes "
        f"and are timed from the restart file (contact history kept); demcal settles with {max(a.procs)} threads into a checkpoint (contact history kept) that each timed run restores.",
        f"Timing: wall time of the timed steps only (LAMMPS/LIGGGHTS 'Loop time'); median of {a.repeats} runs, each from the settled state, "
        "interleaved: each round runs every code and process count once; "
        "'vs fastest' = particle-steps/s over the fastest code of the same variant, N and process/thread count (1.00 = fastest); "
        "'other load' = CPU cores kept busy by processes outside the benchmark during the run (/proc/stat minus this benchmark's children; "
        "measured over each timed run).",
        f"LAMMPS tsuji damping: alpha(e = 0.9) = {alpha:.4f} against {alpha_equiv:.4f} for the Tsuji form of demcal/LIGGGHTS, so LAMMPS's "
        "restitution for an input of 0.9 is higher (measured below); all codes get the input 0.9.",
        "LAMMPS 29Sep2021 fix wall/gran hertz/material/jkr uses E/(2(1-nu)) for the wall's effective modulus (30 % stiffer floor than the "
        f"pair rule); the script passes E_wall = {LAMMPS_WALL_E:.3g} Pa so that the floor has E* = 1e7 Pa, and the wall's Mindlin k_t = 8 G* = {MINDLIN_KT:.4g} Pa.",
        f"jkr: demcal hertz_mindlin_jkr (gamma = {GAMMA} J/m^2, hysteretic: bonds at first touch, as LAMMPS) and LAMMPS jkr (gamma {GAMMA}) are the same law; "
        f"LAMMPS's floor stays Hertz in this variant (its fix wall/gran jkr gives NaN coordinates at the first wall impact in this version). LIGGGHTS has no JKR: its 'cohesion sjkr' (F = k_c A, contact only) is a DIFFERENT LAW, run with k_c = {sjkr_energy_density():.4g} J/m^3 "
        "(k_c pi a0^2 = JKR's adhesive force at the zero-load contact of two mean spheres).",
        f"rolling: demcal epsd (k_r = 2.25 S_n mu_r^2 R*^2, eta_r = 0.3), LIGGGHTS epsd2 (same spring and limit, no dashpot), LAMMPS rolling sds with "
        f"constant k_roll = {k_roll:.4g} N/m, gamma_roll = {gamma_roll:.4g} N s/m (epsd matched at a contact loaded by one particle weight), mu_roll = {MU_R}.",
        "Tangential: demcal Mindlin 8 G* a with Tsuji tangential dashpot, rescaled spring at the Coulomb limit; LAMMPS mindlin (8 G* a, damping "
        "eta_t = eta_n); LIGGGHTS tangential history (8 G* a, Tsuji dashpot). Both peers and demcal run in double precision.",
    ]
    bed_checks = {}
    for n, b in beds.items():
        if len(b) >= 2:
            bed_checks[n] = bed_check(b, a.tol_geometry, a.tol_coordination)
    result = {
        "generated_utc": started.isoformat(timespec="seconds"),
        "elapsed_s": round((datetime.datetime.now(datetime.timezone.utc) - started).total_seconds(), 1),
        "argv": argv,
        "problem": {"dt_s": DT, "skin_m": SKIN, "youngs_pa": E_YOUNG, "poisson": NU, "e_star_pa": E_STAR, "restitution": RESTITUTION,
                    "sliding_friction": MU, "rolling_friction": MU_R, "surface_energy_j_m2": GAMMA, "density": DENSITY,
                    "settle_ke_per_particle_j": a.settle_ke, "settle_check": a.settle_check, "settle_max": a.settle_max},
        "versions": vers,
        "restitution_probe": probes,
        "settle": settles,
        "runs": runs,
        "beds": {str(n): b for n, b in beds.items()},
        "bed_check": {str(n): c for n, c in bed_checks.items()},
        "notes": notes,
        "scaling": scaling,
        "errors": errors,
    }
    write_json_atomic(a.out, result)

    print(table(runs))
    busy = [r for r in runs if r["other_load_cores"] + r["procs"] > (os.cpu_count() or 1) + 0.25]
    if busy:
        print(f"WARNING: {len(busy)} timed runs shared the {os.cpu_count()} CPUs with other processes ('other load' = cores busy outside "
              "this benchmark during the run); their timings are not clean.")
    if scaling:
        print(f"\ndemcal scaling on its settled base bed tiled in x and y (median of {scaling['rounds']} paired rounds, 95% interval):")
        for f in scaling["figures"]:
            ci = f"  [{f['ci95'][0]:.3f}, {f['ci95'][1]:.3f}]" if f["ci95"] else ""
            print(f"  {'PASS' if f['pass'] else 'BELOW TARGET'}  {f['label']}: {f['value']:.3f}{ci} (target {f['target']})")
    print()
    for key, s in sorted(settles.items()):
        print(f"settle {key}: {s['steps']} steps, KE/particle {s['ke_per_particle_j']:.3e} J{'' if s['settled'] else '  NOT SETTLED'} ({s['wall_s']:.0f} s, {s['procs']} procs)")
    unsettled = [k for k, s in settles.items() if not s["settled"]]
    for n, checks in bed_checks.items():
        print(f"\nbed agreement, base variant, N = {n} (spread = (max - min) / mean over {', '.join(beds[n])}):")
        if any(not settles[f"{c}/base/{n}"]["settled"] for c in beds[n]):
            print("  WARNING: a base bed hit the settle cap before the KE bound; the comparison is of unsettled beds")
        for c in checks:
            vals = "  ".join(f"{k} {v:.5g}" for k, v in c["values"].items())
            print(f"  {'PASS' if c['pass'] else 'FAIL'}  {c['label']}: {vals}  spread {100 * c['spread']:.2f} % (tolerance {100 * c['tolerance']:.0f} %)")
    if probes:
        print("\nmeasured restitution (input 0.9, 0.1 m/s head-on, d = 2 mm): " + "; ".join(
            f"{c} pair {p['pair']:.4f} wall {p['wall']:.4f}" if p else f"{c} n/a" for c, p in probes.items()))
    print()
    for note in notes:
        print("note: " + note)
    v = vers
    print("versions: " + "; ".join(f"{k} {json.dumps(x)}" for k, x in v.items()))
    for e in errors:
        print(f"ERROR {e['code']} {e['variant']} N={e['n']}: {e['error'].splitlines()[0] if e['error'] else ''}")
    print(f"results: {a.out}")
    return 1 if errors or unsettled or any(not c["pass"] for cs in bed_checks.values() for c in cs) else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
