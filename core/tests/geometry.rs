//! The geometry stage's parts: every loss against central finite differences in f64, λ_norm's schedule, the
//! edge table, the camera sampler, and the stage's refusals of bad input.

use glam::Vec3;
use lifelike_core::geometry::losses::{l_depth, l_lap, l_norm, l_sil, lambda_norm};
use lifelike_core::guidance::{CameraSampler, Guidance, NoGuidance, R_BODY, R_FACE};
use lifelike_core::mesh::icosphere;
use lifelike_core::render::diff::V3;
use lifelike_core::rng::SplitMix64;
use lifelike_core::topology::EdgeTable;

/// Central difference of a scalar function of a vector at index i.
fn fd(f: &dyn Fn(&[f64]) -> f64, x: &[f64], i: usize, h: f64) -> f64 {
    let (mut up, mut down) = (x.to_vec(), x.to_vec());
    up[i] += h;
    down[i] -= h;
    (f(&up) - f(&down)) / (2.0 * h)
}

fn assert_close(name: &str, analytic: f64, numeric: f64) {
    // f64 central differences of smooth functions at h = 1e-6 are good to ~1e-8 relative.
    assert!(
        (analytic - numeric).abs() <= 1e-6 * (1.0 + numeric.abs()),
        "{name}: analytic {analytic} vs finite difference {numeric}"
    );
}

#[test]
fn l_sil_gradient_matches_finite_differences() {
    let mut rng = SplitMix64::new(1);
    let n = 40;
    let m: Vec<f64> = (0..n).map(|_| rng.next_f32() as f64).collect();
    let s: Vec<f64> = (0..n).map(|_| (rng.next_f32() > 0.5) as u8 as f64).collect();
    let d_out: Vec<f64> = s.iter().map(|&s| if s > 0.5 { 0.0 } else { rng.next_f32() as f64 }).collect();
    let d_in: Vec<f64> = s.iter().map(|&s| if s > 0.5 { rng.next_f32() as f64 } else { 0.0 }).collect();
    let f = |m: &[f64]| l_sil(m, &s, &d_out, &d_in, 0.7).0;
    let (_, g) = l_sil(&m, &s, &d_out, &d_in, 0.7);
    for i in 0..n {
        assert_close(&format!("l_sil pixel {i}"), g[i], fd(&f, &m, i, 1e-6));
    }
    // Zero exactly when the silhouettes agree.
    assert_eq!(l_sil(&s, &s, &d_out, &d_in, 0.7).0, 0.0);
}

#[test]
fn l_depth_gradient_matches_finite_differences_and_ignores_holes_and_outliers() {
    let mut rng = SplitMix64::new(2);
    let n = 30;
    let sensor: Vec<f64> = (0..n).map(|i| if i % 7 == 0 { 0.0 } else { 2.0 + rng.next_f32() as f64 * 0.1 }).collect();
    // Residuals in the quadratic zone, the linear zone and beyond the gate.
    let rendered: Vec<f64> = sensor
        .iter()
        .enumerate()
        .map(|(i, &d)| d + [0.005, -0.01, 0.05, -0.08, 0.3][i % 5] + 1e-4 * i as f64)
        .collect();
    let covered = vec![true; n];
    let mask: Vec<bool> = (0..n).map(|i| i % 11 != 3).collect();
    let f = |r: &[f64]| l_depth(r, &covered, &sensor, &mask, 0.02, 0.15).0;
    let (_, g) = l_depth(&rendered, &covered, &sensor, &mask, 0.02, 0.15);
    for i in 0..n {
        assert_close(&format!("l_depth pixel {i}"), g[i], fd(&f, &rendered, i, 1e-7));
        let ignored = sensor[i] == 0.0 || !mask[i] || (rendered[i] - sensor[i]).abs() > 0.15;
        if ignored {
            assert_eq!(g[i], 0.0, "pixel {i} (hole, outside the mask or past the gate) does not pull");
        }
    }
}

#[test]
fn l_norm_gradient_matches_finite_differences() {
    let mut rng = SplitMix64::new(3);
    let n = 12;
    let rendered: Vec<f64> = (0..3 * n).map(|_| rng.range(-1.0, 1.0) as f64).collect();
    let estimated: Vec<f64> = (0..3 * n).map(|_| rng.range(-1.0, 1.0) as f64).collect();
    let valid: Vec<bool> = (0..n).map(|i| i % 4 != 0).collect();
    let f = |r: &[f64]| l_norm(r, &estimated, &valid).0;
    let (_, g) = l_norm(&rendered, &estimated, &valid);
    for i in 0..3 * n {
        assert_close(&format!("l_norm value {i}"), g[i], fd(&f, &rendered, i, 1e-6));
    }
}

#[test]
fn l_lap_gradient_matches_finite_differences_and_vanishes_on_a_regular_flat_grid() {
    let (positions, triangles) = icosphere(1);
    let mut rng = SplitMix64::new(4);
    let p: Vec<V3<f64>> =
        positions.iter().map(|v| [0, 1, 2].map(|c| v[c] as f64 + 0.05 * rng.range(-1.0, 1.0) as f64)).collect();
    let edges = EdgeTable::of(&triangles).edges;
    let flat: Vec<f64> = p.iter().flatten().copied().collect();
    let f = |x: &[f64]| {
        let q: Vec<V3<f64>> = x.chunks(3).map(|c| [c[0], c[1], c[2]]).collect();
        l_lap(&q, &edges).0
    };
    let (_, g) = l_lap(&p, &edges);
    for i in 0..flat.len() {
        assert_close(&format!("l_lap coordinate {i}"), g[i / 3][i % 3], fd(&f, &flat, i, 1e-6));
    }
    // A vertex in the middle of a regular grid is the mean of its neighbours: zero loss there.
    let grid: Vec<V3<f64>> =
        vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, -1.0, 0.0]];
    let star = [[0, 1], [0, 2], [0, 3], [0, 4]];
    let (_, g) = l_lap(&grid, &star);
    assert!(g[0].iter().all(|x| x.abs() < 1e-12), "{:?}", g[0]);
}

#[test]
fn lambda_norm_follows_the_two_round_cosine_annealing() {
    let (base, tc, tf) = (1e4, 5000, 5000);
    assert_eq!(lambda_norm(base, 0, tc, tf), base);
    assert!((lambda_norm(base, 2500, tc, tf) - 0.5 * base).abs() < 1e-2);
    assert!(lambda_norm(base, 4999, tc, tf) < 1e-2 * base);
    assert_eq!(lambda_norm(base, 5000, tc, tf), base, "the second round restarts at the base");
    assert!((lambda_norm(base, 7500, tc, tf) - 0.5 * base).abs() < 1e-2);
}

#[test]
fn the_edge_table_finds_every_edge_and_neighbour_of_a_closed_mesh_and_the_holes_of_an_open_one() {
    let (positions, triangles) = icosphere(2);
    let table = EdgeTable::of(&triangles);
    // Euler: V - E + F = 2 for a sphere.
    assert_eq!(positions.len() as i64 - table.edges.len() as i64 + triangles.len() as i64, 2);
    assert!(table.uses.iter().all(|&u| u == (1, 1)), "every edge once each way");
    let neighbours = table.neighbours();
    for (t, n) in neighbours.iter().enumerate() {
        for k in 0..3 {
            let (a, b) = (triangles[t][k], triangles[t][(k + 1) % 3]);
            let other = triangles[n[k] as usize];
            assert!(other.contains(&a) && other.contains(&b) && n[k] as usize != t, "triangle {t} edge {k}");
        }
    }
    let open = &triangles[1..];
    let stats = lifelike_core::dmtet::Topology::of(open);
    assert_eq!((stats.boundary_edges, stats.non_manifold_edges), (3, 0));
    assert!(!stats.is_closed_manifold());
    assert!(lifelike_core::dmtet::Topology::of(&triangles).is_closed_manifold());
}

#[test]
fn the_camera_sampler_stays_in_the_papers_ranges() {
    let (centre, head, scale) = (Vec3::new(0.0, 0.9, 0.0), Vec3::new(0.0, 1.6, 0.0), 1.7);
    let mut sampler = CameraSampler::new(centre, head, scale, 64, 9);
    let mut faces = 0;
    for _ in 0..2000 {
        let v = sampler.sample();
        let eye = v.camera.eye();
        if v.face {
            faces += 1;
            let r = (eye - head).length() / scale;
            assert!((R_FACE.0 - 1e-4..=R_FACE.1 + 1e-4).contains(&r), "face radius {r}");
            assert!(v.azimuth_deg.abs() <= 90.0);
        } else {
            let r = Vec3::new(eye.x, 0.0, eye.z).length() / scale;
            assert!((R_BODY.0 - 1e-4..=R_BODY.1 + 1e-4).contains(&r), "body radius {r}");
            assert!(((eye.y - centre.y) / scale).abs() <= 0.4 + 1e-4);
        }
    }
    // P_face = 0.3: 600 of 2000 expected, binomial sd ~20.
    assert!((520..=680).contains(&faces), "{faces} face cameras of 2000");
    let mut none = NoGuidance;
    assert!(!none.is_active() && none.sds_gradient(&[0.0; 3], &sampler.sample(), true, 0).is_none());
}
