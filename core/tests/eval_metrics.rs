//! The evaluation metrics on analytic cases (issue 6): surface distances, normal images, PSNR, SSIM, FLIP,
//! heat maps and the LPIPS stand-in. Deterministic: fixed seeds, procedural images.

use glam::{Mat3, Vec3};
use lifelike_core::Error;
use lifelike_core::body::{BodyModel, ShapeParams};
use lifelike_core::eval::*;
use lifelike_core::image::{LinearImage, srgb_to_linear};
use lifelike_core::mesh::vertex_normals;
use lifelike_core::rng::SplitMix64;
use std::sync::OnceLock;

struct Mesh {
    positions: Vec<Vec3>,
    triangles: Vec<[u32; 3]>,
}

impl Mesh {
    fn surface(&self) -> Surface<'_> {
        Surface::new("test", &self.positions, &self.triangles).expect("valid mesh")
    }
}

/// The default MakeHuman body (13,380 vertices), body triangles only.
fn body() -> &'static Mesh {
    static BODY: OnceLock<Mesh> = OnceLock::new();
    BODY.get_or_init(|| {
        let model = BodyModel::load_default().expect("shipped body asset loads");
        let mut positions = model.shape(&ShapeParams::default());
        positions.truncate(model.body_vertex_count);
        Mesh { positions, triangles: model.triangles.clone() }
    })
}

/// A geodesic sphere of `radius`: the core's icosphere subdivided `levels` times.
fn icosphere(radius: f32, levels: u32) -> Mesh {
    let (positions, triangles) = lifelike_core::mesh::icosphere(levels);
    Mesh { positions: positions.into_iter().map(|p| p * radius).collect(), triangles }
}

fn uniform_in_box(rng: &mut SplitMix64, lo: Vec3, hi: Vec3) -> Vec3 {
    Vec3::new(rng.range(lo.x, hi.x), rng.range(lo.y, hi.y), rng.range(lo.z, hi.z))
}

fn bounds(points: &[Vec3]) -> (Vec3, Vec3) {
    points.iter().fold((Vec3::splat(f32::MAX), Vec3::splat(f32::MIN)), |(lo, hi), &p| (lo.min(p), hi.max(p)))
}

// ---------------------------------------------------------------------------------------------------------------
// Surface distances
// ---------------------------------------------------------------------------------------------------------------

/// An exact distance by another route, in f64: the plane projection if it falls inside, else the nearest edge.
fn reference_distance(p: Vec3, a: Vec3, b: Vec3, c: Vec3) -> f32 {
    let [p, a, b, c] = [p, a, b, c].map(|v| v.as_dvec3());
    let segment = |a: glam::DVec3, b: glam::DVec3| {
        let t = ((p - a).dot(b - a) / (b - a).length_squared()).clamp(0.0, 1.0);
        (a + (b - a) * t).distance(p)
    };
    let n = (b - a).cross(c - a).normalize();
    let q = p - n * (p - a).dot(n);
    let inside = [(a, b), (b, c), (c, a)].iter().all(|&(u, v)| (v - u).cross(q - u).dot(n) >= 0.0);
    (if inside { (p - q).length() } else { segment(a, b).min(segment(b, c)).min(segment(c, a)) }) as f32
}

#[test]
fn point_to_triangle_distance_matches_an_independent_exact_method_on_random_cases() {
    let mut rng = SplitMix64::new(0x7e57);
    let (mut worst, mut worst_sliver) = (0.0f32, 0.0f32);
    for case in 0..20_000 {
        let (lo, hi) = (Vec3::splat(-1.0), Vec3::splat(1.0));
        let (a, b, mut c) =
            (uniform_in_box(&mut rng, lo, hi), uniform_in_box(&mut rng, lo, hi), uniform_in_box(&mut rng, lo, hi));
        let sliver = case % 10 == 0;
        if sliver {
            // Slivers: c almost on the line ab.
            c = a.lerp(b, rng.range(-0.5, 1.5)) + uniform_in_box(&mut rng, lo, hi) * 1e-3;
        }
        let p = uniform_in_box(&mut rng, lo * 2.0, hi * 2.0);
        let exact = point_triangle_distance(p, a, b, c);
        let q = closest_point_on_triangle(p, a, b, c);
        let error = (exact - reference_distance(p, a, b, c)).abs();
        if sliver {
            worst_sliver = worst_sliver.max(error)
        } else {
            worst = worst.max(error)
        }
        // No vertex is nearer than the closest point, which lies on the triangle's plane (a sliver's normal is
        // too noisy in f32 to check that).
        assert!(exact <= p.distance(a).min(p.distance(b)).min(p.distance(c)) + 1e-6);
        let n = (b - a).cross(c - a).normalize();
        assert!(sliver || (q - a).dot(n).abs() < 1e-5, "case {case}: closest point off the plane");
    }
    eprintln!("point-triangle distance vs f64 reference: worst {worst} (slivers {worst_sliver})");
    assert!(worst < 2e-6 && worst_sliver < 2e-6, "largest disagreement with the reference: {worst}, {worst_sliver}");

    // Degenerate triangles have a defined answer: the distance to their segment (or point).
    let p = Vec3::new(0.5, 1.0, 0.0);
    let d = point_triangle_distance(p, Vec3::ZERO, Vec3::X, Vec3::X * 0.5);
    assert!((d - 1.0).abs() < 1e-6, "collinear: {d}");
    let d = point_triangle_distance(p, Vec3::Y * 3.0, Vec3::Y * 3.0, Vec3::Y * 3.0);
    assert!((d - p.distance(Vec3::Y * 3.0)).abs() < 1e-6, "coincident: {d}");
}

#[test]
fn the_bvh_finds_the_same_closest_triangle_distance_as_brute_force() {
    let mesh = body();
    let surface = mesh.surface();
    let index = SurfaceIndex::build(&surface);
    let (lo, hi) = bounds(&mesh.positions);
    let mut rng = SplitMix64::new(11);
    let mut queries: Vec<Vec3> = (0..300).map(|_| uniform_in_box(&mut rng, lo - 0.3, hi + 0.3)).collect();
    // Near-surface queries are the common case of the metric.
    queries.extend(
        sample_points(&surface, 200, 5)
            .iter()
            .map(|p| *p + uniform_in_box(&mut rng, Vec3::splat(-0.02), Vec3::splat(0.02))),
    );
    for p in queries {
        let brute = (0..mesh.triangles.len())
            .map(|t| {
                let [a, b, c] = surface.corners(t);
                point_triangle_distance(p, a, b, c)
            })
            .fold(f32::INFINITY, f32::min);
        let found = index.closest(p);
        assert_eq!(found.distance, brute, "query {p}");
        let [a, b, c] = surface.corners(found.triangle as usize);
        assert_eq!(point_triangle_distance(p, a, b, c), brute);
    }
}

#[test]
fn samples_are_deterministic_on_the_surface_and_uniform_by_area() {
    let surface = body().surface();
    let first = sample_points(&surface, MIN_SAMPLES, 42);
    assert_eq!(first, sample_points(&surface, MIN_SAMPLES, 42));
    assert_ne!(first, sample_points(&surface, MIN_SAMPLES, 43));
    let index = SurfaceIndex::build(&surface);
    let off_surface = index.distances(&first).into_iter().fold(0.0f32, f32::max);
    assert!(off_surface < 1e-6, "a sample lies {off_surface} m off the surface");

    // Two triangles of areas 1 and 3 (and a zero-area one that must never be picked).
    let positions = [
        Vec3::ZERO,
        Vec3::X,
        Vec3::Y * 2.0,
        Vec3::new(5.0, 0.0, 0.0),
        Vec3::new(8.0, 0.0, 0.0),
        Vec3::new(5.0, 2.0, 0.0),
        Vec3::new(9.0, 9.0, 9.0),
    ];
    let triangles = [[0, 1, 2], [3, 4, 5], [6, 6, 6]];
    let surface = Surface::new("two triangles", &positions, &triangles).unwrap();
    let n = 40_000;
    let points = sample_points(&surface, n, 1);
    let right = points.iter().filter(|p| p.x >= 4.0).count() as f64 / n as f64;
    // Binomial: expected 0.75, sd sqrt(0.75 * 0.25 / n) = 0.0022; 4 sd.
    assert!((right - 0.75).abs() < 0.0088, "fraction on the larger triangle: {right}");
    assert!(points.iter().all(|p| p.z == 0.0));
    // Uniform inside a triangle: the mean is its centroid (sd of the mean ~ 0.3 / sqrt(10k) = 0.003).
    let left: Vec<Vec3> = points.iter().copied().filter(|p| p.x < 4.0).collect();
    let mean = left.iter().sum::<Vec3>() / left.len() as f32;
    assert!((mean - Vec3::new(1.0 / 3.0, 2.0 / 3.0, 0.0)).length() < 0.015, "centroid of samples {mean}");
}

#[test]
fn identical_meshes_score_zero() {
    let surface = body().surface();
    let d = surface_distances(&surface, &surface, MIN_SAMPLES, 3).unwrap();
    // Samples are barycentric combinations of the triangle's corners: f32 rounding at ~1 m scale, ~1e-7 m.
    assert!(d.p2s < 1e-6 && d.reverse < 1e-6 && d.chamfer < 1e-6, "{d:?}");
    assert_eq!(p2s(&surface, &surface, MIN_SAMPLES, 3).unwrap(), d.p2s);
    assert_eq!(chamfer(&surface, &surface, MIN_SAMPLES, 3).unwrap(), d.chamfer);
}

/// A sphere mesh with its vertices moved 1 cm along the sphere's normals is the same mesh scaled by s = (R+d)/R.
/// Every sample's distance is at most d (the matching point of the other mesh is (s-1)|p| <= d away) and at least
/// s h_min - R (the outer mesh contains the ball of radius s h_min, h_min the smallest face-plane distance of the
/// inner one; the inner mesh lies in the ball of radius R). For R = 0.3 m and 5 subdivisions that is
/// [0.99 cm, 1 cm], in both directions.
#[test]
fn a_sphere_offset_by_1_cm_along_its_normals_scores_1_cm() {
    let (radius, offset) = (0.3f32, 0.01f32);
    let inner = icosphere(radius, 5);
    let outer = Mesh {
        positions: inner.positions.iter().map(|p| *p + p.normalize() * offset).collect(),
        triangles: inner.triangles.clone(),
    };
    let h_min = inner
        .triangles
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| inner.positions[i as usize]);
            (b - a).cross(c - a).normalize().dot(a).abs()
        })
        .fold(f32::INFINITY, f32::min);
    let lower = (radius + offset) / radius * h_min - radius;
    let d = surface_distances(&inner.surface(), &outer.surface(), 20_000, 9).unwrap();
    eprintln!("sphere offset 1 cm: {d:?}, analytic bounds [{lower}, {offset}]");
    for v in [d.p2s, d.reverse, d.chamfer] {
        assert!(v >= lower - 1e-6 && v <= offset + 1e-6, "{v} outside [{lower}, {offset}]");
    }
}

/// On the body each sample's distance is still at most 1 cm (the matching point on the other mesh is
/// d |sum w_i n_i| <= d away); it is less where the 1 cm offset folds over itself: between fingers and toes,
/// in the armpits and the crotch, where surfaces are closer than 2 cm. Those regions are a small share of the area,
/// so the mean stays within 5% below 1 cm (measured: see the report line).
#[test]
fn the_body_offset_by_1_cm_along_its_vertex_normals_scores_about_1_cm() {
    let mesh = body();
    let normals = vertex_normals(&mesh.positions, &mesh.triangles);
    let offset = Mesh {
        positions: mesh.positions.iter().zip(&normals).map(|(p, n)| *p + *n * 0.01).collect(),
        triangles: mesh.triangles.clone(),
    };
    let d = surface_distances(&mesh.surface(), &offset.surface(), MIN_SAMPLES, 21).unwrap();
    eprintln!("body offset 1 cm: {d:?}");
    for v in [d.p2s, d.reverse, d.chamfer] {
        assert!(v > 0.0095 && v <= 0.01 + 1e-6, "{v}");
    }
}

#[test]
fn degenerate_meshes_give_clear_errors() {
    let tri = [Vec3::ZERO, Vec3::X, Vec3::Y];
    let expect_invalid = |r: Result<Surface, Error>, needle: &str| match r {
        Err(Error::Invalid(m)) => assert!(m.contains(needle), "{m:?} lacks {needle:?}"),
        other => panic!("expected Invalid({needle}), got {other:?}"),
    };
    expect_invalid(Surface::new("prediction", &tri, &[]), "no triangles");
    expect_invalid(Surface::new("prediction", &tri, &[[0, 1, 3]]), "indexes past");
    expect_invalid(Surface::new("prediction", &[Vec3::ZERO, Vec3::X, Vec3::NAN], &[[0, 1, 2]]), "not finite");
    expect_invalid(
        Surface::new("prediction", &[Vec3::ZERO, Vec3::X, Vec3::X * 2.0], &[[0, 1, 2]]),
        "zero surface area",
    );
    let good = Surface::new("ground truth", &tri, &[[0, 1, 2]]).unwrap();
    assert!(matches!(p2s(&good, &good, 0, 1), Err(Error::Invalid(_))));

    // Zero-area triangles among good ones are fine and still count as surface.
    let positions = [Vec3::ZERO, Vec3::X, Vec3::Y, Vec3::new(0.0, 0.0, 1.0), Vec3::new(1.0, 0.0, 1.0)];
    let with_sliver = Surface::new("prediction", &positions, &[[0, 1, 2], [3, 4, 4]]).unwrap();
    let index = SurfaceIndex::build(&with_sliver);
    assert!((index.closest(Vec3::new(0.5, 0.0, 1.2)).distance - 0.2).abs() < 1e-6);
    assert_eq!(index.closest(Vec3::NAN).distance, f32::INFINITY);
}

// ---------------------------------------------------------------------------------------------------------------
// Normal images
// ---------------------------------------------------------------------------------------------------------------

#[test]
fn orbit_cameras_circle_the_centre_at_the_given_distance() {
    let centre = Vec3::new(0.0, 0.9, 0.0);
    let cams = orbit_cameras(centre, 3.0, EVAL_IMAGE_SIZE, 30.0);
    let eyes = [Vec3::Z, Vec3::X, -Vec3::Z, -Vec3::X].map(|d| centre + 3.0 * d);
    for (cam, eye) in cams.iter().zip(eyes) {
        assert!((cam.eye() - eye).length() < 1e-4, "{} vs {eye}", cam.eye());
        let (px, depth) = cam.project(centre);
        assert!((px - glam::Vec2::splat(256.0)).length() < 1e-3 && (depth - 3.0).abs() < 1e-4);
        assert_eq!((cam.width, cam.height), (512, 512));
    }
    let (lo, hi) = bounds(&body().positions);
    let framed = orbit_cameras_framing(lo, hi, 512).unwrap();
    for cam in &framed {
        for corner in [lo, hi, Vec3::new(lo.x, hi.y, lo.z), Vec3::new(hi.x, lo.y, hi.z)] {
            let (px, _) = cam.project(corner);
            assert!(px.x >= 0.0 && px.y >= 0.0 && px.x < 512.0 && px.y < 512.0, "{corner} falls outside the frame");
        }
    }
    assert!(orbit_cameras_framing(Vec3::ONE, Vec3::ONE, 512).is_err());
}

#[test]
fn orthographic_views_keep_the_scale_through_the_depth_of_a_person() {
    let (lo, hi) = bounds(&body().positions);
    let ortho = orbit_cameras_orthographic(lo, hi, 512).unwrap();
    let perspective = orbit_cameras_framing(lo, hi, 512).unwrap();
    let centre = 0.5 * (lo + hi);
    // A 10 cm bar at the front and at the back of the bounds (0.5 m apart along the view): the same length in
    // pixels within 0.1% orthographically, over 10% apart in the perspective framing (3.7 m away).
    for (k, cam) in ortho.iter().enumerate() {
        let towards = (cam.eye() - centre).normalize();
        let across = towards.cross(Vec3::Y);
        let length = |c: &lifelike_core::camera::Camera, at: Vec3| {
            (c.project(at + 0.05 * across).0 - c.project(at - 0.05 * across).0).length()
        };
        let (front, back) = (centre + 0.25 * towards, centre - 0.25 * towards);
        let ratio = length(cam, front) / length(cam, back);
        assert!((ratio - 1.0).abs() < 1e-3, "view {k}: front/back scale {ratio}");
        let ratio = length(&perspective[k], front) / length(&perspective[k], back);
        assert!(ratio > 1.1, "view {k}: perspective front/back {ratio}");
        // The framing: the bounding sphere fills the image's half-height with 5% margin.
        let radius = 0.5 * (hi - lo).length() * 1.05;
        let top = cam.project(centre + radius * Vec3::Y).0;
        assert!((top.y - 0.0).abs() < 0.5, "view {k}: the sphere's top at row {}", top.y);
        for corner in [lo, hi] {
            let (px, _) = cam.project(corner);
            assert!(px.x >= 0.0 && px.y >= 0.0 && px.x < 512.0 && px.y < 512.0, "{corner} falls outside the frame");
        }
    }
    assert!(orbit_cameras_orthographic(Vec3::ONE, Vec3::ONE, 512).is_err());
}

#[test]
fn normal_images_follow_the_convention_x_right_y_up_z_towards_the_viewer() {
    let sphere = icosphere(0.5, 4);
    let cam = orbit_cameras(Vec3::ZERO, 3.0, 128, 30.0)[0];
    let img = render_normals(&cam, &sphere.positions, &sphere.triangles).unwrap();
    let centre = img.get(64, 64);
    assert!((centre - Vec3::new(0.5, 0.5, 1.0)).length() < 0.02, "facing the viewer: {centre}");
    let (right, top) = (img.get(64 + 36, 64), img.get(64, 64 - 36));
    assert!(right.x > 0.85 && (right.y - 0.5).abs() < 0.05, "right limb: {right}");
    assert!(top.y > 0.85 && (top.x - 0.5).abs() < 0.05, "top limb: {top}");
    assert_eq!(img.get(2, 2), Vec3::ZERO, "black background");
}

#[test]
fn normal_error_is_zero_for_identical_renders_and_positive_for_a_rotated_copy() {
    let mesh = body();
    let (lo, hi) = bounds(&mesh.positions);
    let cams = orbit_cameras_framing(lo, hi, EVAL_IMAGE_SIZE).unwrap();
    let gt = render_normal_views(&cams, &mesh.positions, &mesh.triangles).unwrap();
    let same = render_normal_views(&cams, &mesh.positions, &mesh.triangles).unwrap();
    assert_eq!(normal_error_views(&gt, &same).unwrap(), 0.0);

    let centre = 0.5 * (lo + hi);
    let turn = Mat3::from_rotation_y(20f32.to_radians());
    let rotated: Vec<Vec3> = mesh.positions.iter().map(|p| centre + turn * (*p - centre)).collect();
    let pred = render_normal_views(&cams, &rotated, &mesh.triangles).unwrap();
    let error = normal_error_views(&gt, &pred).unwrap();
    let per_view: Vec<f32> = gt.iter().zip(&pred).map(|(a, b)| normal_error(a, b).unwrap()).collect();
    eprintln!("normal error, body vs 20-degree turn: {error} (views {per_view:?})");
    assert!(error > 0.01 && per_view.iter().all(|&e| e > 0.0));
    assert!(normal_error(&gt[0], &LinearImage::new(3, 3, Vec3::ZERO)).is_err());
}

// ---------------------------------------------------------------------------------------------------------------
// PSNR, SSIM
// ---------------------------------------------------------------------------------------------------------------

/// A textured sRGB test image in [0.2, 0.8] (so noise of sd 0.05 almost never clips), stored linear.
fn textured(width: u32, height: u32) -> Vec<[f32; 3]> {
    (0..width * height)
        .map(|i| {
            let (x, y) = ((i % width) as f32, (i / width) as f32);
            [
                0.5 + 0.3 * (x * 0.11).sin() * (y * 0.07).cos(),
                0.5 + 0.3 * ((x + y) * 0.05).sin(),
                if ((i % width) / 16 + (i / width) / 16).is_multiple_of(2) { 0.25 } else { 0.75 },
            ]
        })
        .collect()
}

fn from_srgb(width: u32, height: u32, values: &[[f32; 3]]) -> LinearImage {
    LinearImage { width, height, pixels: values.iter().map(|c| Vec3::from_array(c.map(srgb_to_linear))).collect() }
}

/// Standard normal deviates (Box-Muller on the seeded generator).
fn gaussian(rng: &mut SplitMix64) -> f32 {
    let u1 = (rng.next_f32() as f64).max(1e-12);
    let u2 = rng.next_f32() as f64;
    ((-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()) as f32
}

fn with_noise(values: &[[f32; 3]], sigma: f32, seed: u64) -> Vec<[f32; 3]> {
    let mut rng = SplitMix64::new(seed);
    values.iter().map(|c| c.map(|v| (v + sigma * gaussian(&mut rng)).clamp(0.0, 1.0))).collect()
}

#[test]
fn psnr_is_infinite_for_identical_images_and_matches_known_gaussian_noise() {
    let (w, h) = (256, 256);
    let clean = textured(w, h);
    let gt = from_srgb(w, h, &clean);
    let all = vec![true; (w * h) as usize];
    assert_eq!(psnr(&gt, &gt, &all).unwrap(), f32::INFINITY);

    // Noise on the sRGB values, everywhere; only the left half is "foreground".
    let sigma = 0.05f32;
    let noisy = from_srgb(w, h, &with_noise(&clean, sigma, 77));
    let mut left = vec![false; (w * h) as usize];
    for (i, m) in left.iter_mut().enumerate() {
        *m = (i as u32 % w) < w / 2;
    }
    let expected = 10.0 * (1.0 / (sigma * sigma)).log10(); // 26.02 dB
    let measured = psnr(&gt, &noisy, &left).unwrap();
    // N = 128 * 256 * 3 squared deviates: the MSE's relative sd is sqrt(2 / N) = 0.0045, i.e. 0.0195 dB; clipping
    // at 0.2 / 0.05 = 4 sd changes the MSE by < 1e-4 relative. 4 sd: 0.08 dB.
    eprintln!("PSNR of sd-{sigma} noise: {measured} dB, expected {expected} dB");
    assert!((measured - expected).abs() < 0.08, "{measured} vs {expected}");

    // The mask matters: noise only on the right half leaves the left half perfect.
    let mut half: Vec<[f32; 3]> = clean.clone();
    let noise = with_noise(&clean, 0.2, 5);
    for (i, c) in half.iter_mut().enumerate() {
        if (i as u32 % w) >= w / 2 {
            *c = noise[i];
        }
    }
    assert_eq!(psnr(&gt, &from_srgb(w, h, &half), &left).unwrap(), f32::INFINITY);
    assert!(psnr(&gt, &gt, &vec![false; (w * h) as usize]).is_err());
}

#[test]
fn ssim_is_one_for_identical_images_below_one_with_noise_and_analytic_on_flat_images() {
    let (w, h) = (128, 96);
    let clean = textured(w, h);
    let gt = from_srgb(w, h, &clean);
    let bbox = PixelBox { x0: 10, y0: 5, x1: 120, y1: 90 };
    assert_eq!(ssim(&gt, &gt, bbox).unwrap(), 1.0);
    let noisy = from_srgb(w, h, &with_noise(&clean, 0.05, 3));
    let s = ssim(&gt, &noisy, bbox).unwrap();
    let s_more = ssim(&gt, &from_srgb(w, h, &with_noise(&clean, 0.15, 3)), bbox).unwrap();
    eprintln!("SSIM with noise sd 0.05: {s}, sd 0.15: {s_more}");
    assert!(s < 0.95 && s_more < s && s_more > 0.0);

    // Flat images: the structure terms are C2 / C2 and SSIM = (2 mx my + C1) / (mx^2 + my^2 + C1).
    let flat = |v: f32| from_srgb(32, 32, &vec![[v; 3]; 32 * 32]);
    let expected = (2.0 * 0.5 * 0.6 + 1e-4) / (0.25 + 0.36 + 1e-4);
    let s = ssim(&flat(0.5), &flat(0.6), PixelBox::whole(&flat(0.5))).unwrap();
    assert!((s - expected).abs() < 1e-5, "{s} vs {expected}");

    assert!(ssim(&gt, &gt, PixelBox { x0: 0, y0: 0, x1: 10, y1: 50 }).is_err(), "box narrower than the window");
    assert!(ssim(&gt, &gt, PixelBox { x0: 0, y0: 0, x1: 129, y1: 50 }).is_err(), "box outside the image");
    let mask: Vec<bool> = (0..w * h).map(|i| (20..40).contains(&(i % w)) && (30..35).contains(&(i / w))).collect();
    assert_eq!(mask_bounding_box(&mask, w), Some(PixelBox { x0: 20, y0: 30, x1: 40, y1: 35 }));
    assert_eq!(mask_bounding_box(&[false; 4], 2), None);
}

// ---------------------------------------------------------------------------------------------------------------
// FLIP
// ---------------------------------------------------------------------------------------------------------------

const FW: u32 = 96;
const FH: u32 = 64;

/// 8-bit sRGB test images defined by integer arithmetic, so the same bytes can be fed to NVIDIA's reference
/// implementation (flip-evaluator 1.7 from PyPI, LDR, 67 ppd) that gave the expected values below.
fn flip_reference_codes() -> Vec<[i64; 3]> {
    (0..FW * FH)
        .map(|i| {
            let (x, y) = ((i % FW) as i64, (i / FW) as i64);
            [x * 255 / (FW as i64 - 1), y * 255 / (FH as i64 - 1), if (x ^ y) & 16 != 0 { 200 } else { 40 }]
        })
        .collect()
}

fn flip_noise_codes(codes: &[[i64; 3]]) -> Vec<[i64; 3]> {
    codes
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let (x, y) = ((i as u32 % FW) as u64, (i as u32 / FW) as u64);
            std::array::from_fn(|k| {
                let h = ((x * 131 + y * 197 + k as u64 * 61) * 2_654_435_761) & 0xFFFF_FFFF;
                (c[k] + ((h >> 16) % 25) as i64 - 12).clamp(0, 255)
            })
        })
        .collect()
}

fn flip_square_codes(codes: &[[i64; 3]]) -> Vec<[i64; 3]> {
    let mut out = codes.to_vec();
    for y in 20..44 {
        for x in 36..60 {
            out[(y * FW + x) as usize] = [30, 60, 220];
        }
    }
    out
}

fn image_from_codes(codes: &[[i64; 3]]) -> LinearImage {
    let values: Vec<[f32; 3]> = codes.iter().map(|c| c.map(|v| v as f32 / 255.0)).collect();
    from_srgb(FW, FH, &values)
}

#[test]
fn flip_is_zero_for_identical_images_large_for_inverted_and_small_for_a_tiny_change() {
    let codes = flip_reference_codes();
    let reference = image_from_codes(&codes);
    let same = flip(&reference, &reference, DEFAULT_PIXELS_PER_DEGREE).unwrap();
    assert_eq!(same.mean, 0.0);
    assert!(same.error_map.iter().all(|&e| e == 0.0));
    assert_eq!((same.width, same.height, same.error_map.len()), (FW, FH, (FW * FH) as usize));

    let inverted = image_from_codes(&codes.iter().map(|c| c.map(|v| 255 - v)).collect::<Vec<_>>());
    let large = flip(&reference, &inverted, DEFAULT_PIXELS_PER_DEGREE).unwrap().mean;
    let nudged = image_from_codes(&codes.iter().map(|c| c.map(|v| (v + 1).min(255))).collect::<Vec<_>>());
    let small = flip(&reference, &nudged, DEFAULT_PIXELS_PER_DEGREE).unwrap().mean;
    eprintln!("FLIP inverted {large}, +1 code value {small}");
    assert!(large > 0.9 && small < 0.05);
    assert!(flip(&reference, &LinearImage::new(4, 4, Vec3::ZERO), DEFAULT_PIXELS_PER_DEGREE).is_err());
    assert!(flip(&reference, &reference, 0.0).is_err());
}

/// Against NVIDIA's implementation on the same bytes (values printed by flip-evaluator 1.7, LDR, 67 ppd). The
/// remaining differences come from float rounding order (their separable filters, our f32 sums): 1e-4 on means.
/// Uniform black vs white is analytic: no features, HyAB = 100, 100^0.7 = 25.1 above p_c cmax, so
/// 0.95 + 0.05 (25.1 - 0.4 cmax) / (0.6 cmax) with cmax = HyAB(Hunt(green), Hunt(blue))^0.7: 0.96740.
#[test]
fn flip_matches_the_reference_implementation_on_procedural_images() {
    let codes = flip_reference_codes();
    let reference = image_from_codes(&codes);
    let cases = [
        ("noise", image_from_codes(&flip_noise_codes(&codes)), 0.050_531_15, 0.073_579_94, 0.026_095_61),
        (
            "inverted",
            image_from_codes(&codes.iter().map(|c| c.map(|v| 255 - v)).collect::<Vec<_>>()),
            0.940_443_2,
            0.979_176,
            0.185_253_8,
        ),
        ("square", image_from_codes(&flip_square_codes(&codes)), 0.105_922_08, 0.0, 0.883_579_4),
    ];
    for (name, test, mean, at_origin, at_48_32) in cases {
        let r = flip(&reference, &test, DEFAULT_PIXELS_PER_DEGREE).unwrap();
        let (e0, e1) = (r.error_map[0], r.error_map[(32 * FW + 48) as usize]);
        eprintln!(
            "FLIP {name}: mean {} (reference {mean}), pixel (0,0) {e0} ({at_origin}), (48,32) {e1} ({at_48_32})",
            r.mean
        );
        assert!((r.mean - mean).abs() < 1e-4, "{name}: mean {} vs {mean}", r.mean);
        assert!((e0 - at_origin).abs() < 1e-3 && (e1 - at_48_32).abs() < 1e-3, "{name}: pixels {e0} {e1}");
    }
    let flat = |v: f32| LinearImage::new(32, 32, Vec3::splat(v));
    let bw = flip(&flat(0.0), &flat(1.0), DEFAULT_PIXELS_PER_DEGREE).unwrap().mean;
    assert!((bw - 0.967_395_1).abs() < 1e-5, "black vs white {bw}");
}

// ---------------------------------------------------------------------------------------------------------------
// Heat maps, LPIPS
// ---------------------------------------------------------------------------------------------------------------

#[test]
fn the_heatmap_ramp_runs_from_black_to_white_with_increasing_lightness() {
    assert_eq!(ErrorHeatmap::srgb_colour(0.0), Vec3::ZERO);
    assert_eq!(ErrorHeatmap::srgb_colour(1.0), Vec3::ONE);
    assert_eq!(ErrorHeatmap::srgb_colour(f32::NAN), Vec3::ONE);
    let luminance = |c: Vec3| c.dot(Vec3::new(0.2126, 0.7152, 0.0722));
    let ramp = ErrorHeatmap::UNIT;
    let mut previous = -1.0;
    for i in 0..=100 {
        let y = luminance(ramp.colour(i as f32 / 100.0));
        assert!(y > previous, "lightness not increasing at {i}");
        previous = y;
    }
    let cm = ErrorHeatmap::new(0.02).unwrap();
    assert_eq!(cm.colour(0.02), Vec3::ONE);
    assert_eq!(cm.colour(0.05), Vec3::ONE);
    let img = cm.image(&[0.0, 0.01, 0.02, 0.0], 2, 2).unwrap();
    assert_eq!((img.width, img.height), (2, 2));
    assert!(cm.image(&[0.0; 3], 2, 2).is_err() && ErrorHeatmap::new(0.0).is_err());
    // values_for_png makes the PNG carry the ramp's sRGB values.
    let png_ready = values_for_png(&LinearImage::new(1, 1, ErrorHeatmap::srgb_colour(0.5)));
    assert_eq!(png_ready.to_srgb8().get_pixel(0, 0).0, [255, 128, 0]);
}

#[test]
fn lpips_says_no_model_is_installed() {
    let img = LinearImage::new(8, 8, Vec3::splat(0.5));
    let model: &dyn LpipsModel = &NoLpipsModel;
    match model.distance(&img, &img) {
        Err(e) => assert!(e.to_string().contains("no LPIPS model installed"), "{e}"),
        Ok(v) => panic!("got {v}"),
    }
    match load_lpips_model(std::path::Path::new("models/lpips_vgg.onnx")) {
        Err(e) => {
            assert!(e.to_string().contains("lpips_vgg.onnx") && e.to_string().contains("no LPIPS model installed"))
        }
        Ok(_) => panic!("an LPIPS model loaded"),
    }
}

// ---------------------------------------------------------------------------------------------------------------
// Timings (printed, never asserted): cargo test --release -p lifelike-core --test eval_metrics -- --ignored --nocapture
// ---------------------------------------------------------------------------------------------------------------

#[test]
#[ignore]
fn timing_report() {
    use std::time::Instant;
    let mesh = body();
    let normals = vertex_normals(&mesh.positions, &mesh.triangles);
    let offset = Mesh {
        positions: mesh.positions.iter().zip(&normals).map(|(p, n)| *p + *n * 0.01).collect(),
        triangles: mesh.triangles.clone(),
    };
    let (a, b) = (mesh.surface(), offset.surface());
    let t = Instant::now();
    let index = SurfaceIndex::build(&b);
    eprintln!("BVH build, {} triangles: {:.1} ms", mesh.triangles.len(), t.elapsed().as_secs_f64() * 1e3);
    let points = sample_points(&a, MIN_SAMPLES, 1);
    let t = Instant::now();
    let d: Vec<f32> = points.iter().map(|&p| index.closest(p).distance).collect();
    eprintln!(
        "10k queries, one thread: {:.1} ms (mean {:.5})",
        t.elapsed().as_secs_f64() * 1e3,
        d.iter().sum::<f32>() / d.len() as f32
    );
    let t = Instant::now();
    let r = surface_distances(&a, &b, MIN_SAMPLES, 1).unwrap();
    eprintln!(
        "chamfer 10k samples each way (2 builds, sampling, rayon queries): {:.1} ms {r:?}",
        t.elapsed().as_secs_f64() * 1e3
    );
    let big = icosphere(1.0, 7);
    let big_surface = big.surface();
    let t = Instant::now();
    let big_index = SurfaceIndex::build(&big_surface);
    let build_ms = t.elapsed().as_secs_f64() * 1e3;
    let queries: Vec<Vec3> = sample_points(&big_surface, 20_000, 2).iter().map(|p| *p * 1.01).collect();
    let t = Instant::now();
    let d: Vec<f32> = queries.iter().map(|&p| big_index.closest(p).distance).collect();
    eprintln!(
        "{} triangles: build {build_ms:.1} ms, 20k queries 1 cm off, one thread: {:.1} ms (mean {:.5})",
        big.triangles.len(),
        t.elapsed().as_secs_f64() * 1e3,
        d.iter().sum::<f32>() / d.len() as f32
    );
    let (lo, hi) = bounds(&mesh.positions);
    let cams = orbit_cameras_framing(lo, hi, EVAL_IMAGE_SIZE).unwrap();
    let t = Instant::now();
    let views = render_normal_views(&cams, &mesh.positions, &mesh.triangles).unwrap();
    eprintln!("4 normal views 512^2: {:.1} ms", t.elapsed().as_secs_f64() * 1e3);
    let t = Instant::now();
    let f = flip(&views[0], &views[1], DEFAULT_PIXELS_PER_DEGREE).unwrap();
    eprintln!("FLIP 512^2: {:.1} ms (mean {})", t.elapsed().as_secs_f64() * 1e3, f.mean);
    let t = Instant::now();
    let s = ssim(&views[0], &views[1], PixelBox::whole(&views[0])).unwrap();
    eprintln!("SSIM 512^2: {:.1} ms ({s})", t.elapsed().as_secs_f64() * 1e3);
}
