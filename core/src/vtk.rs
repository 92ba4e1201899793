//! Snapshots for ParaView.
//!
//! [`Simulation::write_vtk`] writes one legacy `.vtk` file of the particles (ParaView opens it
//! directly; draw spheres with the Glyph filter on the `radius` array). [`VtkSeries`] writes a
//! run's frames as VTK XML polydata, the particles (`particles_00000.vtp`, ...) and the walls
//! at their current position (`walls_00000.vtp`, ...), and keeps two ParaView collections beside
//! them, `particles.pvd` and `walls.pvd`, that list every frame with its simulated time, so
//! that ParaView's time slider steps through the run in seconds. (A collection can list XML
//! files only, hence `.vtp` for the series.)

use crate::domain::Domain;
use crate::error::{CoreError, Result};
use crate::io::write_atomic;
use crate::math::Vec3;
use crate::simulation::Simulation;
use crate::walls::{any_perpendicular, WallShape};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Segments of a cylinder's or an orifice's circle in the wall geometry.
pub const CIRCLE_SEGMENTS: usize = 48;

/// A snapshot write's error, said to be one.
fn snapshot_error(e: CoreError) -> CoreError {
    match e {
        CoreError::Io { context, source } => CoreError::Io { context: format!("VTK snapshot: {context}"), source },
        other => other,
    }
}

impl Simulation {
    /// Writes the particles as legacy VTK polydata with radius, id, material id, velocity,
    /// angular velocity and force per point.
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
        write_atomic(path, s.as_bytes()).map_err(snapshot_error)
    }
}

/// The surfaces of the walls as polygons: each primitive at its current position (its origin
/// moved by its body's displacement).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct WallMesh {
    pub points: Vec<Vec3>,
    /// Each polygon's points, as indices into `points`, in order around it.
    pub polygons: Vec<Vec<u32>>,
    /// Each polygon's wall body and primitive (indices into the state's bodies and primitives).
    pub body: Vec<u32>,
    pub primitive: Vec<u32>,
}

impl WallMesh {
    /// Every primitive of the simulation's walls, disabled bodies included.
    pub fn of(sim: &Simulation) -> WallMesh {
        let s = &sim.state;
        let mut mesh = WallMesh::default();
        for (k, prim) in s.primitives.iter().enumerate() {
            let origin = prim.origin + s.bodies[prim.body].displacement;
            let start = mesh.polygons.len();
            mesh.add_shape(&prim.shape, origin, &s.domain);
            let added = mesh.polygons.len() - start;
            mesh.body.extend(std::iter::repeat_n(prim.body as u32, added));
            mesh.primitive.extend(std::iter::repeat_n(k as u32, added));
        }
        mesh
    }

    /// The polygons of one shape with its origin at `origin`. A plane unbounded along an axis
    /// is drawn across the domain: centred, along that axis, on the domain's centre, as long as
    /// the domain's diagonal either way.
    pub fn add_shape(&mut self, shape: &WallShape, origin: Vec3, domain: &Domain) {
        let base = self.points.len() as u32;
        match shape {
            WallShape::Plane { normal, u, half_u, half_v } => {
                let v = normal.cross(u);
                let centre = 0.5 * (domain.lo + domain.hi) - origin;
                let reach = domain.length().norm();
                let span = |axis: &Vec3, half: f64| if half.is_finite() { (0.0, half) } else { (centre.dot(axis), reach) };
                let ((cu, hu), (cv, hv)) = (span(u, *half_u), span(&v, *half_v));
                for (su, sv) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
                    self.points.push(origin + u * (cu + su * hu) + v * (cv + sv * hv));
                }
                self.polygons.push((0..4).map(|k| base + k).collect());
            }
            WallShape::Box { half } => {
                // Corner k has the sign of bit a of k along axis a.
                for k in 0..8u32 {
                    let sign = |a: u32| if k >> a & 1 == 1 { 1.0 } else { -1.0 };
                    self.points.push(origin + Vec3::new(sign(0) * half.x, sign(1) * half.y, sign(2) * half.z));
                }
                for face in [[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]] {
                    self.polygons.push(face.iter().map(|&c| base + c).collect());
                }
            }
            WallShape::CylinderInner { axis, radius, half_length } => {
                let (e1, e2) = circle_axes(axis);
                for end in [-1.0, 1.0] {
                    for k in 0..CIRCLE_SEGMENTS {
                        let phi = 2.0 * std::f64::consts::PI * k as f64 / CIRCLE_SEGMENTS as f64;
                        self.points.push(origin + axis * (end * half_length) + (e1 * phi.cos() + e2 * phi.sin()) * *radius);
                    }
                }
                self.add_band(base);
            }
            WallShape::OrificePlate { normal, hole_radius, outer_radius } => {
                let (e1, e2) = circle_axes(normal);
                for r in [*hole_radius, *outer_radius] {
                    for k in 0..CIRCLE_SEGMENTS {
                        let phi = 2.0 * std::f64::consts::PI * k as f64 / CIRCLE_SEGMENTS as f64;
                        self.points.push(origin + (e1 * phi.cos() + e2 * phi.sin()) * r);
                    }
                }
                self.add_band(base);
            }
        }
    }

    /// The quads between two rings of [`CIRCLE_SEGMENTS`] points from `base` on.
    fn add_band(&mut self, base: u32) {
        let m = CIRCLE_SEGMENTS as u32;
        for k in 0..m {
            let next = (k + 1) % m;
            self.polygons.push(vec![base + k, base + next, base + m + next, base + m + k]);
        }
    }
}

/// Two unit vectors that span the plane perpendicular to `n`.
fn circle_axes(n: &Vec3) -> (Vec3, Vec3) {
    let e1 = any_perpendicular(n);
    (e1, n.normalize().cross(&e1))
}

/// The opening of a VTK XML polydata file, its simulated time as field data (ParaView shows it
/// for a file opened on its own).
fn vtp_header(s: &mut String, time: f64) {
    let _ = writeln!(s, "<?xml version=\"1.0\"?>\n<VTKFile type=\"PolyData\" version=\"1.0\" byte_order=\"LittleEndian\" header_type=\"UInt64\">\n<PolyData>");
    let _ =
        writeln!(s, "<FieldData>\n<DataArray type=\"Float64\" Name=\"TimeValue\" NumberOfTuples=\"1\" format=\"ascii\">{time:.12e}</DataArray>\n</FieldData>");
}

/// A data array of `values`, one tuple a line.
fn data_array<T>(s: &mut String, kind: &str, name: Option<&str>, components: usize, values: impl Iterator<Item = T>, each: impl Fn(&mut String, T)) {
    let name = name.map(|n| format!(" Name=\"{n}\"")).unwrap_or_default();
    let _ = writeln!(s, "<DataArray type=\"{kind}\"{name} NumberOfComponents=\"{components}\" format=\"ascii\">");
    for v in values {
        each(s, v);
        s.push('\n');
    }
    s.push_str("</DataArray>\n");
}

fn vec3(s: &mut String, x: &Vec3) {
    let _ = write!(s, "{:.9e} {:.9e} {:.9e}", x.x, x.y, x.z);
}

/// The cells of a polydata piece (`Verts` or `Polys`): connectivity and each cell's end.
fn cells(s: &mut String, tag: &str, cells: impl Iterator<Item = Vec<u32>>) {
    let (mut connectivity, mut offsets) = (String::new(), String::new());
    let mut end = 0usize;
    for c in cells {
        for i in &c {
            let _ = write!(connectivity, "{i} ");
        }
        end += c.len();
        let _ = write!(offsets, "{end} ");
    }
    let _ = writeln!(
        s,
        "<{tag}>\n<DataArray type=\"Int64\" Name=\"connectivity\" format=\"ascii\">\n{connectivity}\n</DataArray>\n<DataArray type=\"Int64\" Name=\"offsets\" format=\"ascii\">\n{offsets}\n</DataArray>\n</{tag}>"
    );
}

/// The particles as VTK XML polydata: a vertex per particle with radius, id, material,
/// velocity, angular velocity and force.
pub fn particles_vtp(sim: &Simulation) -> String {
    let p = sim.particles();
    let n = p.len();
    let mut s = String::with_capacity(n * 220 + 1024);
    vtp_header(&mut s, sim.time());
    let _ = writeln!(s, "<Piece NumberOfPoints=\"{n}\" NumberOfVerts=\"{n}\" NumberOfLines=\"0\" NumberOfStrips=\"0\" NumberOfPolys=\"0\">");
    s.push_str("<PointData Scalars=\"radius\" Vectors=\"velocity\">\n");
    data_array(&mut s, "Float64", Some("radius"), 1, p.radius.iter(), |s, r| {
        let _ = write!(s, "{r:.9e}");
    });
    // The particle's id, stable across sorts (a point's index is not).
    data_array(&mut s, "Int64", Some("id"), 1, p.id.iter(), |s, id| {
        let _ = write!(s, "{id}");
    });
    data_array(&mut s, "Int32", Some("material"), 1, p.material.iter(), |s, m| {
        let _ = write!(s, "{m}");
    });
    for (name, v) in [("velocity", &p.velocity), ("angular_velocity", &p.angular_velocity), ("force", &p.force)] {
        data_array(&mut s, "Float64", Some(name), 3, v.iter(), vec3);
    }
    s.push_str("</PointData>\n<Points>\n");
    data_array(&mut s, "Float64", None, 3, p.position.iter(), vec3);
    s.push_str("</Points>\n");
    cells(&mut s, "Verts", (0..n as u32).map(|i| vec![i]));
    s.push_str("</Piece>\n</PolyData>\n</VTKFile>\n");
    s
}

/// The walls at their current position as VTK XML polydata ([`WallMesh::of`]), each polygon
/// with its body and primitive index.
pub fn walls_vtp(sim: &Simulation) -> String {
    let mesh = WallMesh::of(sim);
    let mut s = String::new();
    vtp_header(&mut s, sim.time());
    let _ = writeln!(
        s,
        "<Piece NumberOfPoints=\"{}\" NumberOfVerts=\"0\" NumberOfLines=\"0\" NumberOfStrips=\"0\" NumberOfPolys=\"{}\">",
        mesh.points.len(),
        mesh.polygons.len()
    );
    s.push_str("<CellData Scalars=\"body\">\n");
    for (name, v) in [("body", &mesh.body), ("primitive", &mesh.primitive)] {
        data_array(&mut s, "Int32", Some(name), 1, v.iter(), |s, b| {
            let _ = write!(s, "{b}");
        });
    }
    s.push_str("</CellData>\n<Points>\n");
    data_array(&mut s, "Float64", None, 3, mesh.points.iter(), vec3);
    s.push_str("</Points>\n");
    cells(&mut s, "Polys", mesh.polygons.into_iter());
    s.push_str("</Piece>\n</PolyData>\n</VTKFile>\n");
    s
}

/// A ParaView collection of `files`, each with its simulated time.
fn pvd(files: &[(f64, String)]) -> String {
    let mut s = String::from("<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\" version=\"0.1\" byte_order=\"LittleEndian\">\n<Collection>\n");
    for (t, f) in files {
        let _ = writeln!(s, "<DataSet timestep=\"{t:.12e}\" group=\"\" part=\"0\" file=\"{}\"/>", xml_escaped(f));
    }
    s.push_str("</Collection>\n</VTKFile>\n");
    s
}

fn xml_escaped(text: &str) -> String {
    text.replace('&', "&amp;").replace('"', "&quot;").replace('<', "&lt;").replace('>', "&gt;")
}

/// A run's frames for ParaView: each frame's particles and walls as VTK XML polydata
/// (`particles_00000.vtp`, `walls_00000.vtp`, ...), and the collections `particles.pvd` and
/// `walls.pvd` that list every frame written so far with its simulated time, rewritten
/// (atomically) at each frame. Open the `.pvd` files in ParaView.
#[derive(Clone, Debug)]
pub struct VtkSeries {
    dir: PathBuf,
    particles_stem: String,
    walls_stem: String,
    /// The simulated time of each frame written.
    times: Vec<f64>,
}

impl VtkSeries {
    /// A series in `dir` with the stems `particles` and `walls`.
    pub fn new(dir: &Path) -> Self {
        Self::with_stems(dir, "particles", "walls")
    }

    /// The series in `dir` (stems `particles` and `walls`) of a run resumed after its first
    /// `frames` frames, their times read from the `particles.pvd` that run wrote: the next
    /// frame written is number `frames`. Errors where the collection lists fewer frames.
    pub fn resume(dir: &Path, frames: usize) -> Result<Self> {
        let mut series = Self::new(dir);
        let (path, _) = series.collection_paths();
        let text = std::fs::read_to_string(&path).map_err(|e| CoreError::io(format!("cannot resume the series {}", path.display()), e))?;
        let times: Vec<f64> = text.split("timestep=\"").skip(1).map_while(|rest| rest.split('"').next().and_then(|t| t.parse().ok())).take(frames).collect();
        if times.len() < frames {
            return Err(CoreError::Config(format!(
                "{} lists {} frames, the checkpoint comes after {frames}: rerun from the start",
                path.display(),
                times.len()
            )));
        }
        series.times = times;
        Ok(series)
    }

    /// A series in `dir` whose files start with the given stems.
    pub fn with_stems(dir: &Path, particles_stem: &str, walls_stem: &str) -> Self {
        VtkSeries { dir: dir.to_path_buf(), particles_stem: particles_stem.into(), walls_stem: walls_stem.into(), times: Vec::new() }
    }

    fn frame_name(stem: &str, frame: usize) -> String {
        format!("{stem}_{frame:05}.vtp")
    }

    /// The particles' and the walls' file of frame `frame`.
    pub fn frame_paths(&self, frame: usize) -> (PathBuf, PathBuf) {
        (self.dir.join(Self::frame_name(&self.particles_stem, frame)), self.dir.join(Self::frame_name(&self.walls_stem, frame)))
    }

    /// The particles' and the walls' collection.
    pub fn collection_paths(&self) -> (PathBuf, PathBuf) {
        (self.dir.join(format!("{}.pvd", self.particles_stem)), self.dir.join(format!("{}.pvd", self.walls_stem)))
    }

    /// Frames written.
    pub fn len(&self) -> usize {
        self.times.len()
    }
    pub fn is_empty(&self) -> bool {
        self.times.is_empty()
    }

    /// Writes the next frame (particles and walls at the simulation's current time) and
    /// rewrites both collections with it; returns the frame's index.
    pub fn write_frame(&mut self, sim: &Simulation) -> Result<usize> {
        let frame = self.times.len();
        let (particles, walls) = self.frame_paths(frame);
        write_atomic(&particles, particles_vtp(sim).as_bytes()).map_err(snapshot_error)?;
        write_atomic(&walls, walls_vtp(sim).as_bytes()).map_err(snapshot_error)?;
        self.times.push(sim.time());
        let (particles_pvd, walls_pvd) = self.collection_paths();
        for (stem, path) in [(&self.particles_stem, particles_pvd), (&self.walls_stem, walls_pvd)] {
            let files: Vec<(f64, String)> = self.times.iter().enumerate().map(|(k, &t)| (t, Self::frame_name(stem, k))).collect();
            write_atomic(&path, pvd(&files).as_bytes()).map_err(snapshot_error)?;
        }
        Ok(frame)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn domain() -> Domain {
        Domain::new(Vec3::zeros(), Vec3::new(1.0, 2.0, 3.0), [false; 3])
    }

    #[test]
    fn a_cylinder_is_two_rings_at_its_radius_and_a_box_its_eight_corners() {
        let mut mesh = WallMesh::default();
        let origin = Vec3::new(0.5, 1.0, 1.5);
        let axis = Vec3::new(1.0, 1.0, 0.0).normalize();
        mesh.add_shape(&WallShape::CylinderInner { axis, radius: 0.25, half_length: 0.5 }, origin, &domain());
        assert_eq!(mesh.points.len(), 2 * CIRCLE_SEGMENTS);
        assert_eq!(mesh.polygons.len(), CIRCLE_SEGMENTS);
        for p in &mesh.points {
            let r = p - origin;
            let h = r.dot(&axis);
            assert!(((r - axis * h).norm() - 0.25).abs() < 1e-12 && (h.abs() - 0.5).abs() < 1e-12, "{p:?}");
        }
        assert!(mesh.polygons.iter().all(|q| q.len() == 4 && q.iter().all(|&i| (i as usize) < mesh.points.len())));
        let mut mesh = WallMesh::default();
        let half = Vec3::new(0.1, 0.2, 0.3);
        mesh.add_shape(&WallShape::Box { half }, origin, &domain());
        assert_eq!(mesh.points.len(), 8);
        assert!(mesh.points.iter().all(|p| (0..3).all(|a| ((p - origin)[a].abs() - half[a]).abs() < 1e-15)));
        // Each face's four corners share one coordinate at its bound.
        for face in &mesh.polygons {
            assert!((0..3).any(|a| face.iter().all(|&i| mesh.points[i as usize][a] == mesh.points[face[0] as usize][a])));
        }
    }

    #[test]
    fn a_plane_is_its_rectangle_or_spans_the_domain_and_an_orifice_is_an_annulus() {
        let mut mesh = WallMesh::default();
        let plane = WallShape::Plane { normal: Vec3::z(), u: Vec3::x(), half_u: 0.1, half_v: 0.2 };
        mesh.add_shape(&plane, Vec3::new(0.0, 0.0, 1.0), &domain());
        let xs: Vec<(f64, f64, f64)> = mesh.points.iter().map(|p| (p.x, p.y, p.z)).collect();
        assert_eq!(xs, [(-0.1, -0.2, 1.0), (0.1, -0.2, 1.0), (0.1, 0.2, 1.0), (-0.1, 0.2, 1.0)]);
        let mut mesh = WallMesh::default();
        mesh.add_shape(&WallShape::infinite_plane(Vec3::y()), Vec3::new(0.0, 2.0, 0.0), &domain());
        assert!(mesh.points.iter().all(|p| p.y == 2.0));
        assert!(mesh.points.iter().any(|p| p.x <= 0.0 && p.z <= 0.0) && mesh.points.iter().any(|p| p.x >= 1.0 && p.z >= 3.0), "{:?}", mesh.points);
        let mut mesh = WallMesh::default();
        mesh.add_shape(&WallShape::OrificePlate { normal: Vec3::z(), hole_radius: 0.1, outer_radius: 0.4 }, Vec3::zeros(), &domain());
        let radii: Vec<f64> = mesh.points.iter().map(|p| p.norm()).collect();
        assert!(radii[..CIRCLE_SEGMENTS].iter().all(|r| (r - 0.1).abs() < 1e-15) && radii[CIRCLE_SEGMENTS..].iter().all(|r| (r - 0.4).abs() < 1e-15));
        assert!(mesh.points.iter().all(|p| p.z == 0.0));
    }

    #[test]
    fn a_collection_lists_its_files_with_their_times() {
        let text = pvd(&[(0.0, "a_00000.vtp".into()), (1.5e-3, "a_00001.vtp".into())]);
        assert!(text.contains("<DataSet timestep=\"0.000000000000e0\" group=\"\" part=\"0\" file=\"a_00000.vtp\"/>"), "{text}");
        assert!(text.contains("timestep=\"1.500000000000e-3\""), "{text}");
    }
}
