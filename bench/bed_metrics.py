#!/usr/bin/env python3
"""Settled-bed metrics, computed identically for every code from a LAMMPS-style text dump
(`ITEM: ATOMS id x y z radius`; demcal's throughput example writes the same format).

Metrics (the box is periodic in x and y, the floor is the plane z = 0):
  h95   bed height below which 95 % of the particle volume lies; each sphere's volume is split
        exactly at the height (spherical caps), not lumped at its centre.
  phi   solid fraction of the middle slab 0.3 h95 < z < 0.7 h95 (exact sphere-slab volumes over
        the slab volume Lx Ly dz): clear of the floor's layering and of the free surface.
  Z     mean coordination number: 2 * (pairs with centre distance < r_i + r_j) / N plus the
        particle-floor contacts (z_i < r_i) / N. Z_pairs (pairs only) is reported as well.

Usage: bed_metrics.py DUMP [DUMP ...]  (prints one JSON object per file)
"""

import json
import math
import sys

import numpy as np


def read_dump(path):
    """Box lengths (x, y, z) and an (N, 4) array x, y, z, radius from the last snapshot of a dump."""
    with open(path) as f:
        lines = f.read().splitlines()
    starts = [k for k, line in enumerate(lines) if line.startswith("ITEM: TIMESTEP")]
    if not starts:
        raise ValueError(f"{path}: not a LAMMPS-style dump")
    k = starts[-1]
    n = int(lines[k + 3].split()[0])
    bounds = []
    for j in range(3):
        lo, hi = map(float, lines[k + 5 + j].split()[:2])
        bounds.append((lo, hi))
    header = lines[k + 8]
    if not header.startswith("ITEM: ATOMS"):
        raise ValueError(f"{path}: expected ITEM: ATOMS, got {header!r}")
    cols = header.split()[2:]
    idx = [cols.index(c) for c in ("x", "y", "z", "radius")]
    data = np.loadtxt(lines[k + 9 : k + 9 + n], ndmin=2)
    if data.shape[0] != n:
        raise ValueError(f"{path}: {data.shape[0]} atom lines, header says {n}")
    arr = data[:, idx].copy()
    lo = np.array([b[0] for b in bounds])
    length = np.array([b[1] - b[0] for b in bounds])
    arr[:, 0] = np.mod(arr[:, 0] - lo[0], length[0])
    arr[:, 1] = np.mod(arr[:, 1] - lo[1], length[1])
    return length, arr


def volume_below(h, z, r):
    """Volume of each sphere (centre height z, radius r) below the plane at height h."""
    t = np.clip(h - (z - r), 0.0, 2.0 * r)
    return math.pi * t * t * (3.0 * r - t) / 3.0


def bed_height(z, r, fraction=0.95):
    total = np.sum(4.0 / 3.0 * math.pi * r**3)
    lo, hi = 0.0, float(np.max(z + r))
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        if np.sum(volume_below(mid, z, r)) < fraction * total:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def slab_fraction(z, r, bottom, top, area):
    v = np.sum(volume_below(top, z, r) - volume_below(bottom, z, r))
    return v / (area * (top - bottom))


def contact_pairs(pos, r, length):
    """Pairs with centre distance < r_i + r_j (periodic in x and y): (count, per-particle counts)."""
    n = len(r)
    per = np.zeros(n, dtype=np.int64)
    cell = 2.0 * float(r.max()) * 1.0001
    nc = np.maximum((length[:2] / cell).astype(int), 1)
    csize = length[:2] / nc
    zmin = float(pos[:, 2].min())
    ncz = int((float(pos[:, 2].max()) - zmin) / cell) + 1
    ix = np.minimum((pos[:, 0] / csize[0]).astype(int), nc[0] - 1)
    iy = np.minimum((pos[:, 1] / csize[1]).astype(int), nc[1] - 1)
    iz = np.minimum(((pos[:, 2] - zmin) / cell).astype(int), ncz - 1)
    cid = (iz * nc[1] + iy) * nc[0] + ix
    order = np.argsort(cid, kind="stable")
    ncell = nc[0] * nc[1] * ncz
    counts = np.bincount(cid, minlength=ncell)
    start = np.concatenate(([0], np.cumsum(counts)[:-1]))
    total = 0
    seen = set()
    for dz in (-1, 0, 1):
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                # Small boxes: distinct offsets can wrap onto the same cell; visit each once.
                key = (dz, dy % nc[1] if nc[1] < 3 else dy, dx % nc[0] if nc[0] < 3 else dx)
                if key in seen:
                    continue
                seen.add(key)
                jx = (ix + dx) % nc[0]
                jy = (iy + dy) % nc[1]
                jz = iz + dz
                ok = (jz >= 0) & (jz < ncz)
                i_idx = np.nonzero(ok)[0]
                ncid = (jz[i_idx] * nc[1] + jy[i_idx]) * nc[0] + jx[i_idx]
                cnt = counts[ncid]
                if cnt.sum() == 0:
                    continue
                I = np.repeat(i_idx, cnt)
                offs = np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt)
                J = order[np.repeat(start[ncid], cnt) + offs]
                keep = I < J
                I, J = I[keep], J[keep]
                d = pos[I] - pos[J]
                d[:, 0] -= length[0] * np.round(d[:, 0] / length[0])
                d[:, 1] -= length[1] * np.round(d[:, 1] / length[1])
                dist2 = np.einsum("ij,ij->i", d, d)
                touch = dist2 < (r[I] + r[J]) ** 2
                total += int(np.count_nonzero(touch))
                per += np.bincount(I[touch], minlength=n) + np.bincount(J[touch], minlength=n)
    return total, per


def metrics(path):
    length, arr = read_dump(path)
    pos, r = arr[:, :3], arr[:, 3]
    z = pos[:, 2]
    n = len(r)
    h95 = bed_height(z, r)
    area = length[0] * length[1]
    phi = slab_fraction(z, r, 0.3 * h95, 0.7 * h95, area)
    pairs, per = contact_pairs(pos, r, length)
    on_floor = z < r
    floor = int(np.count_nonzero(on_floor))
    contacts = per + on_floor
    return {
        "file": path,
        "n": n,
        "box_x_m": float(length[0]),
        "box_y_m": float(length[1]),
        "h95_m": float(h95),
        "phi_mid": float(phi),
        "slab_m": [float(0.3 * h95), float(0.7 * h95)],
        "pair_contacts": pairs,
        "floor_contacts": floor,
        "z_mean": (2.0 * pairs + floor) / n,
        "z_pairs": 2.0 * pairs / n,
        "no_contact_fraction": float(np.count_nonzero(contacts == 0)) / n,
    }


def main(argv):
    if len(argv) < 2:
        print(__doc__, file=sys.stderr)
        return 2
    for path in argv[1:]:
        print(json.dumps(metrics(path)))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
