//! The texture stage's parts: the atlas (no overlap, bounded stretch) on the body and on a marching-tetrahedra
//! surface, a constant colour that survives every chart border after baking, the occlusion mask of L_recon on a
//! hand-made scene, and the gradients of L_recon and L_CD against finite differences.

use glam::{Vec2, Vec3};
use lifelike_core::body::{BodyModel, ShapeParams};
use lifelike_core::camera::Camera;
use lifelike_core::dmtet::{bcc_lattice, marching_tets};
use lifelike_core::matte::PersonMask;
use lifelike_core::mesh::SkinnedMesh;
use lifelike_core::render::raster::for_each_covered_pixel;
use lifelike_core::render::{Light, shade_textured};
use lifelike_core::texture::atlas::{Atlas, MIN_AXIS_COSINE, build_atlas};
use lifelike_core::texture::losses::{l_cd, l_recon};
use lifelike_core::texture::stage::occlusion_mask;

fn body_mesh() -> (Vec<Vec3>, Vec<[u32; 3]>) {
    let model = BodyModel::load_default().unwrap();
    let v = model.shape(&ShapeParams::default());
    (v[..model.body_vertex_count].to_vec(), model.triangles.clone())
}

/// A torus lying in the x-z plane: seen along ±y its far side is behind its near side (the fold test must split
/// it), and it has a hole.
fn torus_mesh() -> (Vec<Vec3>, Vec<[u32; 3]>) {
    let f = |p: Vec3| (Vec2::new(Vec2::new(p.x, p.z).length() - 0.3, p.y)).length() - 0.1;
    let h = 0.02;
    let grid = bcc_lattice(Vec3::splat(-0.5), Vec3::splat(0.5), h, |c| f(c).abs() < 2.0 * h).unwrap();
    let sdf: Vec<f32> = grid.vertices.iter().map(|&p| f(p)).collect();
    let m = marching_tets(&grid, &sdf, None).unwrap();
    (m.positions, m.triangles)
}

struct Coverage {
    covered: usize,
    /// Texels claimed by triangles of two different charts.
    across_charts: usize,
    /// Texels claimed twice within one chart by triangles that share no vertex (a fold).
    folds: usize,
}

fn coverage(atlas: &Atlas, triangles: &[[u32; 3]]) -> Coverage {
    let s = atlas.size;
    let mut owner = vec![u32::MAX; (s * s) as usize];
    let mut c = Coverage { covered: 0, across_charts: 0, folds: 0 };
    for (t, uv) in atlas.corner_uv.iter().enumerate() {
        for q in uv {
            assert!((0.0..=1.0).contains(&q.x) && (0.0..=1.0).contains(&q.y), "uv {q} outside the texture");
        }
        for_each_covered_pixel(uv.map(|q| q * s as f32), s, s, |x, y, _| {
            let i = (y * s + x) as usize;
            let o = owner[i];
            if o == u32::MAX {
                owner[i] = t as u32;
                c.covered += 1;
            } else if atlas.chart_of_triangle[o as usize] != atlas.chart_of_triangle[t] {
                c.across_charts += 1;
            } else if !triangles[o as usize].iter().any(|v| triangles[t].contains(v)) {
                c.folds += 1;
            }
        });
    }
    c
}

#[test]
fn the_atlas_of_the_body_and_of_a_marching_tets_torus_has_no_overlap_and_bounded_stretch() {
    for (name, (positions, triangles), min_fill) in
        [("body", body_mesh(), 0.25), ("marching-tets torus", torus_mesh(), 0.25)]
    {
        let atlas = build_atlas(&positions, &triangles, 1024);
        let c = coverage(&atlas, &triangles);
        let fill = c.covered as f32 / (1024.0 * 1024.0);
        let within = atlas.area_within_stretch(&positions, &triangles, 1.0 / MIN_AXIS_COSINE);
        println!(
            "{name}: {} triangles, {} charts, {:.0} texels/m, {:.1}% of the texture covered, {} texels across charts, {} folded, {:.2}% of the area within stretch 2",
            triangles.len(),
            atlas.charts,
            atlas.texels_per_metre,
            100.0 * fill,
            c.across_charts,
            c.folds,
            100.0 * within
        );
        assert_eq!(c.across_charts, 0, "{name}: charts overlap");
        // A texel centre on an edge shared through a chain of slivers can count twice; real folds would be
        // whole regions.
        assert!(c.folds as f32 <= 1e-3 * c.covered as f32, "{name}: {} folded texels", c.folds);
        assert!(within >= 0.99, "{name}: only {:.2}% of the area within the stretch bound", 100.0 * within);
        assert!(fill >= min_fill, "{name}: the charts fill only {:.1}% of the texture", 100.0 * fill);
    }
}

#[test]
fn a_constant_colour_stays_constant_across_every_chart_border_after_baking() {
    let (positions, triangles) = torus_mesh();
    let atlas = build_atlas(&positions, &triangles, 256);
    let colour = Vec3::new(0.62, 0.18, 0.33);
    let texels = atlas.texels();
    let image = atlas.bake(&texels.iter().map(|&(t, _, _)| (t, colour)).collect::<Vec<_>>());
    let tolerance = 1.0 / 255.0;
    // Bilinear lookups at every corner and edge midpoint, where charts end.
    let mut checked = 0;
    for uv in &atlas.corner_uv {
        for k in 0..3 {
            for q in [uv[k], 0.5 * (uv[k] + uv[(k + 1) % 3])] {
                let got = image.sample(q);
                assert!((got - colour).abs().max_element() <= tolerance, "at uv {q}: {got} instead of {colour}");
                checked += 1;
            }
        }
    }
    // Two mip levels down (box filtered), the borders still read the chart's colour.
    let mut mip = image.clone();
    for _ in 0..2 {
        let (w, h) = (mip.width / 2, mip.height / 2);
        let mut next = lifelike_core::image::LinearImage::new(w, h, Vec3::ZERO);
        for y in 0..h {
            for x in 0..w {
                let sum = mip.get(2 * x, 2 * y)
                    + mip.get(2 * x + 1, 2 * y)
                    + mip.get(2 * x, 2 * y + 1)
                    + mip.get(2 * x + 1, 2 * y + 1);
                next.set(x, y, sum / 4.0);
            }
        }
        mip = next;
    }
    for uv in &atlas.corner_uv {
        for q in uv {
            let got = mip.sample(*q);
            assert!((got - colour).abs().max_element() <= tolerance, "mip 2 at uv {q}: {got}");
        }
    }
    // A close-up render: every covered pixel is the colour.
    let mut uvs = Vec::new();
    let mut split_positions = Vec::new();
    let mut split_triangles = Vec::new();
    for (t, tri) in triangles.iter().enumerate() {
        let base = split_positions.len() as u32;
        for k in 0..3 {
            split_positions.push(positions[tri[k] as usize]);
            uvs.push(atlas.corner_uv[t][k]);
        }
        split_triangles.push([base, base + 1, base + 2]);
    }
    let n = split_positions.len();
    let mesh = SkinnedMesh {
        normals: vec![Vec3::Z; n],
        uvs,
        triangles: split_triangles,
        joints: vec![[0; 4]; n],
        weights: vec![[1.0, 0.0, 0.0, 0.0]; n],
        source_vertex: vec![0; n],
        positions: split_positions,
    };
    let unlit = Light { direction: Vec3::Z, ambient: 1.0, diffuse: 0.0, background: Vec3::ZERO };
    let camera = Camera::look_at(Vec3::new(0.0, 0.8, 0.9), Vec3::ZERO, Vec3::Y, 384, 384, 40.0);
    let render = shade_textured(&mesh, &image, &camera, &unlit);
    let mut pixels = 0;
    for p in &render.pixels {
        if *p != Vec3::ZERO {
            assert!((*p - colour).abs().max_element() <= tolerance, "rendered {p}");
            pixels += 1;
        }
    }
    println!("{} charts: {checked} border lookups, {pixels} rendered pixels, all within 1/255", atlas.charts);
    assert!(pixels > 10_000);
}

#[test]
fn the_occlusion_mask_drops_occlusion_edges_the_outline_and_grazing_surfaces() {
    // A backdrop quad at z = 0, an occluder covering its left half at z = 0.3, and a quad turned 85 degrees
    // from the camera on the right; the person mask is everything the surfaces cover.
    let quad = |c: [Vec3; 4]| (c.to_vec(), vec![[0u32, 1, 2], [0, 2, 3]]);
    let mut positions = Vec::new();
    let mut triangles = Vec::new();
    let add = |(p, t): (Vec<Vec3>, Vec<[u32; 3]>), positions: &mut Vec<Vec3>, triangles: &mut Vec<[u32; 3]>| {
        let base = positions.len() as u32;
        positions.extend(p);
        triangles.extend(t.iter().map(|tri| tri.map(|v| v + base)));
    };
    add(
        quad([
            Vec3::new(-0.5, -0.5, 0.0),
            Vec3::new(0.3, -0.5, 0.0),
            Vec3::new(0.3, 0.5, 0.0),
            Vec3::new(-0.5, 0.5, 0.0),
        ]),
        &mut positions,
        &mut triangles,
    );
    add(
        quad([
            Vec3::new(-0.5, -0.5, 0.3),
            Vec3::new(-0.1, -0.5, 0.3),
            Vec3::new(-0.1, 0.5, 0.3),
            Vec3::new(-0.5, 0.5, 0.3),
        ]),
        &mut positions,
        &mut triangles,
    );
    let (c, s) = (85f32.to_radians().cos(), 85f32.to_radians().sin());
    add(
        quad([
            Vec3::new(0.35, -0.5, 0.0),
            Vec3::new(0.35 + 0.15 * c, -0.5, -0.15 * s),
            Vec3::new(0.35 + 0.15 * c, 0.5, -0.15 * s),
            Vec3::new(0.35, 0.5, 0.0),
        ]),
        &mut positions,
        &mut triangles,
    );
    let camera = Camera::look_at(Vec3::new(0.0, 0.0, 3.0), Vec3::ZERO, Vec3::Y, 200, 200, 30.0);
    let raster = lifelike_core::render::rasterize(&camera, &positions, &triangles);
    let mask = PersonMask {
        width: 200,
        height: 200,
        inside: raster.triangle.iter().map(|&t| t != lifelike_core::render::raster::NO_TRIANGLE).collect(),
    };
    let m = occlusion_mask(&camera, &positions, &triangles, &mask);
    let column = |x: f32| {
        let (xy, _) = camera.project(Vec3::new(x, 0.0, 0.0));
        xy.x
    };
    let edge = camera.project(Vec3::new(-0.1, 0.0, 0.3)).0.x;
    let (mut near_edge, mut near_edge_kept, mut clear, mut clear_kept, mut grazing_kept) = (0, 0, 0, 0, 0);
    for y in 60..140u32 {
        for x in 0..200u32 {
            let i = (y * 200 + x) as usize;
            let px = x as f32 + 0.5;
            if !mask.inside[i] {
                assert!(!m[i], "pixel ({x}, {y}) outside the person pulls");
                continue;
            }
            let tri = raster.triangle[i] as usize;
            if tri >= 4 {
                grazing_kept += m[i] as usize;
            } else if (px - edge).abs() <= 2.0 {
                near_edge += 1;
                near_edge_kept += m[i] as usize;
            } else if (px - edge).abs() > 4.0 && px > column(-0.45) + 4.0 && px < column(0.25) - 4.0 {
                clear += 1;
                clear_kept += m[i] as usize;
            }
        }
    }
    println!(
        "near the occluder's edge {near_edge_kept}/{near_edge} kept, clear {clear_kept}/{clear}, grazing {grazing_kept}"
    );
    assert!(near_edge > 100 && near_edge_kept == 0, "pixels at the occlusion edge pull");
    assert!(clear > 1000 && clear_kept == clear, "clear pixels are dropped");
    assert_eq!(grazing_kept, 0, "the grazing quad pulls");
    // The outline: pixels within 2 px of the mask border never pull.
    let outline = lifelike_core::matte::distance_to(&mask.inside.iter().map(|&v| !v).collect::<Vec<_>>(), 200, 200);
    assert!(m.iter().zip(&outline).all(|(&k, &d)| !k || d >= 2.0));
}

fn random_colours(n: usize, seed: u64) -> Vec<Vec3> {
    let mut rng = lifelike_core::rng::SplitMix64::new(seed);
    (0..n).map(|_| Vec3::new(rng.next_f32(), rng.next_f32(), rng.next_f32())).collect()
}

fn check_gradient(name: &str, f: fn(&[Vec3], &[Vec3]) -> (f32, Vec<Vec3>), x: &[Vec3], y: &[Vec3]) {
    let (_, grad) = f(x, y);
    let eps = 1e-3f32;
    let mut worst = 0.0f32;
    for i in 0..x.len() {
        for c in 0..3 {
            let mut plus = x.to_vec();
            let mut minus = x.to_vec();
            plus[i][c] += eps;
            minus[i][c] -= eps;
            let numeric = (f(&plus, y).0 as f64 - f(&minus, y).0 as f64) / (2.0 * eps as f64);
            let analytic = grad[i][c] as f64;
            let err = (numeric - analytic).abs() / (analytic.abs().max(numeric.abs()).max(1e-3));
            worst = worst.max(err as f32);
        }
    }
    println!("{name}: worst relative gradient error {worst:.2e}");
    assert!(worst < 2e-2, "{name}: gradient off by {worst}");
}

#[test]
fn l_recon_and_l_cd_gradients_match_finite_differences() {
    let x = random_colours(24, 1);
    let y = random_colours(24, 2);
    check_gradient("L_recon", l_recon, &x, &y);
    // L_CD: point sets of different sizes; small steps do not change the nearest neighbours of random points.
    let y = random_colours(37, 3);
    check_gradient("L_CD", l_cd, &x, &y);
    // The chamfer distance of a set to itself is zero, and grows when one colour moves.
    assert_eq!(l_cd(&y, &y).0, 0.0);
    let mut moved = y.clone();
    moved[0] += Vec3::splat(0.3);
    assert!(l_cd(&moved, &y).0 > 0.0);
}
