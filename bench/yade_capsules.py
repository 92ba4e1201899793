# Yade's clumps on demcal's settled capsule bed (bench/README.md, variant `capsule`): 2,000
# rotation-locked capsules of five spheres over a flat floor, periodic in x and y, Hertz-Mindlin
# (Ip2_FrictMat_FrictMat_MindlinPhys, Law2_ScGeom_MindlinPhys_Mindlin), E = 1.82e7 Pa, nu = 0.3,
# restitution 0.9, friction 0.4, dt = 8e-6 s, gravity 9.81 m/s^2.
#
# Inputs, both written by demcal's throughput example from its settled bed:
#   throughput --variant capsule --checkpoint CK --write-lammps-data capsule.data \
#       --write-settled settled.dump --steps 10
# capsule.data gives each sphere's diameter, its density (the one that makes a body's summed
# sphere masses demcal's union mass) and its capsule (Molecules); settled.dump the settled
# positions. Each capsule is a Yade clump with its rotations blocked (demcal's are locked), its
# mass the sum of its spheres' at those densities.
#
#   yade -j THREADS -n -x bench/yade_capsules.py DATA DUMP STEPS
# prints `BENCH_YADE sphere_steps_per_s=... wall_s=... threads=...` after `STEPS` timed steps
# (after 500 untimed ones, for Yade's collider and contacts to form).
import math
import sys
import time

from yade import O, utils
from yade.wrapper import (ForceResetter, FrictMat, Bo1_Sphere_Aabb, Bo1_Box_Aabb, InsertionSortCollider, InteractionLoop,
                          Ig2_Sphere_Sphere_ScGeom, Ig2_Box_Sphere_ScGeom, Ip2_FrictMat_FrictMat_MindlinPhys,
                          Law2_ScGeom_MindlinPhys_Mindlin, NewtonIntegrator)
try:
    from yade.minieigenHP import Matrix3, Vector3
except ImportError:
    from minieigen import Matrix3, Vector3

data_path, dump_path, steps = sys.argv[-3], sys.argv[-2], int(sys.argv[-1])

# capsule.data: "Atoms # sphere" rows are id type diameter density x y z; "Molecules" rows id mol.
atoms, mols, box, section = {}, {}, {}, None
for line in open(data_path):
    w = line.split()
    if not w:
        continue
    if len(w) >= 4 and w[2].endswith("lo") and w[3].endswith("hi"):
        box[w[2][0]] = (float(w[0]), float(w[1]))
        continue
    if w[0] == "Atoms":
        section = "atoms"
        continue
    if w[0] == "Molecules":
        section = "mols"
        continue
    if section == "atoms" and len(w) == 7:
        atoms[int(w[0])] = (float(w[2]), float(w[3]))
    elif section == "mols" and len(w) == 2:
        mols[int(w[0])] = int(w[1])

pos = {}
lines = open(dump_path).read().split("\n")
start = lines.index("ITEM: ATOMS id x y z radius") + 1
for line in lines[start:]:
    w = line.split()
    if len(w) == 5:
        pos[int(w[0])] = Vector3(float(w[1]), float(w[2]), float(w[3]))

E, NU, MU, E_N, DT, G = 1.82e7, 0.3, 0.4, 0.9, 8e-6, 9.81
lx, ly = box["x"][1] - box["x"][0], box["y"][1] - box["y"][0]
O.periodic = True
# Periodic in z too, in Yade's cell: 20 times the box height, so nothing meets its image.
O.cell.hSize = Matrix3(lx, 0, 0, 0, ly, 0, 0, 0, 20.0 * box["z"][1])
mat = O.materials.append(FrictMat(young=E, poisson=NU, frictionAngle=math.atan(MU), density=1000.0))
# The floor at z = 0 as 4 x 4 fixed boxes: a body as wide as Yade's periodic cell (an infinite
# wall, one box) is refused by its collider.
TILES = 4
for a in range(TILES):
    for b in range(TILES):
        centre = ((a + 0.5) * lx / TILES, (b + 0.5) * ly / TILES, -0.5e-3)
        O.bodies.append(utils.box(centre, (0.5 * lx / TILES, 0.5 * ly / TILES, 0.5e-3), fixed=True, material=mat))

bodies = {}
for i, m in mols.items():
    bodies.setdefault(m, []).append(i)
n_spheres = 0
for m, members in sorted(bodies.items()):
    ids = [O.bodies.append(utils.sphere(pos[i], 0.5 * atoms[i][0], material=mat)) for i in members]
    cid = O.bodies.clump(ids)
    c = O.bodies[cid]
    c.state.mass = sum(4.0 / 3.0 * math.pi * (0.5 * atoms[i][0]) ** 3 * atoms[i][1] for i in members)
    c.state.blockedDOFs = "XYZ"
    n_spheres += len(ids)

O.engines = [
    ForceResetter(),
    InsertionSortCollider([Bo1_Sphere_Aabb(), Bo1_Box_Aabb()], verletDist=0.4e-3),
    InteractionLoop(
        [Ig2_Sphere_Sphere_ScGeom(), Ig2_Box_Sphere_ScGeom()],
        [Ip2_FrictMat_FrictMat_MindlinPhys(en=E_N, es=E_N)],
        [Law2_ScGeom_MindlinPhys_Mindlin()],
    ),
    NewtonIntegrator(gravity=(0, 0, -G), damping=0.0),
]
O.dt = DT
O.run(500, True)
t0 = time.time()
O.run(steps, True)
wall = time.time() - t0
contacts = sum(1 for i in O.interactions if i.isReal)
zmax = max(b.state.pos[2] for b in O.bodies if b.shape and b.shape.__class__.__name__ == "Sphere")
print(f"BENCH_YADE sphere_steps_per_s={n_spheres * steps / wall:.6e} wall_s={wall:.3f} threads={O.numThreads} "
      f"spheres={n_spheres} clumps={len(bodies)} contacts={contacts} top_z={zmax:.4e}", flush=True)
