//! Wall contacts: the list of particle-wall pairs in reach, rebuilt with the neighbor list.

use super::*;

/// The per-particle CSR offsets of wall contacts sorted by particle ([`WallContactList::offsets`]).
pub(super) fn wall_contact_offsets(pairs: &[[u32; 2]], n: usize) -> Vec<u32> {
    let mut offsets = vec![0u32; n + 1];
    for p in pairs {
        offsets[p[0] as usize + 1] += 1;
    }
    for i in 0..n {
        offsets[i + 1] += offsets[i];
    }
    offsets
}

pub(super) fn rebuild_wall_contacts(s: &mut State, gap: f64, stride: usize) {
    let reach = gap + s.settings.skin;
    let prims = &s.primitives;
    let bodies = &s.bodies;
    let domain = s.domain;
    let particles = &s.particles;
    const CHUNK: usize = 1024;
    let n = particles.len();
    let chunks: Vec<Vec<[u32; 2]>> = (0..n.div_ceil(CHUNK))
        .into_par_iter()
        .map(|c| {
            let mut out = Vec::new();
            for i in c * CHUNK..((c + 1) * CHUNK).min(n) {
                if particles.fixed[i] {
                    continue;
                }
                for (k, prim) in prims.iter().enumerate() {
                    if !bodies[prim.body].enabled {
                        continue;
                    }
                    let origin = prim.origin + bodies[prim.body].displacement;
                    let r = domain.minimum_image(particles.position[i] - origin);
                    if let Some(sp) = prim.shape.closest(&r) {
                        if sp.distance - particles.radius[i] < reach {
                            out.push([i as u32, k as u32]);
                        }
                    }
                }
            }
            out
        })
        .collect();
    let old = std::mem::take(&mut s.wall_contacts);
    let pairs = chunks.concat();
    drop(chunks);
    let offsets = wall_contact_offsets(&pairs, n);
    let mut history = vec![0.0; pairs.len() * stride];
    if old.stride == stride {
        let mut k = 0;
        for (n, p) in pairs.iter().enumerate() {
            while k < old.pairs.len() && old.pairs[k] < *p {
                k += 1;
            }
            if k < old.pairs.len() && old.pairs[k] == *p {
                history[n * stride..(n + 1) * stride].copy_from_slice(&old.history[k * stride..(k + 1) * stride]);
            }
        }
    }
    s.wall_contacts = WallContactList { pairs, stride, history, offsets };
}
