//! The ParaView series of a run: every frame's particles and walls, listed with their times.

mod common;
use common::*;
use demcal_core::domain::Domain;
use demcal_core::math::Vec3;
use demcal_core::scene::SceneBuilder;
use demcal_core::vtk::{VtkSeries, WallMesh, CIRCLE_SEGMENTS};
use demcal_core::walls::{WallBody, WallMotion, WallShape};

/// The `(timestep, file)` of each data set of a ParaView collection, in order.
fn collection(path: &std::path::Path) -> Vec<(f64, String)> {
    let text = std::fs::read_to_string(path).unwrap();
    assert!(text.starts_with("<?xml") && text.contains("<VTKFile type=\"Collection\"") && text.trim_end().ends_with("</VTKFile>"), "{text}");
    let attr = |line: &str, name: &str| {
        let start = line.find(&format!("{name}=\"")).unwrap() + name.len() + 2;
        line[start..start + line[start..].find('"').unwrap()].to_string()
    };
    text.lines().filter(|l| l.starts_with("<DataSet ")).map(|l| (attr(l, "timestep").parse().unwrap(), attr(l, "file"))).collect()
}

/// The points of a VTK XML polydata file.
fn vtp_points(path: &std::path::Path) -> Vec<Vec3> {
    let text = std::fs::read_to_string(path).unwrap();
    let start = text.find("<Points>\n").unwrap();
    let body = &text[start..];
    let first = body.find(">\n").unwrap() + 2;
    let body = &body[first..];
    let first = body.find(">\n").unwrap() + 2;
    body[first..]
        .lines()
        .take_while(|l| !l.starts_with("</DataArray>"))
        .map(|l| {
            let x: Vec<f64> = l.split_whitespace().map(|v| v.parse().unwrap()).collect();
            Vec3::new(x[0], x[1], x[2])
        })
        .collect()
}

/// A box with a floor, a cylinder moving up at 0.1 m/s, a fixed fin and an orifice plate, and
/// a few spheres falling: four frames, each listed with its simulated time in both collections,
/// the cylinder drawn at its radius and where its body has moved to.
#[test]
fn a_series_lists_every_frame_with_its_time_and_draws_the_walls_where_they_are() {
    let reg = registry();
    let l = 0.02;
    let radius = 0.008;
    let speed = 0.1;
    let domain = Domain::new(Vec3::zeros(), Vec3::new(l, l, 0.04), [false; 3]);
    let centre = Vec3::new(0.01, 0.01, 0.02);
    let mut sim = SceneBuilder::new(domain)
        .material(material("m", 1e7, 0.5, 0.5))
        .contact(contact(&reg, "type = \"hertz_mindlin\""))
        .settings(settings(1e-5, 2e-4, Vec3::new(0.0, 0.0, -9.81)))
        .wall(WallBody::new("floor", WallMotion::Fixed), vec![(WallShape::infinite_plane(Vec3::z()), Vec3::zeros(), "m")])
        .wall(
            WallBody::new("tube", WallMotion::Velocity(Vec3::new(0.0, 0.0, speed))),
            vec![(WallShape::CylinderInner { axis: Vec3::z(), radius, half_length: 0.01 }, centre, "m")],
        )
        .wall(
            WallBody::new("parts", WallMotion::Fixed),
            vec![
                (WallShape::Box { half: Vec3::new(1e-3, 2e-3, 3e-3) }, Vec3::new(0.005, 0.005, 0.005), "m"),
                (WallShape::OrificePlate { normal: Vec3::z(), hole_radius: 2e-3, outer_radius: 6e-3 }, Vec3::new(0.01, 0.01, 0.03), "m"),
            ],
        )
        .build(&reg)
        .unwrap();
    for k in 0..5 {
        sphere(&mut sim, Vec3::new(0.006 + 0.002 * k as f64, 0.01, 0.01), Vec3::zeros(), 5e-4, false);
    }
    let dir = std::env::temp_dir().join(format!("demcal-vtk-series-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut series = VtkSeries::new(&dir);
    let (mut times, mut positions) = (Vec::new(), Vec::new());
    for _ in 0..4 {
        assert_eq!(series.write_frame(&sim).unwrap(), times.len());
        times.push(sim.time());
        positions.push(sim.particles().position.clone());
        sim.run_steps(100).unwrap();
    }
    assert_eq!(series.len(), 4);
    let (particles_pvd, walls_pvd) = series.collection_paths();
    assert_eq!(particles_pvd, dir.join("particles.pvd"));
    for (pvd, stem) in [(&particles_pvd, "particles"), (&walls_pvd, "walls")] {
        let sets = collection(pvd);
        assert_eq!(sets.iter().map(|s| s.1.clone()).collect::<Vec<_>>(), (0..4).map(|k| format!("{stem}_{k:05}.vtp")).collect::<Vec<_>>());
        for ((t, file), want) in sets.iter().zip(&times) {
            assert!((t - want).abs() <= 1e-12 * want.abs().max(1e-3), "{file}: time {t} for {want}");
            assert!(dir.join(file).is_file(), "{file} exists");
        }
        assert!(sets.windows(2).all(|w| w[1].0 > w[0].0), "times increase: {sets:?}");
    }
    // The particles' frame: a point per particle at its position.
    let last = vtp_points(&series.frame_paths(3).0);
    assert_eq!(last.len(), 5);
    assert!(last.iter().zip(&positions[3]).all(|(a, b)| (a - b).norm() < 1e-9 * 0.04));
    // The walls' frames: the floor's quad (4 points), the fin's 8 corners, the cylinder's and the
    // orifice's two rings; the cylinder at its radius about its axis, moved with its body.
    let mesh = WallMesh::of(&sim);
    assert_eq!(mesh.polygons.len(), 1 + 6 + 2 * CIRCLE_SEGMENTS);
    for frame in [0, 3] {
        let points = vtp_points(&series.frame_paths(frame).1);
        assert_eq!(points.len(), 4 + 8 + 4 * CIRCLE_SEGMENTS);
        let cylinder = &points[4..4 + 2 * CIRCLE_SEGMENTS];
        let lift = speed * times[frame];
        for p in cylinder {
            let rho = ((p.x - centre.x).powi(2) + (p.y - centre.y).powi(2)).sqrt();
            assert!((rho - radius).abs() < 1e-9 * radius, "at the radius: {rho}");
            let h = p.z - (centre.z + lift);
            assert!((h.abs() - 0.01).abs() < 1e-9, "at an end of the moved cylinder: {h}");
        }
        // The floor spans the domain in the plane z = 0.
        assert!(points[..4].iter().all(|p| p.z.abs() < 1e-15));
        let (min_x, max_x) = points[..4].iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.x), b.max(p.x)));
        assert!(min_x <= 0.0 && max_x >= l, "the floor covers the domain: {min_x} to {max_x}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
