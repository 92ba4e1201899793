//! Particle snapshots in the legacy VTK format (ParaView opens `.vtk` polydata directly; use
//! the Glyph filter with the `radius` array to draw spheres).

use crate::error::{CoreError, Result};
use crate::simulation::Simulation;
use std::fmt::Write as _;
use std::path::Path;

impl Simulation {
    /// Writes the particles as VTK polydata with radius, id, material id, velocity, angular
    /// velocity and force per point.
    pub fn write_vtk(&self, path: &Path) -> Result<()> {
        let p = self.particles();
        let n = p.len();
        let mut s = String::with_capacity(n * 200);
        let _ = writeln!(s, "# vtk DataFile Version 3.0\ndemcal particles t={:.9e}\nASCII\nDATASET POLYDATA\nPOINTS {n} double", self.time());
        for x in &p.position {
            let _ = writeln!(s, "{:.9e} {:.9e} {:.9e}", x.x, x.y, x.z);
        }
        let _ = writeln!(s, "VERTICES {n} {}", 2 * n);
        for i in 0..n {
            let _ = writeln!(s, "1 {i}");
        }
        let _ = writeln!(s, "POINT_DATA {n}\nSCALARS radius double 1\nLOOKUP_TABLE default");
        for r in &p.radius {
            let _ = writeln!(s, "{r:.9e}");
        }
        // The particle's id, stable across sorts (a point's index is not).
        let _ = writeln!(s, "SCALARS id long 1\nLOOKUP_TABLE default");
        for id in &p.id {
            let _ = writeln!(s, "{id}");
        }
        let _ = writeln!(s, "SCALARS material int 1\nLOOKUP_TABLE default");
        for m in &p.material {
            let _ = writeln!(s, "{m}");
        }
        for (name, v) in [("velocity", &p.velocity), ("angular_velocity", &p.angular_velocity), ("force", &p.force)] {
            let _ = writeln!(s, "VECTORS {name} double");
            for x in v.iter() {
                let _ = writeln!(s, "{:.6e} {:.6e} {:.6e}", x.x, x.y, x.z);
            }
        }
        crate::checkpoint::write_atomic(path, s.as_bytes()).map_err(|e| match e {
            CoreError::Io { context, source } => CoreError::Io { context: format!("VTK snapshot: {context}"), source },
            other => other,
        })
    }
}
